# @package _global_
# reading=author_schedule: item 8 alone: one environment, one gradient update after every agent step (about 20x the rounds schedule's time)
# (the same keys as in reading/train/author_code.yaml).
agent:
  utd: 1.0
  collect_steps: 1
env:
  num_envs: 1
