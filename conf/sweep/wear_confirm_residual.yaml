# @package _global_
# Issue 15 confirmation, third arm: seeds 3 and 4 of wear_combo's residual-PI arm (the screen's
# closest on travel: Expt-2 530 %, Expt-5 193 %), the same config as that arm, so the study's
# aggregate joins them to its seeds 0-2 (5 seeds). Chosen by the lead beside the ranking rule's two.
defaults:
  - override /curriculum: graded
  - override /obs: valve_position
hydra:
  sweeper:
    params:
      action: residual_pi
      seed: 3,4
reward:
  travel_weight: 0.03
