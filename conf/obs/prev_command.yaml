# (y, e, int e, u_prev): the paper's observation and the command held until this instant, %.
defaults:
  - base_obs
  - _self_
name: prev_command
kind: prev_command
k: null
