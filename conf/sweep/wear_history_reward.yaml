# @package _global_
# Issue 15 screen, third round: the screen's best observation (obs=history, recipe=wear_aware) with
# the wear reward at weights that bracket its travel: history moves the valve about 0.8 % an agent
# step, so 0.01 prices that at 0.008 a step and 0.3 at 0.25 (obs=paper, at about 6 % a step, stopped
# at 0.3 and was unchanged at 0.03). DDPG, graded curriculum, 3 seeds.
defaults:
  - override /curriculum: graded
  - override /obs: history
hydra:
  sweeper:
    params:
      reward.travel_weight: 0.01,0.03,0.1,0.3
      # seeds 0, 1 and 2 as the 3 agents of one process (train.agents; each agent is its seed's
      # separate run, bit for bit: README "Many agents in one process"), as the study ran them
      seed: 0
      train.agents: 3
