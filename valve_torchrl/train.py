"""``python -m valve_torchrl.train grade=I_1 agent=ddpg_paper seed=0`` (Hydra app).

``curriculum=graded`` runs the paper's seven stages; ``-m curriculum=graded,direct seed=0,1,2,3,4
hydra/launcher=joblib`` sweeps both arms over seeds. Thin entry point: compose, then
``training.curriculum.run_training``.
"""

from __future__ import annotations

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from valve_torchrl import config  # noqa: F401  (registers schemas and resolvers)
from valve_torchrl.training.curriculum import run_training


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> dict:
    return run_training(cfg, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
