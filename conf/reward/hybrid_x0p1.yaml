# The hybrid reward scaled x0.1 by a RewardScaling transform.
defaults:
  - hybrid
  - _self_
name: hybrid_x0p1
scale: 0.1
