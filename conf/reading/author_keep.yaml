# @package _global_
# reading=author_keep: item 6 alone: keep the first agent whose 50-episode mean return reaches 700, stop the stage at 730, on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_keep.yaml.
defaults:
  - paper_text
  - _self_
reading: author_keep
