# Expt-6b: the benchmark waveform at lower strength (x 0.4).
defaults:
  - benchmark
  - _self_
name: benchmark_low
scale: 0.4
