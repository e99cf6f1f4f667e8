# @package _global_
# Issue 15 screen, second round: the screen's best observation (obs=history) with the action that
# came closest on travel (the residual on a SIMC PI), DDPG, graded curriculum, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: history
hydra:
  sweeper:
    params:
      action: residual_pi
      seed: 0,1,2
