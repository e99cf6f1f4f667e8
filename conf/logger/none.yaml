# No scalar logger (metrics.csv is still written).
name: none
kind: none
project: valve_torchrl
