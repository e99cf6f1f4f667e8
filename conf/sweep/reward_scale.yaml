# @package _global_
# The paper: reward scale "can exhibit a large impact". The hybrid reward x0.01 ... x100 (a
# RewardScaling transform) and clipped to [0, 1] (RewardClipping), at grade I, over 3 seeds.
# python -m valve_torchrl.train -m sweep=reward_scale   (or: make sweep-reward_scale BUDGET=0.2)
defaults:
  - override /grade: I_1
hydra:
  sweeper:
    params:
      reward: hybrid_x0p01,hybrid_x0p1,hybrid,hybrid_x10,hybrid_x100,hybrid_clip
      seed: 0,1,2
