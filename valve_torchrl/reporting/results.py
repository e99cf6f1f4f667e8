"""Readers of the result files the apps write: a reproduce run, a seeds study, a sweep.

Every reader returns plain dicts (or small dataclasses) that the pure functions of
``valve_torchrl.analysis`` take and whose results the renderers of ``valve_torchrl.reporting``
write. Nothing here runs a simulation or writes a file. A missing file is None (or listed as
missing), never a crash, except where nothing at all was found.

Layouts read:

- a reproduce run (:func:`load_results`, ``runs/reproduce/``)::

      train/training.json, train/.hydra/config.yaml, train/learning_curves.png
      eval/<experiment>/metrics.json, trace.csv, <experiment>.png      (single-case experiments)
      eval/<experiment>/metrics.json, <case>/..., <experiment>_grid.png  (multi-case experiments)
      stability/{ddpg,pid}/stability.json, stability_bode.png, stability_step.png
      frontier/<experiment>/frontier.json, frontier.png                  (Expt-1, 2 and 5)
      provenance.json                                                   (optional)

- a seeds study (:func:`load_seeds_study`, ``runs/reproduce-seeds/``, ``make reproduce-seeds``)::

      train/<job>/training.json, policy.pt              (the train multirun, one job per arm, seed)
      eval/<arm>_s<seed>/<experiment>/metrics.json      (the evaluate multirun of each policy)
      eval/pid/<experiment>/metrics.json                (the PID, once)
      stability/<arm>_s<seed>/stability.json            (optional)
      frontier/<experiment>/frontier.json, frontier.png  (every seed's policy overlaid; optional)

- a sweep (:func:`find_jobs`): ``<sweep_dir>/<job>/.hydra/{overrides,hydra}.yaml`` and
  ``training.json`` or ``error.txt``.

``python -m valve_torchrl.reporting.results training-runs DIR`` prints ``<arm>_s<seed><TAB><run
dir>`` per finished training run under ``DIR``: the seeds pipeline of the Makefile names its
evaluation and stability runs with it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from valve_torchrl.analysis.aggregate import PID, RL
from valve_torchrl.analysis.findings import TRACES, trace_summary
from valve_torchrl.analysis.front_comparison import EXPERIMENTS as FRONT_EXPERIMENTS
from valve_torchrl.analysis.front_comparison import FrontierRun
from valve_torchrl.analysis.sweep import SweepJob, job_metrics
from valve_torchrl.paper import EXPERIMENT_NAMES, EXPERIMENTS

log = logging.getLogger(__name__)

__all__ = [
    "Results",
    "TrainingRun",
    "find_jobs",
    "find_training_runs",
    "load_fronts",
    "load_results",
    "load_seeds_study",
    "read_json",
    "read_stability",
    "read_trace",
]


# ----------------------------------------------------------------------------- files
def read_json(path: Path) -> Any:
    """A JSON file's content, or None if it is absent or unreadable (logged)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        log.warning("cannot read %s: %s", path, err)
        return None


def read_stability(path: str | Path) -> dict:
    """``stability.json`` as a dict (it must exist: a figure cannot be drawn without it)."""
    return json.loads(Path(path).read_text())


