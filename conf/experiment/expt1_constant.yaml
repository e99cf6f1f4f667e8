# @package _global_
# Expt-1: constant reference r = 100 from y0 = 0 over 2000 s, benchmark noise on the reference.
# Paper: the PID overshoots and settles in about 700 s; RL settles in about 220 s.
defaults:
  - override /reference: constant
  - override /noise: benchmark
experiment: expt1_constant
reference:
  values: [100.0]
sim:
  y0: 0.0
metrics:
  step_response: true
