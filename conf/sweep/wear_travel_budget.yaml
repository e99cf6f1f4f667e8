# @package _global_
# Issue 15, a travel budget instead of a travel price (reward.travel_budget, training/dual.py): each
# agent's travel weight is a Lagrange multiplier that rises while its mean valve travel per agent
# step over a collection round exceeds the budget and falls (to >= 0) while it is under.
# Calibration (benchmarks/travel_calibration.py, README "Studies"): the Expt-2 PI front's PIs that
# spend about 500 % on Expt-2 (the goal's travel) spend 0.27 % per agent step on grade-VI training
# episodes (mean over 200 episodes; 0.24 at 468 %, 0.31 at 537 %). The budgets are 0.5x, 1x and 2x
# that. lambda_0 = 0.01, the best fixed weight of wear_history_reward: the multiplier starts where
# the fixed price did best and the budget moves it from there; the dual step is the default
# reward.travel_dual_lr = 0.001. obs=history (recipe=wear_aware's observation), DDPG, graded, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: history
reward:
  travel_weight: 0.01
hydra:
  sweeper:
    params:
      reward.travel_budget: 0.135,0.27,0.54
      # seeds 0, 1 and 2 as the 3 agents of one process (train.agents; each agent is its seed's
      # separate run, bit for bit: README "Many agents in one process"), as the study ran them
      seed: 0
      train.agents: 3
