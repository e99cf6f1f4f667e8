# @package _global_
# Expt-3a: benchmark, sigma = 3.0 at 1 Hz at the controller input. Paper: the PID is barely
# affected while RL follows the noise.
defaults:
  - override /reference: benchmark
  - override /noise: reference
experiment: expt3a_noise_reference
zooms: [[580.0, 820.0]]
