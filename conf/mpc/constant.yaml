# lambda_v held at the schedule's end value (200) through training: the local-minima
# study's baseline against the paper's increasing schedule. Everything else as `paper`.
defaults:
  - paper
  - _self_

lambda_var_start: 200.0
