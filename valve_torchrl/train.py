"""``python -m valve_torchrl.train grade=I_1 agent=ddpg_paper seed=0`` (Hydra app).

``curriculum=graded`` runs the paper's seven stages. With ``-m`` it is a sweep: ``-m
curriculum=graded,direct seed=0,1,2,3,4`` (both arms over seeds), ``-m sweep=reward_scale`` (a
sensitivity study of ``conf/sweep/``) or ``-m hparams_search=grade1_optuna`` (an Optuna search),
on the launcher ``hydra/launcher=joblib`` (default), ``submitit_local``, ``submitit_slurm`` or
``ray``. Thin entry point: compose, make the typed plan (``entry.train_plan``), then
``training.curriculum.run_training``. Installed, it is also the ``valve-train`` command.

The task function returns the objective of a search, the final policy's validation IAE (lower
is better), so Hydra sweepers such as Optuna can minimise it. A failed job's error goes to
``error.txt`` in its directory (``apps.RunGuard``), so the sweep's aggregation can report it.
"""

from __future__ import annotations

import logging
import math
import os
from functools import partial
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict

from valve_torchrl.config import CONF_DIR
from valve_torchrl.entry import agent_config, check_app_reading, train_plan
from valve_torchrl.io import atomic_write_text
from valve_torchrl.training.curriculum import run_training

log = logging.getLogger(__name__)


def job_threads(hydra_cfg) -> int | None:
    """Torch threads for ``threads=null``: a multirun job's share of cores, or None (all) for a single run.

    joblib runs ``n_jobs`` jobs side by side on this machine: ``cores // n_jobs`` each (OpenMP
    processes that share cores spin-wait against each other, 10x slower). Cluster launchers
    (submitit, Ray) give each job ``cpus_per_task`` / ``num_cpus`` cores.
    """
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return None
    launcher = hydra_cfg.launcher
    cores = os.cpu_count() or 1
    if "n_jobs" in launcher:
        n_jobs = launcher.n_jobs if launcher.n_jobs > 0 else cores
        return max(1, cores // n_jobs)
    if "cpus_per_task" in launcher:
        return launcher.cpus_per_task or 1
    remote = launcher.get("ray", {}).get("remote", {})
    return int(remote.get("num_cpus", 1))


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="train")
def main(cfg: DictConfig) -> float:
    hc = HydraConfig.get()
    out_dir = Path(hc.runtime.output_dir)
    if cfg.threads is None:
        with open_dict(cfg):
            cfg.threads = job_threads(hc)
    check_app_reading(cfg)
    plan = train_plan(cfg)
    if plan.agents:  # N agents in one process, each agent's directory a run with its own .hydra/
        from valve_torchrl.training.agents import run_agents

        summary = run_agents(plan, out_dir, on_agent_dir=partial(write_agent_provenance, cfg, plan),
                             plot_curves=plot_learning_curves)
    else:  # a failed multirun job's error.txt: apps.RunGuard
        summary = run_training(plan, out_dir, plot_curves=plot_learning_curves)
    value = summary["objective"]["value"]  # a finished run's record, read back, holds a NaN as None
    return math.nan if value is None else value


def plot_learning_curves(metrics_csvs, out_png: Path, title: str) -> None:
    """A curriculum's ``learning_curves.png`` (``training.curriculum.CurvesPlotter``).

    Imported here, when a curriculum ends, so that a single stage's job never loads matplotlib.
    """
    from valve_torchrl.reporting.figures import plot_learning_curves as plot

    plot(metrics_csvs, out_png, title=title)


def write_agent_provenance(cfg: DictConfig, plan, index: int, agent_dir: Path) -> None:
    """An agent's ``.hydra/``, as its separate run (one job of a multirun over its keys) would have it.

    ``config.yaml`` is its separate run's config (``entry.agent_config``), ``overrides.yaml`` the
    run's overrides with the agent's own ``seed`` and axis values in place of ``train.agents`` and
    ``train.axes``, and ``hydra.yaml`` the run's with ``job.num`` the agent's index: so a sweep
    aggregate reads the run directory as the multirun it stands for. On ``resume`` over results,
    the provenance already there is kept (as ``apps.RunGuard`` keeps the run's).
    """
    run = plan.agents[index]
    where = agent_dir / ".hydra"
    if cfg.resume and (where / "config.yaml").exists():
        return
    own = {"train.agents", *run.values}
    task = [o for o in HydraConfig.get().overrides.task
            if (key := o.partition("=")[0].lstrip("+~")) not in own and not key.startswith("train.axes")]
    task += run.overrides
    hydra_cfg = OmegaConf.create(OmegaConf.to_container(HydraConfig.instance().cfg))  # a writable copy
    with open_dict(hydra_cfg):
        hydra_cfg.hydra.job.num = run.index
        hydra_cfg.hydra.job.override_dirname = run.name.partition("_")[2]
        hydra_cfg.hydra.overrides.task = task
        hydra_cfg.hydra.runtime.output_dir = str(agent_dir)
    texts = {"config.yaml": OmegaConf.to_yaml(agent_config(cfg, run.values)),
             "hydra.yaml": OmegaConf.to_yaml(hydra_cfg), "overrides.yaml": OmegaConf.to_yaml(task)}
    for name, text in texts.items():
        atomic_write_text(where / name, text)


if __name__ == "__main__":
    main()
