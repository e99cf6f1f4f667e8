# TD3 (Fujimoto et al. 2018) on TorchRL's TD3Loss: two critics of the paper's shape (agent.critic),
# each initialised on its own; the target uses the smaller of the two target critics at the target
# actor's action plus clipped Gaussian noise (target policy smoothing, inside TD3Loss); the actor and
# the targets step on every policy_delay-th update (the update loop does the delay, as TorchRL's
# sota-implementations/td3 does). Exploration: the exploration= group (OU, as the DDPG's).
defaults:
  - base_td3
  - _self_
name: td3
policy_noise: 0.2     # std of the target smoothing noise, action units ([-1, 1] spans the valve travel)
noise_clip: 0.5       # the noise is clipped to +-noise_clip before it is added
policy_delay: 2       # critic updates per actor (and target) update
loss_function: l2     # the critics' TD loss, as the DDPG's
