# u_t = clip(u_{t-1} + delta_max a, 0, 100): the actor moves the command by at most delta_max
# % per agent step (full travel in 10 s at 10 %; the process's time constant is 156 s).
defaults:
  - base_action
  - _self_
name: incremental
kind: incremental
delta_max: 10.0      # % of travel per agent step
tau_c: null
