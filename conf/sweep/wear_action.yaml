# @package _global_
# Issue 15 screen: the action forms with DDPG and the paper's observation: incremental
# (u_t = u_{t-1} + 10 % a) and residual on a SIMC PI (tau_c 20 s), graded curriculum, 3 seeds.
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      action: incremental,residual_pi
      seed: 0,1,2
