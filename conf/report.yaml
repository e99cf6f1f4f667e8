# python -m valve_torchrl.report                                   (runs/reproduce/report.{md,html})
# python -m valve_torchrl.report seeds_dir=runs/reproduce-seeds    (the seeds aggregate first, embedded)
# python -m valve_torchrl.report seeds_dir=runs/reproduce-seeds reproduce_dir=null   (the aggregate alone)
# python -m valve_torchrl.report sweep_dir=runs/multirun/... reproduce_dir=null       (a sweep's table, plot)
# python -m valve_torchrl.report study_dir=runs/study-wear reproduce_dir=null           (a study's aggregate)
# The report runs nothing: the seeds aggregate reads the evaluations that `make reproduce-seeds`
# leaves in <seeds_dir>/eval/. Schema: valve_torchrl.config.ReportConfig.
defaults:
  - base_report
  - _self_

reproduce_dir: runs/reproduce   # null: no report, only the aggregate
seeds_dir: null                 # a seeds study: its aggregate into <seeds_dir>/aggregate/
sweep_dir: null                 # any train multirun: table and plot into <sweep_dir>/aggregate/
study_dir: null                 # a study (make study-wear, study-reading): aggregate, tables, figures into <study_dir>/aggregate/
out_md: null                    # null: <reproduce_dir>/report.md
out_html: null                  # null: <reproduce_dir>/report.html
experiments: null               # the aggregate's experiments; null: every one evaluated in <seeds_dir>/eval/

hydra:
  output_subdir: null   # .hydra/ is written by the run_guard callback, after the no-overwrite check
  callbacks:
    run_guard:          # provenance, error.txt, clear errors, failed jobs listed (valve_torchrl/apps.py)
      _target_: valve_torchrl.apps.RunGuard
      app: report
  run:
    dir: ${first_set:${reproduce_dir},${seeds_dir},${sweep_dir},${study_dir}}/.report_logs/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
