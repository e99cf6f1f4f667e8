# @package _global_
# Issue 15 screen: each observation with DDPG (paper = the reference at the same budget), graded
# curriculum, 3 seeds. make study-wear runs every wear_* sweep, evaluates and aggregates (README "Studies").
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      obs: paper,prev_command,valve_position,history
      seed: 0,1,2
