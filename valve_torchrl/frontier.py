"""``python -m valve_torchrl.frontier experiment=<name>`` (Hydra app): the tracking-wear front.

Thin entry point: compose the config, type it (``entry.frontier_plan``), hand it to
``frontier_evaluation.run_frontier``. Installed, it is also the ``valve-frontier`` command. The front
computations live in ``analysis.frontier``; ``frontier.interpolate(front, travel)`` is re-exported
here for the report.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from valve_torchrl.analysis.frontier import (
    Front,
    distance_to_front,
    front_of,
    interpolate,
    travel_at,
)
from valve_torchrl.config import CONF_DIR
from valve_torchrl.entry import check_app_reading, frontier_plan
from valve_torchrl.frontier_evaluation import run_frontier

__all__ = ["Front", "distance_to_front", "front_of", "interpolate", "main", "travel_at"]


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="frontier")
def main(cfg: DictConfig) -> dict:
    check_app_reading(cfg)
    return run_frontier(frontier_plan(cfg), HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
