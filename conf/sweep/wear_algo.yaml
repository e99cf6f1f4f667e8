# @package _global_
# Issue 15 screen: TD3 and SAC (TorchRL's TD3Loss, SACLoss) on the paper's MDP, graded, 3 seeds.
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      algo: td3,sac
      seed: 0,1,2
