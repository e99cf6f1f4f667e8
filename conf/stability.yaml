# python -m valve_torchrl.stability policy=PATH          (the trained DDPG policy, the default)
# python -m valve_torchrl.stability controller=pid       (the PID; its analytic C(s) is reported too)
#
# The paper's stability analysis (SPEC section 4): run the closed loop on an exciting reference,
# sample the controller's (e, u) and the plant's (u, y) every estimation.sample_dt, fit C(s) and
# P(s) = V(s) G(s) like MATLAB's tfest(data, np, nz, iodelay), and report the margins of C*P and
# the closed loop feedback(C*P, 1). Schema: valve_torchrl.config.StabilityConfig.
defaults:
  - base_stability
  - _self_
  - plant: foptd
  - grade: nominal
  - valve: from_grade
  - reference: benchmark
  - noise: benchmark
  - controller: ddpg
  - reading: paper_text        # paper_text | author_code: the valve model (README "Two readings of the paper")

sim:
  dt: 0.1
  duration: 2000.0
  y0: null            # null: the loop starts at rest at the reference's first value
  segment_steps: 50000
  device: cpu
policy: null          # policy.pt for controller=ddpg

excitation: reference # reference: the reference group (benchmark waveform); prbs: the block below
prbs:                 # seeded random-level staircase (excitation=prbs)
  low: 30.0           # level bounds, flow units
  high: 90.0
  min_dwell: 50.0     # s; dwells are whole multiples of estimation.sample_dt
  max_dwell: 250.0    # s
  start: 50.0         # first level (null: random)
  seed: null          # null: the run's seed

estimation:
  sample_dt: 1.0      # s, the agent rate; a whole multiple of sim.dt
  method: oe          # oe: SRIVC then output-error least squares; srivc: SRIVC only
  detrend: initial    # initial: the record starts at rest (u0, y0 estimated); none
  initial_state: zero # zero: at rest before the record; estimate: fit the state at its start; auto: both
  controller:         # C(s): e -> u, with e = reference_seen - y
    n_poles: 3
    n_zeros: 2
    iodelay: 0.0      # s
  plant:              # P(s) = V(s) G(s): u -> y (the valve with stiction and the process)
    n_poles: 3
    n_zeros: 2
    iodelay: 0.0      # s

analysis:
  pade_order: 6       # an iodelay enters the loop as a Pade approximant of this order
  integrator_tol: 0.1 # real poles with |p| < integrator_tol / record length are integrators (0: off)
  step_duration: null # closed-loop step horizon, s (null: python-control's choice)

seed: 0
figures: true
resume: false   # run again: a finished analysis is skipped, an unfinished one redone (same config)

hydra:
  output_subdir: null   # .hydra/ is written by the run_guard callback, after the no-overwrite check
  callbacks:
    run_guard:          # provenance, error.txt, clear errors, failed jobs listed (valve_torchrl/apps.py)
      _target_: valve_torchrl.apps.RunGuard
      app: stability
  run:
    dir: runs/stability/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/stability-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
