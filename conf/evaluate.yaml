# python -m valve_torchrl.evaluate experiment=<name> controller=<pid|open_loop|ddpg|capaci>
#   controllers=[pid,ddpg] runs several side by side; they see the same noise realisation.
defaults:
  - base_evaluate
  - _self_
  - plant: foptd
  - grade: nominal
  - valve: from_grade
  - reference: benchmark
  - noise: benchmark
  - controller: pid
  - reading: paper_text        # paper_text | author_code: the valve model (README "Two readings of the paper")
  - experiment: null

experiment: adhoc
sim:
  dt: 0.1
  duration: 2000.0
  y0: null            # null: the loop starts at rest at the reference's first value
  segment_steps: 50000
  trace_dt: null      # null: a trace row every simulator step
  device: cpu
metrics:
  step_response: false
controllers: null
policy: null
cases: {}
seed: 0
resume: false    # a multirun again: finished jobs are skipped, unfinished ones redone (same config)
figures: true
zooms: []        # [t0, t1] windows drawn as zoomed panels

hydra:
  output_subdir: null   # .hydra/ is written by the run_guard callback, after the no-overwrite check
  callbacks:
    run_guard:          # provenance, error.txt, clear errors, failed jobs listed (valve_torchrl/apps.py)
      _target_: valve_torchrl.apps.RunGuard
      app: evaluate
  run:
    dir: runs/evaluate/${experiment}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: runs/evaluate-multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
