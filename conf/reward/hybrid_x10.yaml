# The hybrid reward scaled x10 by a RewardScaling transform.
defaults:
  - hybrid
  - _self_
name: hybrid_x10
scale: 10
