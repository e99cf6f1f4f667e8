# @package _global_
# reading=author_code_rounds: the training keys of reading/train/author_code.yaml, with the rounds
# schedule of paper_text instead of the author's item 8.
defaults:
  - author_code
  - _self_
agent:
  utd: 0.25
  collect_steps: 10
env:
  num_envs: 50
