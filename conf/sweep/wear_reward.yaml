# @package _global_
# Issue 15 screen: the wear reward, -w x the valve travel (%) of each agent step, at two weights
# a decade apart (0.3 prices a 10 % move at 3, about the reward of tracking within 0.2), DDPG, 3 seeds.
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      reward.travel_weight: 0.03,0.3
      seed: 0,1,2
