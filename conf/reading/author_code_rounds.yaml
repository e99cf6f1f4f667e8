# @package _global_
# reading=author_code_rounds: reading=author_code (all the author's items) except item 8, the
# schedule: training keeps the rounds schedule (env.num_envs=50, agent.utd=0.25,
# agent.collect_steps=10), because the author's one-env, one-update-per-step schedule costs about
# 20x the time (benchmarks/schedule_cost.py). The valve is the author's.
defaults:
  - author_code
  - _self_
reading: author_code_rounds
