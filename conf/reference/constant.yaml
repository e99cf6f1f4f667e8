# A constant reference (Expt-1: 100).
name: constant
kind: steps
times: [0.0]
values: [100.0]
scale: 1.0
