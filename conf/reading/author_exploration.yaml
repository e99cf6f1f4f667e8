# @package _global_
# reading=author_exploration: item 5 alone: the toolbox's default OU noise (sigma 0.3 % of travel, no decay), on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_exploration.yaml.
defaults:
  - paper_text
  - _self_
reading: author_exploration
