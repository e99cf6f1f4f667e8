# @package _global_
# Graded Learning against direct training on grade VI for the same budget, over 5 seeds (the
# seeds study of make reproduce-seeds).
hydra:
  sweeper:
    params:
      curriculum: graded,direct
      seed: 0,1,2,3,4
