# @package _global_
# Expt-5: the arbitrary piecewise-linear waveform. Paper: RL tracks closely, the PID lags.
defaults:
  - override /reference: arbitrary
  - override /noise: benchmark
experiment: expt5_arbitrary
zooms: [[100.0, 700.0], [1150.0, 1800.0]]
