# @package _global_
# reading=author_reset: item 3 alone: the drawn initial flow is the Bias after the process, y = bias + G(s)e^{-Ls}x
# (the same keys as in reading/train/author_code.yaml).
env:
  reset: output_bias
