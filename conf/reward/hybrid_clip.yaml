# The hybrid reward clipped to [0, 1] by a RewardClipping transform.
defaults:
  - hybrid
  - _self_
name: hybrid_clip
clip: [0.0, 1.0]
