"""``python -m valve_torchrl.report [reproduce_dir=runs/reproduce] [seeds_dir=...] [sweep_dir=...]``.

Thin entry point: compose ``conf/report.yaml`` and hand it to
``valve_torchrl.reporting.report.run_report``, which builds the seeds aggregate into
``<seeds_dir>/aggregate/`` from the evaluations on disk when ``seeds_dir`` is set, then
``report.md`` and ``report.html`` in ``reproduce_dir`` when that is set (``reproduce_dir=null`` builds the aggregate alone).
``sweep_dir=runs/multirun/...`` turns any train multirun into ``<sweep_dir>/aggregate/sweep.{md,json,png}``
(``reporting.sweep``); ``study_dir=runs/study-wear`` a study's aggregate into
``<study_dir>/aggregate/`` (``reporting.study``). Hydra's
own logs go to ``<target>/.report_logs/<date>_<time>``, out of the way of the results.
Installed, it is also the ``valve-report`` command.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from valve_torchrl.config import CONF_DIR, ReportConfig
from valve_torchrl.entry import report_config
from valve_torchrl.reporting.report import run_report


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="report")
def main(cfg: DictConfig) -> dict:
    c: ReportConfig = report_config(cfg)
    out = run_report(c.reproduce_dir, c.seeds_dir, out_md=c.out_md, out_html=c.out_html,
                     experiments=c.experiments, sweep_dir=c.sweep_dir, study_dir=c.study_dir)
    return {k: None if v is None else str(v) for k, v in out.items()}


if __name__ == "__main__":
    main()
