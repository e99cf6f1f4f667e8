# @package _global_
# Seed sensitivity: the paper's setting at grade I over 10 seeds.
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      seed: range(0,10)
