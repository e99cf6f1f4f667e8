# The discrete reward: 10 if |e| < delta else -1; -100 and the episode ends out of range.
defaults:
  - base_reward
  - _self_
name: discrete
kind: discrete
lam: 0.1
delta: 1.0
e_scale: 10.0
penalty: -100.0
max_flow: 200.0     # reading: the paper's Max_Flow is not given
scale: 1.0          # RewardScaling transform; e.g. reward.scale=0.1
clip: null          # RewardClipping transform instead, e.g. reward.clip=[0,1]
deadband: 0.0       # flow units: the reward reads max(|e| - deadband, 0) (0: off)
travel_weight: 0.0    # wear costs per agent step (0: off): reward -= weight x the step's valve travel %,
reversal_weight: 0.0  # x its valve reversals, and x |u_t - u_{t-1}| % (counted as plant/metrics.py does)
command_weight: 0.0
travel_budget: null   # a travel budget, % per agent step (null: off): travel_weight becomes lambda_0 of a
travel_dual_lr: 0.001 # multiplier updated every round, lambda <- max(0, lambda + lr (travel/step - budget))
