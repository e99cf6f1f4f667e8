# @package _global_
# Issue 15, the dead band's second round: wear_deadband's first arm (reward.deadband=1 with the 0.01
# travel price) cut the travel at rest on Expt-1 ninefold (88 % over the last 500 s against 787 %
# without the band) but not the travel while tracking (Expt-2 2059 %); without the band a price of
# 0.03 stopped the valve (Expt-2 2.08 times the front). With the band, resting pays, so a higher
# price may now cut the tracking travel without stopping the valve: the prices 0.03 and 0.1, at the
# bands 0.5 and 1 flow units. obs=history, DDPG, graded, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: history
hydra:
  sweeper:
    params:
      reward.deadband: 0.5,1
      reward.travel_weight: 0.03,0.1
      # seeds 0, 1 and 2 as the 3 agents of one process (train.agents; each agent is its seed's
      # separate run, bit for bit: README "Many agents in one process"), as the study ran them
      seed: 0
      train.agents: 3
