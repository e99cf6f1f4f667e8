"""``python -m valve_torchrl.evaluate experiment=<name> controller=<pid|...>`` (Hydra app).

Thin entry point: compose the config, hand it to ``evaluation.run_evaluation``.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from valve_torchrl import config  # noqa: F401  (registers schemas and resolvers)
from valve_torchrl.evaluation import run_evaluation


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> dict:
    return run_evaluation(cfg, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
