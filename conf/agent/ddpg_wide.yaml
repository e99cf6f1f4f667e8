# The paper's DDPG with a wider actor (64-64 ReLU), for when the 3-unit actor does not learn in budget.
defaults:
  - ddpg_paper
  - _self_
name: ddpg_wide
actor:
  hidden: [64, 64]
  activation: relu
