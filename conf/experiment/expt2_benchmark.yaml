# @package _global_
# Expt-2: the benchmark waveform with benchmark noise. Paper: RL tracks better, the PID lags.
defaults:
  - override /reference: benchmark
  - override /noise: benchmark
experiment: expt2_benchmark
zooms: [[180.0, 420.0], [580.0, 820.0], [780.0, 1020.0], [1380.0, 1620.0]]
