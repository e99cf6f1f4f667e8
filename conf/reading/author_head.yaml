# @package _global_
# reading=author_head: item 1 alone: the actor's linear head and the identity command map (the action is the command in %: unbounded by the head, bounded to [0, 100] by the action spec on paper_text's clipped valve), on top of paper_text
# (the ablation of issue 14; README "Two readings of the paper"). The valve is paper_text's; the
# training keys are in reading/train/author_head.yaml.
defaults:
  - paper_text
  - _self_
reading: author_head
