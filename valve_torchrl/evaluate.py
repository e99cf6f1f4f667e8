"""``python -m valve_torchrl.evaluate experiment=<name> controller=<pid|...>`` (Hydra app).

Thin entry point: compose the config and hand it to ``apps.run_evaluation_job``, which makes the
typed plan (``entry.evaluation_plan``) and runs ``evaluation.run_evaluation`` (or, with
``resume=true``, skips a finished job). Installed, it is also the ``valve-evaluate`` command.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from valve_torchrl.apps import run_evaluation_job
from valve_torchrl.config import CONF_DIR
from valve_torchrl.entry import check_app_reading


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> dict:
    check_app_reading(cfg)
    return run_evaluation_job(cfg, HydraConfig.get().runtime.output_dir)  # run_evaluation, or resume=true


if __name__ == "__main__":
    main()
