# @package _global_
# reading=author_head: item 1 alone: the actor's linear head and the identity command map (the action is the command in %: unbounded by the head, bounded to [0, 100] by the action spec on paper_text's clipped valve)
# (the same keys as in reading/train/author_code.yaml).
agent:
  actor:
    head: linear
env:
  command_map: identity
