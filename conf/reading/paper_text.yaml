# @package _global_
# reading=paper_text (the default): the paper's text as SPEC reads it (SPEC sections 1-3).
# README "Two readings of the paper" lists every key the two readings set. Every app composes this
# group and gets its keys that concern the loop itself (the valve model); the train app also
# composes reading/train/<the same option> for the training keys.
reading: paper_text
valve:
  clip: true          # command and position clipped to the travel [0, 100] %
  boundary: stick     # at exactly |u - x| = fS the valve sticks (SPEC: the listing's 0 is a bug)
