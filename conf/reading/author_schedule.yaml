# @package _global_
# reading=author_schedule: item 8 alone: one environment, one gradient update after every agent step (about 20x the rounds schedule's time), on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_schedule.yaml.
defaults:
  - paper_text
  - _self_
reading: author_schedule
