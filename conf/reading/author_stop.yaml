# @package _global_
# reading=author_stop: item 4 alone: the episode stops at y > 120 or y < 0, with the -100 penalty, on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_stop.yaml.
defaults:
  - paper_text
  - _self_
reading: author_stop
