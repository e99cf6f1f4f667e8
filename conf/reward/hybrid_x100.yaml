# The hybrid reward scaled x100 by a RewardScaling transform.
defaults:
  - hybrid
  - _self_
name: hybrid_x100
scale: 100
