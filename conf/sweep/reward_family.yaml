# @package _global_
# The paper's three reward families (its hybrid one the final choice), at grade I, over 3 seeds.
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      reward: discrete,continuous,hybrid
      seed: 0,1,2
