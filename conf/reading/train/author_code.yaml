# @package _global_
# The train app's side of reading=author_code: every item of issue 14, each its own key (README
# "Two readings of the paper"), plus the lead's items 9 and 10 (the reward and the error integral),
# which this reading includes: it follows the author's files as a whole. For the issue's eight
# items alone, add: reward.kind=hybrid reward.penalty_adds=false env.error_integral=continuous
exploration:            # item 5: the toolbox's default OU noise (conf/exploration/ou_toolbox.yaml; a
  sigma_pct: 0.3        # group override is not allowed here): sigma 0.3 % of travel (0.3 in the
  decay: 0.0            # identity map's action units), theta 0.15 as before, no decay
agent:
  actor:
    head: linear        # item 1: FC(3) -> tanh -> FC(1), no output tanh
  utd: 1.0              # item 8: one gradient update per agent step ...
  collect_steps: 1      # ... after every step ...
env:
  num_envs: 1           # ... of one environment (the toolbox's DDPG on one Simulink env)
  command_map: identity # item 1: the action is the command in % (rlNumericSpec([1 1]): Unbounded)
  reset: output_bias    # item 3: the drawn flow is the Bias after the process: y = bias + G(s)e^{-Ls}x
  obs_norm: false       # item 7: raw observations (imageInputLayer 'Normalization','none')
  error_integral: euler # item 10 (ours): Discrete-Time Integrator, Forward Euler at Ts
reward:
  max_flow: 120.0       # item 4: Stop-simulation: y > 120 ...
  stop_at_min: false    # ... or y < 0 (not y <= 0), with the -100 penalty
  kind: hybrid_max      # item 9 (ours): 1/max(|e|, 0.1) (Switch2 then Reciprocal) ...
  penalty_adds: true    # ... plus -100 at the stop step (Add2 of Gain(-100) * exceeds flow)
train:
  keep: first_above     # item 6: keep the first agent whose 50-episode mean return reaches 700 ...
  keep_at: 700.0        # SAVE_AGENT_THRESHOLD
  keep_stop_at: 730.0   # ... and stop the stage at 730 (STOP_TRAINING)
  keep_window: 50       # ScoreAveragingWindowLength
