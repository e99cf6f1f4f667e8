# @package _global_
# The paper: the exploration decay is "not very easily ascertainable". The OU sigma decay rate
# per agent step at the paper's three values, at grade I, over 3 seeds.
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      exploration.decay: 1e-5,3e-5,3e-4
      seed: 0,1,2
