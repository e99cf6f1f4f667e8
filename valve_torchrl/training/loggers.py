"""Loggers: TorchRL's loggers for scalars (``get_logger``), and the per-episode ``metrics.csv``.

``LOGGERS`` maps ``logger.kind`` to the arguments of ``torchrl.record.loggers.get_logger``:

- ``csv``: ``CSVLogger`` under ``<run>/logs`` (one CSV per scalar, ``scalars/<key>.csv``, so the
  one-row-per-episode ``metrics.csv`` is written here, by ``MetricsWriter``);
- ``wandb``: ``WandbLogger`` under the run directory. It runs offline unless the user chose
  otherwise: ``WANDB_MODE`` defaults to ``offline`` (``wandb/offline-run-*``, no network), and a
  ``WANDB_MODE`` set in the environment (``online``, ``disabled``...) is respected;
- ``none``: no scalar logger (``metrics.csv`` is still written).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from valve_torchrl.config import LoggerConfig
from valve_torchrl.registry import Registry

__all__ = ["LOGGERS", "MetricsWriter", "close_logger", "make_logger", "read_metrics"]

#: ``logger.kind`` -> ``f(cfg, out_dir, exp_name) -> get_logger keyword arguments`` (None: no logger).
LOGGERS: Registry[Callable[[LoggerConfig, Path, str], dict[str, Any] | None]] = Registry("logger.kind")


@LOGGERS.register("csv")
def _csv(cfg: LoggerConfig, out_dir: Path, exp_name: str) -> dict[str, Any]:
    return {"logger_type": "csv", "logger_name": str(out_dir / "logs"), "experiment_name": exp_name}


@LOGGERS.register("wandb")
def _wandb(cfg: LoggerConfig, out_dir: Path, exp_name: str) -> dict[str, Any]:
    mode = os.environ.setdefault("WANDB_MODE", "offline")  # offline unless the user chose a mode
    os.environ.setdefault("WANDB_SILENT", "true")
    return {"logger_type": "wandb", "logger_name": str(out_dir), "experiment_name": exp_name,
            # a run of its own for each logger: N stacked agents log at once, and wandb's default in a
            # script hands the 2nd to Nth init the first agent's run
            "wandb_kwargs": {"offline": mode == "offline", "project": cfg.project, "log_env_packages": False,
                             "reinit": "create_new"}}


@LOGGERS.register("none")
def _none(cfg: LoggerConfig, out_dir: Path, exp_name: str) -> None:
    return None


def make_logger(cfg: LoggerConfig, out_dir: Path, exp_name: str):
    """A ``torchrl.record.loggers`` logger under ``out_dir``, or ``None`` for ``logger=none``."""
    kwargs = LOGGERS.get(cfg.kind)(cfg, Path(out_dir), exp_name)
    if kwargs is None:
        return None
    from torchrl.record.loggers import get_logger

    return get_logger(**kwargs)


def close_logger(logger) -> None:
    """Flush and close a logger: an offline wandb run is only complete after ``finish``."""
    experiment = getattr(logger, "experiment", None)
    if experiment is not None and hasattr(experiment, "finish"):
        experiment.finish()


class MetricsWriter:
    """Appends rows to a CSV; on resume, first keeps only the rows the checkpoint knows of."""

    def __init__(self, path: Path, columns: Sequence[str], keep_rows: int = 0):
        self.path, self.columns = Path(path), list(columns)
        if keep_rows and self.path.exists():
            with self.path.open(newline="") as fh:
                rows = list(csv.DictReader(fh))[:keep_rows]
            self._rewrite(rows)
        elif not keep_rows or not self.path.exists():
            self._rewrite([])

    def _rewrite(self, rows):
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)

    def write(self, rows: Sequence[dict]) -> None:
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=self.columns).writerows(rows)


def read_metrics(path: str | Path) -> list[dict[str, str]]:
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))
