# u = clip(u_PI + delta_max a, 0, 100): the actor corrects a SIMC PI tuned from the plant's
# FOPTD model (plant.k, plant.T, plant.L: each curriculum stage's own), sampled at agent.dt, its
# integral the observation's. tau_c = 20 s is the baselines' SIMC PI of Expt-2 (IAE 16,496 at
# 480 % travel); tau_c: null takes SIMC's tight tau_c = L.
defaults:
  - base_action
  - _self_
name: residual_pi
kind: residual_pi
delta_max: 10.0      # % of travel per agent step
tau_c: 20.0          # s
