# @package _global_
# The OU noise's initial sigma, % of valve travel (the paper's 1.5 in the middle), at grade I,
# over 3 seeds.
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      exploration.sigma_pct: 0.5,1.5,5.0
      seed: 0,1,2
