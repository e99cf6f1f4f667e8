"""Loggers: TorchRL's ``CSVLogger``/``WandbLogger`` for scalars, and the per-episode ``metrics.csv``.

``CSVLogger`` writes one CSV per scalar (``scalars/<key>.csv``), so the one-row-per-episode
``metrics.csv`` is written here. ``WandbLogger`` runs offline: it writes
``wandb/offline-run-*`` under the run directory and never touches the network.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

from valve_torchrl.config import LoggerConfig

__all__ = ["MetricsWriter", "close_logger", "make_logger", "read_metrics"]


def make_logger(cfg: LoggerConfig, out_dir: Path, exp_name: str):
    """A ``torchrl.record.loggers`` logger under ``out_dir``, or ``None`` for ``logger=none``."""
    if cfg.kind == "none":
        return None
    if cfg.kind == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=str(out_dir / "logs"))
    if cfg.kind == "wandb":
        os.environ["WANDB_MODE"] = "offline"  # never the network, whatever the shell says
        os.environ.setdefault("WANDB_SILENT", "true")
        from torchrl.record.loggers import WandbLogger

        return WandbLogger(exp_name=exp_name, offline=True, save_dir=str(out_dir), project=cfg.project,
                           log_env_packages=False)
    raise ValueError(f"logger.kind must be csv | wandb | none, got {cfg.kind!r}")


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
