# Plan on the Varley et al. (2017) completion (the paper's VA baseline).
completion:
  method: va
