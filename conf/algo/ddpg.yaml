# The paper's DDPG on TorchRL's DDPGLoss: actor and critic of agent=, target networks soft-updated
# at agent.tau after every update, the exploration= noise (MATLAB's OU by default).
defaults:
  - base_ddpg
  - _self_
name: ddpg
