# lambda_v from -500 instead of the paper's -50000, which swamps the other cost
# terms (results/README.md, Findings). Everything else as `paper`.
defaults:
  - paper
  - _self_

lambda_var_start: -500.0
