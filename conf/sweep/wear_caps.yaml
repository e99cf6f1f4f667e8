# @package _global_
# Issue 15 screen: CAPS (Mysore et al. 2021) on DDPG: the temporal weight at two values, the
# spatial term at lambda_s 10 with sigma_s 0.04 (one flow unit of y and e), graded, 3 seeds.
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      agent.caps.lambda_t: 10,100
      seed: 0,1,2
agent:
  caps:
    lambda_s: 10.0
    sigma_s: 0.04
