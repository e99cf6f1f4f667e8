# @package _global_
# The actor's hidden layers: the paper's FC(3), one of 16, and two of 64 (ddpg_wide's), with the
# paper's tanh, at grade I, over 3 seeds.
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      agent.actor.hidden: "[3],[16],[64,64]"
      seed: 0,1,2
