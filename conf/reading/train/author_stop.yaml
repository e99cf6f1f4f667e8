# @package _global_
# reading=author_stop: item 4 alone: the episode stops at y > 120 or y < 0, with the -100 penalty
# (the same keys as in reading/train/author_code.yaml).
reward:
  max_flow: 120.0
  stop_at_min: false
