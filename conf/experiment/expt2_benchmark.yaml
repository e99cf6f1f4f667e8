# @package _global_
# Expt-2: the benchmark waveform with benchmark noise. Paper: RL tracks better, the PID lags.
defaults:
  - override /reference: benchmark
  - override /noise: benchmark
experiment: expt2_benchmark
zooms: [[180, 420], [580, 820], [780, 1020], [1380, 1620]]
