# The hybrid reward scaled x0.01 by a RewardScaling transform.
defaults:
  - hybrid
  - _self_
name: hybrid_x0p01
scale: 0.01
