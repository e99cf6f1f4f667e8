# @package _global_
# Expt-4: benchmark plus 30-100 Hz vibration at the plant output, h = 1 ms (2 million steps).
# trace.csv keeps a row every 0.1 s; the metrics use every simulator step.
defaults:
  - override /reference: benchmark
  - override /noise: vibration
experiment: expt4_vibration
sim:
  dt: 0.001
  trace_dt: 0.1
zooms: [[600.0, 610.0]]
