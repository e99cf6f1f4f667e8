# @package _global_
# reading=author_obs_norm: item 7 alone: raw observations, no normalisation
# (the same keys as in reading/train/author_code.yaml).
env:
  obs_norm: false