def read_trace(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """``trace.csv`` (long format) as ``{controller: {column: (N,) array}}``."""
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    data = np.atleast_1d(data)
    names = [n for n in data.dtype.names if n != "controller"]
    out = {}
    for ctrl in dict.fromkeys(data["controller"].tolist()):
        rows = data[data["controller"] == ctrl]
        out[str(ctrl)] = {n: np.asarray(rows[n], dtype=float) for n in names}
    return out


def load_fronts(frontier_dir: str | Path, experiments=FRONT_EXPERIMENTS) -> dict[str, FrontierRun]:
    """``<frontier_dir>/<experiment>/frontier.json`` of each experiment that has one.

    Returns
    -------
    dict
        ``{experiment: FrontierRun}``; an absent file is left out, an unreadable one too (logged).
    """
    out = {}
    for expt in experiments:
        path = Path(frontier_dir) / expt / "frontier.json"
        doc = read_json(path)
        if doc is None:
            continue
        try:
            out[expt] = FrontierRun.from_json(doc, source=str(path))
        except (KeyError, IndexError, TypeError, ValueError) as err:
            log.warning("cannot read the front of %s: %s", path, err)
    return out


# --------------------------------------------------------------------- reproduce run
@dataclass
class Results:
    """Everything the report reads from one reproduce directory (None where absent)."""

    root: Path
    training: dict | None
    experiments: dict[str, dict | None]
    stability: dict[str, dict | None]
    provenance: dict | None
    traces: dict[str, dict] = field(default_factory=dict)
    fronts: dict[str, FrontierRun] = field(default_factory=dict)


def load_results(reproduce_dir: str | Path) -> Results:
    """Read the result files of a reproduce directory; absent files are None.

    Returns
    -------
    Results
        ``experiments`` maps every experiment of :data:`valve_torchrl.paper.EXPERIMENTS` to its
        ``metrics.json`` content; ``traces`` maps each trace the findings use
        (:data:`valve_torchrl.analysis.findings.TRACES`) to its ``trace_summary``; ``fronts``
        the frontier runs found under ``frontier/`` (:func:`load_fronts`).
    """
    root = Path(reproduce_dir)
    res = Results(
        root=root,
        training=read_json(root / "train" / "training.json"),
        experiments={e.name: read_json(root / "eval" / e.name / "metrics.json") for e in EXPERIMENTS},
        stability={c: read_json(root / "stability" / c / "stability.json") for c in (RL, PID)},
        provenance=read_json(root / "provenance.json"),
        fronts=load_fronts(root / "frontier"),
    )
    for key in TRACES:
        path = root / "eval" / key / "trace.csv"
        if path.is_file():
            try:
                res.traces[key] = trace_summary(read_trace(path))
            except (OSError, ValueError, KeyError) as err:
                log.warning("cannot read %s: %s", path, err)
    return res


# ----------------------------------------------------------------------- seeds study
@dataclass(frozen=True)
class TrainingRun:
    """One finished training run of a seeds study."""

    arm: str  # training.json "curriculum": graded | direct | ...
    seed: int
    run_dir: Path
    policy: Path

    @property
    def name(self) -> str:
        """``<arm>_s<seed>``: the run's folder under the study's ``eval/`` and ``stability/``."""
        return f"{self.arm}_s{self.seed}"


def find_training_runs(root: str | Path) -> list[TrainingRun]:
    """Every ``training.json`` under `root` that has a ``policy.pt`` beside it.

    Parameters
    ----------
    root : str or Path
        A Hydra multirun directory (``runs/reproduce-seeds/train/``) or any folder above runs.

    Returns
    -------
    list of TrainingRun
        Sorted by (arm, seed). A run without ``policy.pt`` (unfinished) is skipped, and so is a
        second run of the same (arm, seed); both are logged.
    """
    found: dict[tuple[str, int], TrainingRun] = {}
    for path in sorted(Path(root).rglob("training.json")):
        try:
            doc = json.loads(path.read_text())
            arm, seed = str(doc["curriculum"]), int(doc["seed"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            log.warning("skipping %s: %s", path, err)
            continue
        policy = path.parent / "policy.pt"
        if not policy.is_file():
            log.warning("skipping %s: no policy.pt beside it (unfinished run?)", path)
            continue
        if (arm, seed) in found:
            log.warning("skipping %s: %s seed %d already found at %s", path, arm, seed,
                        found[arm, seed].run_dir)
            continue
        found[arm, seed] = TrainingRun(arm, seed, path.parent, policy)
    return sorted(found.values(), key=lambda r: (r.arm, r.seed))


def _stability_margins(doc: dict) -> dict[str, Any]:
    """Plant fit, GM and PM of a ``stability.json``; an infinite margin (null + flag) is inf."""

    def margin(key: str) -> float | None:
        if doc.get(f"{key.split('_')[0]}_infinite"):
            return math.inf
        return doc.get(key)

    return {"plant_fit_percent": doc["P"]["fit_percent"], "gm_db": margin("gm_db"), "pm_deg": margin("pm_deg")}


def _evaluated_experiments(eval_root: Path) -> list[str]:
    """The experiments with a ``metrics.json`` under any ``eval/<name>/``, the paper's order first."""
    found = {p.parent.name for p in eval_root.glob("*/*/metrics.json")}
    return [e for e in EXPERIMENT_NAMES if e in found] + sorted(found - set(EXPERIMENT_NAMES))


def _metrics_of(path: Path, controller: str) -> dict | None:
    doc = read_json(path)
    if doc is None:
        return None
    if controller not in doc:
        raise KeyError(f"{path} has no controller {controller!r} (has {sorted(doc)}); evaluate it with "
                       f"controllers=[{controller}]")
    return doc[controller]


def load_seeds_study(seeds_dir: str | Path, experiments: list[str] | None = None) -> dict[str, Any]:
    """The training runs, evaluations and stability analyses of a seeds study, as on disk.

    Parameters
    ----------
    seeds_dir : str or Path
        The study (layout in the module doc): training runs under ``<seeds_dir>/train/`` (or
        anywhere below `seeds_dir` if there is no ``train/``), evaluations under ``eval/``.
    experiments : list of str, optional
        The experiments to read; None: every experiment evaluated under ``eval/``.

    Returns
    -------
    dict
        ``{"experiments", "runs": [{"arm", "seed", "name", "policy", "metrics": {experiment:
        {metric: value}}}], "pid": {experiment: {metric: value}}, "stability": {name: {"arm",
        "seed", "plant_fit_percent", "gm_db", "pm_deg"}}, "missing": [{"name", "experiment",
        "path"}], "fronts": {experiment: FrontierRun}}``: what
        :func:`valve_torchrl.analysis.aggregate.aggregate` takes. An evaluation not on disk is
        left out of ``metrics`` and listed under ``missing``; a frontier run not on disk is left
        out of ``fronts``.

    Raises
    ------
    FileNotFoundError
        No finished training run, or no evaluation of any of them (the message names the
        folders and the step that writes them).
    """
    seeds_dir = Path(seeds_dir)
    train_root = seeds_dir / "train" if (seeds_dir / "train").is_dir() else seeds_dir
    runs = find_training_runs(train_root)
    if not runs:
        raise FileNotFoundError(f"seeds_dir: no training.json with a policy.pt under {train_root}")
    eval_root = seeds_dir / "eval"
    experiments = list(experiments) if experiments else _evaluated_experiments(eval_root)
    missing: list[dict[str, str]] = []

    def read(name: str, controller: str) -> dict[str, dict]:
        got = {}
        for expt in experiments:
            path = eval_root / name / expt / "metrics.json"
            m = _metrics_of(path, controller)
            if m is None:
                missing.append({"name": name, "experiment": expt, "path": str(path)})
            else:
                got[expt] = m
        return got

    pid = read(PID, PID)
    out_runs = [{"arm": r.arm, "seed": r.seed, "name": r.name, "policy": str(r.policy),
                 "metrics": read(r.name, RL)} for r in runs]
    if not experiments or not any(r["metrics"] for r in out_runs):
        raise FileNotFoundError(
            f"seeds_dir: no evaluation of the {len(runs)} training runs under {eval_root} (expected "
            f"{eval_root}/<arm>_s<seed>/<experiment>/metrics.json, e.g. {eval_root}/{runs[0].name}/); "
            "`make reproduce-seeds` evaluates them (an evaluate multirun per policy)")
    for m in missing:
        log.warning("seeds aggregate: no evaluation of %s on %s (%s)", m["name"], m["experiment"], m["path"])
    stability = {}
    for r in runs:
        doc = read_json(seeds_dir / "stability" / r.name / "stability.json")
        if doc is not None:
            stability[r.name] = {"arm": r.arm, "seed": r.seed, **_stability_margins(doc)}
    return {"experiments": experiments, "runs": out_runs, "pid": pid, "stability": stability,
            "missing": missing, "fronts": load_fronts(seeds_dir / "frontier", experiments)}


# ----------------------------------------------------------------------------- sweep
def find_jobs(sweep_dir: str | Path) -> list[SweepJob]:
    """Every job directory directly under `sweep_dir` (those with ``.hydra/overrides.yaml``).

    Returns
    -------
    list of SweepJob
        Sorted by job number. Overrides of ``hydra.*`` and ``hydra/...`` are dropped (how a job
        ran, not what it computed).
    """
    jobs = []
    for ov_path in sorted(Path(sweep_dir).glob("*/.hydra/overrides.yaml")):
        run_dir = ov_path.parent.parent
        overrides = {}
        for item in yaml.safe_load(ov_path.read_text()) or []:
            key, _, value = str(item).partition("=")
            key = key.lstrip("+~")
            if not (key.startswith("hydra.") or key.startswith("hydra/")):
                overrides[key] = value
        hydra_yaml = yaml.safe_load((run_dir / ".hydra" / "hydra.yaml").read_text())
        num = int(hydra_yaml["hydra"]["job"]["num"])
        err_path, res_path = run_dir / "error.txt", run_dir / "training.json"
        if res_path.is_file():
            jobs.append(SweepJob(num, run_dir, overrides, "ok", metrics=job_metrics(json.loads(res_path.read_text()))))
        elif err_path.is_file():
            first = err_path.read_text().splitlines()[0] if err_path.stat().st_size else "unknown error"
            jobs.append(SweepJob(num, run_dir, overrides, "failed", error=first))
        else:
            jobs.append(SweepJob(num, run_dir, overrides, "unfinished"))
    return sorted(jobs, key=lambda j: j.num)


# ------------------------------------------------------------------------------- cli
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m valve_torchrl.reporting.results",
                                     description="List what a study holds, for the Makefile's pipelines.")
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("training-runs", help="<arm>_s<seed>\\t<run dir> per finished training run")
    p.add_argument("root", type=Path)
    args = parser.parse_args(argv)
    for run in find_training_runs(args.root):
        print(f"{run.name}\t{run.run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
