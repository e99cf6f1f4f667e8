# python -m valve_torchrl.train grade=I_1 agent=ddpg_paper seed=0     (one stage)
# python -m valve_torchrl.train curriculum=graded                      (Graded Learning)
defaults:
  - base_train
  - _self_
  - plant: foptd
  - grade: nominal
  - valve: from_grade
  - noise: none
  - reward: hybrid
  - obs: paper           # what the policy observes: paper | prev_command | valve_position | history
  - action: absolute     # how its action becomes the command: absolute | incremental | residual_pi
  - agent: ddpg_paper
  - exploration: ou
  - algo: ddpg            # ddpg | td3 | sac: the loss and its update (conf/algo/); after exploration:
                           # algo=sac overrides it to none (explicit exploration=... still wins)
  - logger: csv
  - curriculum: single
  - reading: paper_text        # paper_text | author_code (README "Two readings of the paper")
  - reading/train: ${reading}   # the training keys of the same reading
  - recipe: null           # a tested configuration of conf/recipe/ (@package _global_): recipe=wear_aware
  - sweep: null            # a sensitivity sweep of conf/sweep/, for -m: sweep=reward_scale
  - hparams_search: null   # an Optuna search, for -m: hparams_search=grade1_optuna
  - override hydra/launcher: joblib

sim:
  dt: 0.1
env:
  num_envs: 50          # parallel envs of one batched ValveEnv; episodes run in rounds of num_envs
  episode_steps: 150    # Tf = 150 s
  reference_base: 20.0
  reference_high: 80
  obs_loc: [60.0, 0.0, 0.0]
  obs_scale: [25.0, 25.0, 1000.0]
  device: cpu
train:
  episodes: null        # null: the stage's (grade's) budget
  checkpoint_every: 100
  validate_every: 50
  validation_y0: 30.0
  validation_r: 70.0
  validation_duration: 300.0
  progress: true
seed: 0
resume: false
init_from: null
threads: 1             # torch threads: 1 is fastest for these small networks and env batches (README,
                       # Performance); null: all the cores the run or multirun job gets

hydra:
  output_subdir: null   # .hydra/ is written by the run_guard callback, after the no-overwrite check
  callbacks:
    run_guard:          # provenance, error.txt, clear errors, failed jobs listed (valve_torchrl/apps.py)
      _target_: valve_torchrl.apps.RunGuard
      app: train
  run:
    dir: runs/train/${curriculum.name}_${grade.name}_${algo.name}_${agent.name}_s${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:  # every job of a multirun in its own directory, named by its overrides, e.g.
          # 3_reward:hybrid_x10+seed:0 (no '=' or ',': the path works unquoted in policy=...)
    dir: runs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${path_safe:${hydra.job.override_dirname}}
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: ":"
        item_sep: "+"
        exclude_keys: [threads, train.progress, resume, init_from, logger, curriculum.budget_scale,
                       train.episodes, env.num_envs, agent.compile, agent.fast_path, sweep, hparams_search]
