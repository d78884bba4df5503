# Plan on one completion with dropout off (the paper's SN baseline).
completion:
  method: sn
