# Plan on the true mesh instead of a completion: the ceiling of what any completion can give.
completion:
  method: oracle
