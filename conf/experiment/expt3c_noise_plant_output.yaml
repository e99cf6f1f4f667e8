# @package _global_
# Expt-3c: the same noise at the plant output. Paper: both are affected alike.
defaults:
  - override /reference: benchmark
  - override /noise: plant_output
experiment: expt3c_noise_plant_output
zooms: [[580.0, 820.0]]
