# @package _global_
# Issue 15 screen: the wear-aware combinations: incremental or residual-PI action, with the
# valve position a positioner reports in the observation and the lighter wear reward, DDPG, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: valve_position
hydra:
  sweeper:
    params:
      action: incremental,residual_pi
      seed: 0,1,2
reward:
  travel_weight: 0.03
