# @package _global_
# Expt-6: the plant replaced by the loop perturbation Gp, on the benchmark and on the benchmark
# at 0.4 strength. Paper: RL clamps at about 35; the PID follows with large error.
defaults:
  - override /plant: loop_perturbation
  - override /reference: benchmark
  - override /noise: benchmark
experiment: expt6_perturbation
cases:
  benchmark: [reference.scale=1.0]
  benchmark_low: [reference.scale=0.4]
