# @package _global_
# Issue 14 ablation: each item of the author's code alone on top of paper_text (reading=author_<item>),
# graded curriculum, 3 seeds. Item 8 (the schedule, reading=author_schedule) costs about 12x the
# others (benchmarks/schedule_cost.py) and is not in this sweep: make study-reading trains it after
# the sweeps, its 3 seeds as the agents of one process (STUDY_RUNS_reading). README "Studies".
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      reading: author_head,author_valve,author_reset,author_stop,author_exploration,author_keep,author_obs_norm
      seed: 0,1,2
