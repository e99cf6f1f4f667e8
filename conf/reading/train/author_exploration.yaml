# @package _global_
# reading=author_exploration: item 5 alone: the toolbox's default OU noise (sigma 0.3 % of travel, no decay)
# (the same keys as in reading/train/author_code.yaml).
exploration:
  sigma_pct: 0.3
  decay: 0.0
