# No added noise: the collector runs the policy as it is (SAC samples its own stochastic policy).
defaults:
  - base_exploration
  - _self_
name: none
kind: none
sigma_pct: 0.0
theta: 0.0
decay: 0.0
