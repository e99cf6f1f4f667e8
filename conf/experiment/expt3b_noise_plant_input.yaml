# @package _global_
# Expt-3b: the same noise at the plant input. Paper: the PID is affected, RL is not.
defaults:
  - override /reference: benchmark
  - override /noise: plant_input
experiment: expt3b_noise_plant_input
