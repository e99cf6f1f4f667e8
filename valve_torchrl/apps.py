"""What the five Hydra apps share around their task: provenance, refusals, errors, failed jobs.

Each app's YAML registers :class:`RunGuard` and turns Hydra's own provenance writing off::

    hydra:
      output_subdir: null       # .hydra/ is written by RunGuard, after the no-overwrite check
      callbacks:
        run_guard:
          _target_: valve_torchrl.apps.RunGuard
          app: train            # train | evaluate | stability | frontier | report

Why a callback and ``output_subdir: null``: Hydra writes ``.hydra/config.yaml``, ``hydra.yaml``
and ``overrides.yaml`` into the run directory before the task runs, so a run refused because
its directory already holds results used to overwrite the provenance of those results (the
report hashes ``train/.hydra/config.yaml``). Hydra's callbacks cannot stop a task (it turns their
exceptions into warnings), so the refusal stays with the app's own guard, and the callback writes
the three files, byte for byte what Hydra would, only where that guard lets the run go on:

- a directory without results: written (over a ``.hydra/`` left by an attempt that produced
  nothing);
- a directory with results, ``resume=false``: nothing is written; the app refuses;
- a directory with results, ``resume=true``: the provenance of the run being continued is kept
  (written only if it has none, and never for evaluate and stability, whose resume checks the
  results against that provenance: results without one stay without, and that check refuses them).

Around every job it also:

- writes ``error.txt`` into a failed multirun job's directory (any app), except where the job
  was refused (a user error, below) in a directory that already held results, which is left as it
  was (a refused ``resume=true`` must not mark a finished run as failed); a job that succeeds
  removes the ``error.txt`` of an earlier failure;
- makes a user error (a bad config value, a refused directory, a missing or corrupt checkpoint or
  policy file) print its message alone, without a Python traceback, and exit non-zero;
  ``HYDRA_FULL_ERROR=1`` still raises it with its traceback (Hydra's ``CompactHydraException``);
- lists every failed job of a multirun at its end (Hydra re-raises the first one only).

:func:`run_evaluation_job` and :func:`run_stability_job` are the evaluate and stability apps' tasks
with ``resume=true``: finished jobs are skipped, unfinished ones redone.
"""

from __future__ import annotations

import atexit
import copy
import json
import logging
import shutil
import sys
import traceback
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from hydra.core.utils import JobReturn, JobStatus
from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, open_dict, read_write

from valve_torchrl.config.compare import config_differences
from valve_torchrl.io import RunDirError, atomic_write_text, read_json

log = logging.getLogger(__name__)

__all__ = ["APPS", "AppError", "RunGuard", "config_differences", "results_on_disk", "run_evaluation_job",
           "run_stability_job"]

APPS = ("train", "evaluate", "stability", "frontier", "report")
# The apps whose resume=true checks results against their stored .hydra/config.yaml (run_evaluation_job,
# run_stability_job): RunGuard must not write one over results that have none.
PROVENANCE_CHECKED = ("evaluate", "stability")
PROVENANCE = ("config.yaml", "hydra.yaml", "overrides.yaml")
FAILED_DIR = ".failed_jobs"  # in a multirun's sweep directory, while it runs: one file per failed job


class AppError(CompactHydraException):
    """A user error of an app: Hydra prints its message alone (``HYDRA_FULL_ERROR=1``: the traceback)."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors whose message is the whole story for a user: bad input, named by key or path."""
    from omegaconf.errors import OmegaConfBaseException

    from valve_torchrl.checkpoint import CheckpointError
    from valve_torchrl.config import ConfigError
    from valve_torchrl.controllers.policy import PolicyError

    return ConfigError, RunDirError, CheckpointError, PolicyError, FileNotFoundError, OmegaConfBaseException


