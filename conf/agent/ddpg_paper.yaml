# The paper's DDPG networks and settings (its hyperparameter table and the author's code); the
# algorithm is the algo= group (ddpg by default), and TD3 and SAC train the same networks.
defaults:
  - base_agent
  - _self_
name: ddpg_paper
dt: 1.0                 # agent sample time Ts, s
actor:
  hidden: [3]           # obs -> FC(3) -> tanh -> FC(1) -> tanh
  activation: tanh
  head: tanh            # bounded to the action spec by TorchRL's TanhModule
critic:
  state_cells: [50, 25] # state path FC(50) -> ReLU -> FC(25); action path FC(25); sum -> ReLU -> FC(1)
  action_cells: 25
gamma: 0.9
batch_size: 64
lr_actor: 1.0e-4
lr_critic: 1.0e-3
tau: 1.0e-3
buffer_size: 1000000
grad_clip: 1.0
utd: 0.25               # updates per collected frame (MATLAB: 1; see README "Training budget")
collect_steps: 10       # agent steps of every env per collector batch; updates follow each batch
warmup_frames: 0
compile: true
fast_path: true         # the update's private-API fast paths (agents/fast_path.py); false: public
                        # Adam.step, SoftUpdate and rb.sample per update, the same numbers
sampler:                # the replay sampler (hydra.utils.instantiate), e.g. torchrl.data.PrioritizedSampler
  _target_: torchrl.data.RandomSampler
caps:                   # CAPS smoothness terms in the actor loss (Mysore et al. 2021); all 0: off
  lambda_t: 0.0         # lambda_t ||pi(s_t) - pi(s_t+1)||, pi the deterministic action in [-1, 1]
  lambda_s: 0.0         # lambda_s ||pi(s) - pi(s~)||, s~ ~ N(s, sigma_s^2)
  sigma_s: 0.0          # in normalised observation units (env.obs_scale: 0.04 = 1 flow unit of y and e)
