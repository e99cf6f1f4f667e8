# @package _global_
# reading=author_valve: item 2 alone: the author's valve function (no clip to [0, 100], position 0 at exactly |u - x| = fS), on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). Every app gets this valve model.
reading: author_valve
valve:
  clip: false
  boundary: zero
