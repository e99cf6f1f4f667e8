# The Reinforcement Learning Toolbox's default OU noise, as the author's script leaves it (its
# NoiseOptions.Variance and VarianceDecayRate lines are commented out): R2020b rlDDPGAgentOptions
# gives Variance 0.3 (a standard deviation in MATLAB's OU formula), MeanAttractionConstant 0.15 and
# VarianceDecayRate 0. Under env.command_map=identity the action is in %, so sigma is 0.3 % of
# travel; sigma_pct is in % of travel under either map (0.006 in the affine map's action units).
defaults:
  - base_exploration
  - _self_
name: ou_toolbox
kind: ou
sigma_pct: 0.3
theta: 0.15
decay: 0.0