# ------------------------------------------------------------------------ the app's guards
def results_on_disk(app: str, cfg: DictConfig, out_dir: str | Path) -> list[str]:
    """The results in ``out_dir`` that the app's own no-overwrite guard refuses to run over.

    The same names as the guards (``run_training``, ``run_evaluation``, ``run_stability``), so
    that this callback and the app agree on which runs go on; ``resume`` is the caller's.
    """
    out_dir = Path(out_dir)
    if app == "train":
        from valve_torchrl.training.plan import AGENTS_FILE
        from valve_torchrl.training.stage import STAGE_FILES

        names: list[str] = [*STAGE_FILES, "stages", "training.json", AGENTS_FILE]
    elif app == "evaluate":
        from valve_torchrl.evaluation import RESULT_FILES

        cases = list(cfg.get("cases") or {})
        names = [*RESULT_FILES, *(f"{case}/{n}" for case in cases for n in RESULT_FILES)]
    elif app == "stability":
        from valve_torchrl.stability_run import FIGURE_FILES, RESULT_FILES

        names = [*RESULT_FILES, *FIGURE_FILES]
    elif app == "frontier":
        from valve_torchrl.frontier_evaluation import RESULT_FILES

        names = list(RESULT_FILES)
    else:  # the report writes into its targets, each run logging into a fresh directory
        names = []
    return [n for n in names if (out_dir / n).exists()]


def _task_config(config: DictConfig) -> DictConfig:
    """The task's config as ``hydra.core.utils.run_job`` makes it: the config without ``hydra``."""
    task_cfg = copy.deepcopy(config)
    with read_write(task_cfg), open_dict(task_cfg):
        del task_cfg["hydra"]
    return task_cfg


def write_provenance(config: DictConfig, out_dir: Path, subdir: str = ".hydra") -> Path:
    """``config.yaml``, ``hydra.yaml`` and ``overrides.yaml``, as ``run_job`` would write them."""
    where = out_dir / subdir
    texts = {
        "config.yaml": OmegaConf.to_yaml(_task_config(config)),
        "hydra.yaml": OmegaConf.to_yaml(copy.deepcopy(HydraConfig.instance().cfg)),
        "overrides.yaml": OmegaConf.to_yaml(config.hydra.overrides.task),
    }
    for name, text in texts.items():
        atomic_write_text(where / name, text)
    return where


# ------------------------------------------------------------------------------ callback
class RunGuard(Callback):
    """Hydra callback of the apps: provenance after the guard, ``error.txt``, clear errors.

    Parameters
    ----------
    app : str
        One of :data:`APPS`: whose results guard the directory.
    subdir : str
        Where the provenance goes, relative to the run directory (Hydra's ``.hydra``).
    """

    def __init__(self, app: str, subdir: str = ".hydra") -> None:
        if app not in APPS:
            raise ValueError(f"RunGuard app must be one of {APPS}, got {app!r}")
        self.app, self.subdir = app, subdir
        self.sweep_dir: str | None = None  # set in the main process, carried to the jobs
        self._reported = False
        self._held_results: set[str] = set()  # the output dirs of this process's jobs that held results at their start

    # ---- single jobs (in the process that runs the job: the main one, or a launcher's worker)
    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        out_dir = Path(config.hydra.runtime.output_dir)
        resume = bool(config.get("resume", False))
        found = results_on_disk(self.app, config, out_dir)
        if found:
            self._held_results.add(str(out_dir))
        if found and not resume:
            log.info("%s holds %s: the run is refused and its provenance left as it was", out_dir, found)
            return
        if config.hydra.output_subdir is not None:  # Hydra has written it already (an override)
            return
        if found and (out_dir / self.subdir / "config.yaml").exists():  # resume=true over results
            log.info("resume: keeping the provenance of the run being continued (%s); this invocation's "
                     "overrides: %s", out_dir / self.subdir, list(config.hydra.overrides.task))
        elif found and self.app in PROVENANCE_CHECKED:
            log.info("resume: %s holds %s without provenance; none is written, so the app's check refuses them",
                     out_dir, found)
        else:  # no results here: whatever .hydra/ an attempt left describes nothing on disk
            write_provenance(config, out_dir, self.subdir)

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        if job_return.status != JobStatus.FAILED:
            if job_return.status == JobStatus.COMPLETED:  # a failure this run replaced
                (Path(config.hydra.runtime.output_dir) / "error.txt").unlink(missing_ok=True)
            return
        # The getter re-raises a failed job's exception; the field holds it.
        exc = job_return._return_value
        if not isinstance(exc, BaseException):
            return
        multirun = config.hydra.mode == RunMode.MULTIRUN
        if multirun:
            self._record_failure(config, exc)
        if isinstance(exc, _user_errors()):
            message = f"{type(exc).__name__}: {exc}" if not isinstance(exc, AppError) else str(exc)
            wrapped = AppError(message)  # Hydra adds its own line about HYDRA_FULL_ERROR=1
            wrapped.__cause__ = exc
            job_return.return_value = wrapped

    def _record_failure(self, config: DictConfig, exc: BaseException) -> None:
        out_dir = Path(config.hydra.runtime.output_dir)
        text = f"{type(exc).__name__}: {exc}"
        # A job refused in a directory that held results leaves it as it was (a refused resume of a
        # finished run is not a failure of that run); a refused directory is always left alone.
        refused = isinstance(exc, RunDirError) or (str(out_dir) in self._held_results and isinstance(exc, _user_errors()))
        if not refused:
            atomic_write_text(out_dir / "error.txt",
                              text + "\n\n" + "".join(traceback.format_exception(exc)))
        sweep_dir = Path(self.sweep_dir or str(config.hydra.sweep.dir))
        num = int(config.hydra.job.num)
        log.error("job %d failed: %s", num, text)
        atomic_write_text(sweep_dir / FAILED_DIR / f"{num:06d}.json",
                          json.dumps({"num": num, "dir": str(out_dir), "error": text}))

    # ---- multiruns (in the main process)
    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self.sweep_dir = str(config.hydra.sweep.dir)
        shutil.rmtree(Path(self.sweep_dir) / FAILED_DIR, ignore_errors=True)  # an earlier run's list
        # Hydra calls on_multirun_end only when no job failed: the sweeper re-raises the first
        # failure and the process exits. So the list is also printed at exit.
        atexit.register(self.report_failures)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self.report_failures()

    def report_failures(self, stream=None) -> list[dict]:
        """Print every failed job of this multirun (once), and forget the list."""
        if self._reported or self.sweep_dir is None:
            return []
        self._reported = True
        where = Path(self.sweep_dir) / FAILED_DIR
        failed = [json.loads(p.read_text()) for p in sorted(where.glob("*.json"))] if where.is_dir() else []
        shutil.rmtree(where, ignore_errors=True)
        if failed:
            lines = [f"{len(failed)} job(s) of this multirun failed:"]
            lines += [f"  job {f['num']} ({f['dir']}): {_indent(f['error'])}" for f in failed]
            print("\n".join(lines), file=stream or sys.stderr, flush=True)
        return failed


