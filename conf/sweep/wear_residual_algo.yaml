# @package _global_
# Issue 15, the travel budget on the residual-PI action with the other two algorithms: the closest
# arm to the goal's travel so far was DDPG on action=residual_pi with reward.travel_budget=0.135
# (Expt-2 1.11 times the front at about 600 % travel; wear_travel_budget with those overrides).
# Here TD3 and SAC take its place, all else equal: obs=history, the SIMC PI at tau_c = 20 s under
# the residual, the budget 0.135 % per agent step (0.5x the calibration), lambda_0 = 0.01, eta 0.001,
# graded, 3 seeds, each a job of its own (SAC's compiled agents do not stack). TD3's seeds were
# trained as one 3-agent process, bit for bit these separate jobs, and are filed as them.
defaults:
  - override /curriculum: graded
  - override /obs: history
  - override /action: residual_pi
reward:
  travel_weight: 0.01
  travel_budget: 0.135
hydra:
  sweeper:
    params:
      algo: td3,sac
      seed: 0,1,2
