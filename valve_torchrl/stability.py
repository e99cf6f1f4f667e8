"""``python -m valve_torchrl.stability policy=PATH`` (or ``controller=pid``): the stability app.

Thin entry point: compose ``conf/stability.yaml`` and hand it to ``apps.run_stability_job``, which
types it (``entry.stability_config``) and runs ``valve_torchrl.stability_run.run_stability`` (or,
with ``resume=true``, skips a finished analysis), which writes ``stability.json``,
``stability_data.npz`` and the figures into the Hydra run directory
(``runs/stability/<date>_<time>`` by default). Installed, it is also the ``valve-stability`` command.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from valve_torchrl.apps import run_stability_job
from valve_torchrl.config import CONF_DIR
from valve_torchrl.entry import check_app_reading


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="stability")
def main(cfg: DictConfig) -> dict:
    check_app_reading(cfg)
    return run_stability_job(cfg, HydraConfig.get().runtime.output_dir)  # run_stability, or resume=true


if __name__ == "__main__":
    main()
