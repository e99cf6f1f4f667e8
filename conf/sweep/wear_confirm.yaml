# @package _global_
# Issue 15 confirmation: seeds 3 and 4 of the screen's two best arms, obs=history and
# obs=valve_position (wear_obs), picked at 13:25 UTC on 2026-12-16 from the screen's finished sweeps
# (wear_obs, wear_action, wear_reward, wear_combo; wear_algo and wear_caps were still training) by the
# rule of README "Studies": the lowest mean over Expt-2 and Expt-5 of the median IAE over the front's
# IAE at the arm's own travel. Each job composes exactly its screen arm's config, so the study's
# aggregate joins these seeds to the screen's 0-2 (5 seeds each). Graded curriculum, DDPG.
defaults:
  - override /curriculum: graded
hydra:
  sweeper:
    params:
      obs: history,valve_position
      seed: 3,4