def _indent(text: str) -> str:
    return text.replace("\n", "\n      ")


# ------------------------------------------------------------------ evaluate with resume
def run_evaluation_job(cfg: DictConfig, out_dir: str | Path) -> dict[str, Any]:
    """The evaluate app's task: ``run_evaluation``, or with ``resume=true`` its continuation.

    With ``resume=true`` a finished job (its ``metrics.json`` and, with figures, its figure are
    on disk) is skipped and its metrics returned; an unfinished one (killed mid-way) loses its
    partial results and runs again, and one without results (it failed, or never ran) simply
    runs. A job with results, finished or not, must have been run with this config (its
    ``.hydra/config.yaml``, ``resume`` aside), and a finished one's policy file must be older
    than its results; otherwise it is refused, naming what differs, and nothing is touched.
    """
    from valve_torchrl.entry import evaluation_plan
    from valve_torchrl.evaluation import run_evaluation

    out_dir = Path(out_dir)
    plan = evaluation_plan(cfg)  # typed, and refused on bad input, before anything is touched
    if not cfg.get("resume") or not results_on_disk("evaluate", cfg, out_dir):
        return run_evaluation(plan, out_dir)
    _check_same_config(cfg, out_dir)
    metrics = out_dir / "metrics.json"
    if _evaluation_finished(cfg, out_dir):
        _check_inputs_older(cfg, metrics)
        log.info("resume: %s is finished; skipped", out_dir)
        return json.loads(metrics.read_text())
    removed = _remove_partial_evaluation(cfg, out_dir)
    if removed:
        log.info("resume: %s is unfinished; redoing it (removed %s)", out_dir, removed)
    return run_evaluation(plan, out_dir)


