# @package _global_
# Issue 15, an error dead band in the reward (reward.deadband, envs/rewards.py): the reward reads
# max(|e| - deadband, 0), so it is flat at its maximum while |e| <= deadband. Why (the hypothesis
# this sweep tests): the hybrid reward 1/(|e| + 0.1) is steep at e = 0 (10 there, 5 at |e| = 0.1),
# so any small error is worth a move, and a move of the sticky valve overshoots (one slip moves the
# steady flow by up to (fS - fD) k, about 19 units); inside a band no move pays, and with a travel
# price resting is strictly better. The bands, 1 and 2 flow units, lie within
# Expt-1's settling band (2 % of its 0 -> 100 step: 2 units). Each with and without the fixed
# travel price 0.01 (wear_history_reward's best), to tell the band's effect from the price's.
# obs=history (recipe=wear_aware's observation), DDPG, graded, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: history
hydra:
  sweeper:
    params:
      reward.deadband: 1,2
      reward.travel_weight: 0,0.01
      # seeds 0, 1 and 2 as the 3 agents of one process (train.agents; each agent is its seed's
      # separate run, bit for bit: README "Many agents in one process"), as the study ran them
      seed: 0
      train.agents: 3
