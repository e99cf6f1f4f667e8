# @package _global_
# recipe=wear_aware: issue 15's best configuration of the wear study (README "Studies"): the
# screen's arm `wear_obs: obs=history` (the paper's DDPG observing the last 4 (y, u) pairs as well
# as (y, e, int e)), graded curriculum; ranked first of the screen and of the 5-seed confirmation by
# the mean over Expt-2 and Expt-5 of its median IAE over the PI front's at its own travel. It does
# not meet issue 15's goal (README "Studies"). Train it: python -m valve_torchrl.train recipe=wear_aware
# The budget is the screen's, a fifth of the curriculum's, where it ranked first: at the full budget
# (curriculum.budget_scale=1 on the command line) the same arm trains back into the limit cycle.
defaults:
  - override /curriculum: graded
  - override /obs: history
  - _self_

curriculum:
  budget_scale: 0.2