# ----------------------------------------------------------------- stability with resume
def run_stability_job(cfg: DictConfig, out_dir: str | Path) -> dict[str, Any]:
    """The stability app's task: ``run_stability``, or with ``resume=true`` its continuation.

    The same rules as :func:`run_evaluation_job`: a finished analysis (``stability.json``,
    ``stability_data.npz`` and, with figures, every figure) is skipped and its document returned;
    an unfinished one loses its partial files and runs again; results of another config, or
    older than the policy file, are refused and left as they are.
    """
    from valve_torchrl.entry import stability_config
    from valve_torchrl.stability_run import FIGURE_FILES, RESULT_FILES, run_stability

    out_dir = Path(out_dir)
    typed = stability_config(cfg)  # typed (a bad value is refused when run_stability validates it)
    if not cfg.get("resume") or not results_on_disk("stability", cfg, out_dir):
        return run_stability(typed, out_dir)
    _check_same_config(cfg, out_dir)
    doc = out_dir / "stability.json"
    expected = [*RESULT_FILES, *(FIGURE_FILES if cfg.get("figures", True) else ())]
    if all(whole_file(out_dir / name) for name in expected):
        _check_inputs_older(cfg, doc)
        log.info("resume: %s is finished; skipped", out_dir)
        return json.loads(doc.read_text())
    removed = [name for name in (*RESULT_FILES, *FIGURE_FILES) if (out_dir / name).is_file()]
    for name in removed:
        (out_dir / name).unlink()
    log.info("resume: %s is unfinished; redoing it (removed %s)", out_dir, removed)
    return run_stability(typed, out_dir)


def _expected_figure(cfg: DictConfig, out_dir: Path) -> Path:
    return out_dir / (f"{cfg.experiment}_grid.png" if cfg.get("cases") else f"{cfg.experiment}.png")


_PNG_END = b"IEND\xaeB`\x82"  # a PNG's last chunk: matplotlib's savefig writes in place, so a kill can cut it


def whole_file(path: Path) -> bool:
    """Whether ``path`` is there and complete: a PNG must end with its ``IEND`` chunk (the other
    results are written through a temporary file and a rename, so they are whole when present)."""
    if not path.is_file():
        return False
    if path.suffix != ".png":
        return True
    with path.open("rb") as fh:
        fh.seek(max(0, path.stat().st_size - len(_PNG_END)))
        return fh.read() == _PNG_END


def _evaluation_finished(cfg: DictConfig, out_dir: Path) -> bool:
    """``metrics.json`` at the top is written last but for the figure (run_evaluation); one that
    cannot be read (truncated, malformed) is no result: the job is redone."""
    if read_json(out_dir / "metrics.json") is None:
        return False
    return not cfg.get("figures", True) or whole_file(_expected_figure(cfg, out_dir))


def _remove_partial_evaluation(cfg: DictConfig, out_dir: Path) -> list[str]:
    from valve_torchrl.evaluation import RESULT_FILES

    dirs = [out_dir, *(out_dir / case for case in (cfg.get("cases") or {}))]
    doomed = [p for d in dirs for p in (*(d / n for n in RESULT_FILES), *d.glob("*.png")) if p.is_file()]
    for p in doomed:
        p.unlink()
    return [str(p.relative_to(out_dir)) for p in doomed]


def _check_same_config(cfg: DictConfig, out_dir: Path) -> None:
    stored_path = out_dir / ".hydra" / "config.yaml"
    if not stored_path.is_file():
        raise RunDirError(f"{out_dir} holds results but no .hydra/config.yaml, so resume=true cannot check "
                          "that they come from this config; move the directory or run without resume")
    stored = OmegaConf.to_container(OmegaConf.load(stored_path), resolve=False)
    diffs = config_differences(stored, OmegaConf.to_container(cfg, resolve=False))
    if diffs:
        raise RunDirError(f"{out_dir} was run with another config, so resume=true refuses it:\n  "
                          + "\n  ".join(diffs[:20]) + ("\n  ..." if len(diffs) > 20 else ""))


def _check_inputs_older(cfg: DictConfig, metrics: Path) -> None:
    """A policy file newer than the job's results: they came from another policy."""
    paths = {cfg.get("policy"), (cfg.get("controller") or {}).get("path")}
    done = metrics.stat().st_mtime
    for p in filter(None, paths):
        if Path(p).is_file() and Path(p).stat().st_mtime > done:
            raise RunDirError(f"{metrics.parent}: policy {p} changed after this job finished, so its results "
                              "came from another policy; resume=true refuses to keep them. Move the directory "
                              "or run without resume")
