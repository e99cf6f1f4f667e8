# python -m valve_torchrl.frontier experiment=<name> [frontier.family=pi|pid|simc] [policies=[a.pt,b.pt]]
# Evaluates a family of PI/PID controllers in one batched run (every member sees the same noise),
# extracts the non-dominated sets of (IAE, valve travel) and (IAE, valve reversals), and overlays the
# named controllers. Writes frontier.json, frontier.csv and frontier.png.
defaults:
  - base_frontier
  - _self_
  - plant: foptd
  - grade: nominal
  - valve: from_grade
  - reference: benchmark
  - noise: benchmark
  - reading: paper_text        # paper_text | author_code: the valve model (README "Two readings of the paper")
  - experiment: null

experiment: adhoc
sim:
  dt: 0.1
  duration: 2000.0
  y0: null
  segment_steps: 50000
  trace_dt: null
  device: cpu
metrics:
  step_response: false

frontier:
  family: pi            # pi (Kp, Ki) | pid (Kp, Ki, Kd) | simc (tau_c)
  # The grid: the Cartesian product of the family's lists. The default PI grid (32 x 32) spans a
  # valve that never moves to a bang-bang valve on the paper's plant, so it shows the whole front.
  grid:
    Kp: ${geomspace:0.02,100,32}       # % per flow unit
    Ki: ${geomspace:1e-4,1.0,32}       # % per flow unit per s
    Kd: [-2.0, -1.0, 0.0, 1.0, 2.0]    # % s per flow unit (family pid; the paper's Kd is -1.72)
    tau_c: ${geomspace:0.5,1000,64}    # s (family simc)
  samples: null         # N: scrambled-Sobol members within bounds instead of the grid
  bounds:               # [low, high]; Kp, Ki and tau_c sampled in log space
    Kp: [0.02, 100.0]
    Ki: [1.0e-4, 1.0]
    Kd: [-5.0, 5.0]
    tau_c: [0.5, 1000.0]
  N: 0.0114             # the members' derivative filter, 1/s (the paper's PID's)
  simc_tau_c: [2.5, 5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0]   # the SIMC family overlaid, s
  named: [pid, capaci]  # controller options overlaid, each run alone with the same noise
  max_elements: 4000000 # batch x segment steps held in memory at once
policies: []            # policy.pt files overlaid, each with its own marker
cases: {}
zooms: []
seed: 0
figures: true
threads: 1              # torch threads (1: faster than 2 on 2 shared cores for this batch)

hydra:
  output_subdir: null   # .hydra/ is written by the run_guard callback, after the no-overwrite check
  callbacks:
    run_guard:          # provenance, error.txt, clear errors, failed jobs listed (valve_torchrl/apps.py)
      _target_: valve_torchrl.apps.RunGuard
      app: frontier
  run:
    dir: runs/frontier/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/frontier-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
