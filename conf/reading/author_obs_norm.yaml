# @package _global_
# reading=author_obs_norm: item 7 alone: raw observations, no normalisation, on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_obs_norm.yaml.
defaults:
  - paper_text
  - _self_
reading: author_obs_norm
