# @package _global_
# reading=author_keep: item 6 alone: keep the first agent whose 50-episode mean return reaches 700, stop the stage at 730
# (the same keys as in reading/train/author_code.yaml).
train:
  keep: first_above
  keep_at: 700.0
  keep_stop_at: 730.0
  keep_window: 50
