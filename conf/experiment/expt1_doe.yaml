# @package _global_
# Expt-1 DoE: 2 x 2 over the delay L (0.025 | 2.5 s) and the friction (fS, fD) = (0.084, 0.0352)
# | (8.4, 3.524), each a case run from y0 = 0 to r = 100.
defaults:
  - override /reference: constant
  - override /noise: benchmark
experiment: expt1_doe
reference:
  values: [100.0]
sim:
  y0: 0.0
metrics:
  step_response: true
cases:
  L_low_friction_low: [plant.L=0.025, valve.fS=0.084, valve.fD=0.0352]
  L_low_friction_high: [plant.L=0.025, valve.fS=8.4, valve.fD=3.524]
  L_high_friction_low: [plant.L=2.5, valve.fS=0.084, valve.fD=0.0352]
  L_high_friction_high: [plant.L=2.5, valve.fS=8.4, valve.fD=3.524]
