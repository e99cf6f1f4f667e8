# @package _global_
# Issue 14: the author's MDP (reading=author_code_rounds: every item but the schedule) under
# Graded Learning and direct training on grade VI, 5 seeds (make study-reading; README "Studies").
hydra:
  sweeper:
    params:
      reading: author_code_rounds
      curriculum: graded,direct
      seed: 0,1,2,3,4
