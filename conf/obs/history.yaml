# (y, e, int e, y_1, u_1, ..., y_k, u_k): the paper's observation and the last k instants' flow
# and the command chosen there, newest first. k = 4 covers the nominal delay (2.5 s) and one step.
defaults:
  - base_obs
  - _self_
name: history
kind: history
k: 4
