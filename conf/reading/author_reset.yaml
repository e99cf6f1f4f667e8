# @package _global_
# reading=author_reset: item 3 alone: the drawn initial flow is the Bias after the process, y = bias + G(s)e^{-Ls}x, on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_reset.yaml.
defaults:
  - paper_text
  - _self_
reading: author_reset
