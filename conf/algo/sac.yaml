# SAC (Haarnoja et al. 2018, v2) on TorchRL's SACLoss: a ProbabilisticActor with a TanhNormal bounded
# to the action spec (the actor's body from agent.actor, two outputs: loc and scale), two critics of
# the paper's shape, soft target critics at agent.tau, automatic entropy tuning (fixed_alpha=false).
# It explores by sampling its own policy, so exploration= is none unless given; policy.pt and the
# validation use its deterministic mode (tanh of the mean).
defaults:
  - base_sac
  - override /exploration@_global_.exploration: none
  - _self_
name: sac
alpha_init: 1.0
fixed_alpha: false    # true: alpha stays alpha_init
target_entropy: null  # null: -dim(action) = -1 (TorchRL's "auto")
lr_alpha: 3.0e-4
loss_function: l2     # the critics' TD loss, as the DDPG's
