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
import dataclasses
import hashlib
import json
import logging
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from valve_torchrl.analysis import study as study_analysis
from valve_torchrl.analysis.aggregate import PID, RL
from valve_torchrl.analysis.findings import TRACES, trace_summary
from valve_torchrl.analysis.front_comparison import EXPERIMENTS as FRONT_EXPERIMENTS
from valve_torchrl.analysis.front_comparison import FrontierRun, Fronts
from valve_torchrl.analysis.sweep import SweepJob, job_metrics
from valve_torchrl.config.compare import flatten, ignored, train_defaults
from valve_torchrl.io import read_json
from valve_torchrl.paper import EXPERIMENT_NAMES, EXPERIMENTS
from valve_torchrl.training.plan import AGENTS_FILE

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
def read_stability(path: str | Path) -> dict:
    """``stability.json`` as a dict (it must exist: a figure cannot be drawn without it)."""
    return json.loads(Path(path).read_text())


def read_trace(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """``trace.csv`` (long format) as ``{controller: {column: (N,) array}}``.

    Raises
    ------
    ValueError
        The file cannot be parsed (truncated by a kill, malformed); the message names it
        (numpy's own names only a line number).
    """
    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    except ValueError as err:
        raise ValueError(f"{path}: present but unreadable (truncated or malformed CSV): {err}") from err
    data = np.atleast_1d(data)
    names = [n for n in data.dtype.names if n != "controller"]
    out = {}
    for ctrl in dict.fromkeys(data["controller"].tolist()):
        rows = data[data["controller"] == ctrl]
        out[str(ctrl)] = {n: np.asarray(rows[n], dtype=float) for n in names}
    return out


def load_fronts(frontier_dir: str | Path, experiments=FRONT_EXPERIMENTS) -> Fronts:
    """``<frontier_dir>/<experiment>/frontier.json`` of each experiment that has one.

    Returns
    -------
    dict
        :class:`~valve_torchrl.analysis.front_comparison.Fronts`, ``{experiment: FrontierRun}``;
        an absent file is left out, an unreadable or malformed one too, and one whose
        ``experiment`` is another (logged, and named with why in ``problems``).
    """
    out, problems = {}, {}
    for expt in experiments:
        path = Path(frontier_dir) / expt / "frontier.json"
        doc = read_json(path)
        if doc is None:
            if path.is_file():
                problems[expt] = f"{path} present but unreadable (truncated or malformed JSON)"
            continue
        if doc.get("experiment") not in (None, expt):  # copied into the wrong folder: no front of expt
            log.error("%s is the front of %s, not of %s: left out", path, doc.get("experiment"), expt)
            problems[expt] = f"{path} is the front of {doc.get('experiment')}, not of {expt}"
            continue
        try:
            out[expt] = FrontierRun.from_json(doc, source=str(path))
        except (KeyError, IndexError, TypeError, ValueError) as err:
            log.warning("cannot read the front of %s: %s", path, err)
            problems[expt] = f"{path} present but malformed ({type(err).__name__}: {err})"
    return Fronts(out, problems=problems)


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


def stale_results(reproduce_dir: str | Path) -> list[str]:
    """The evaluations and fronts of a reproduce directory older than its ``train/policy.pt``
    (relative paths, sorted): results of an earlier policy, as a retrain leaves them (the Makefile
    refuses to go on over them; the report, which reads what is there, says so)."""
    root = Path(reproduce_dir)
    policy = root / "train" / "policy.pt"
    if not policy.is_file():
        return []
    trained = policy.stat().st_mtime
    paths = [*root.glob("eval/*/metrics.json"), *root.glob("frontier/*/frontier.json")]
    return sorted(str(p.relative_to(root)) for p in paths if p.stat().st_mtime < trained)


# ----------------------------------------------------------------------- seeds study
@dataclass(frozen=True)
class TrainingRun:
    """One finished training run of a seeds study or of a study (:func:`load_study`).

    ``arm`` is training.json's ``curriculum`` (graded | direct | ...) for a seeds study, and the
    job's overrides minus the seed (:func:`job_arm`) for a study; ``key`` is what tells two arms
    apart (the arm itself, or the hash of the job's resolved config minus the seed); ``rel`` is
    the job's folder relative to the searched root (a study names its evaluations with it).
    """

    arm: str
    seed: int
    run_dir: Path
    policy: Path
    key: str = ""
    rel: str = ""

    @property
    def name(self) -> str:
        """``<arm>_s<seed>``: the run's folder under the seeds study's ``eval/`` and ``stability/``."""
        return f"{self.arm}_s{self.seed}"


#: Overrides that say how a job ran, not what it computed: left out of a study's arm (and of its
#: key). ``curriculum.budget_scale`` is left out of the arm's name only: the study reports it apart.
RUN_KEYS = ("seed", "resume", "threads", "train.progress", "train.agents")
_LABEL_SKIP = ("curriculum.budget_scale",)


def job_overrides(run_dir: str | Path) -> dict[str, str]:
    """A job's ``.hydra/overrides.yaml`` as ``{key: value}``, without ``hydra.*``/``hydra/...``
    (how a job ran) and with ``+``/``~`` prefixes stripped; ``{}`` if the file is absent."""
    path = Path(run_dir) / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return {}
    out = {}
    for item in yaml.safe_load(path.read_text()) or []:
        key, _, value = str(item).partition("=")
        key = key.lstrip("+~")
        if not (key.startswith("hydra.") or key.startswith("hydra/")):
            out[key] = value
    return out


def job_arm(run_dir: str | Path) -> tuple[str, str]:
    """A study job's arm: ``(name, key)``.

    The name is the job's overrides minus :data:`RUN_KEYS` (the seed among them) and the budget,
    the sweep first (``"wear_combo: action=incremental"``: the sweep file's fixed keys are part
    of the arm); ``"default"`` when nothing is left. The key is the sha1 of the job's resolved
    ``.hydra/config.yaml`` (keys newer than the job at their schema defaults) minus
    :data:`RUN_KEYS`, so that two jobs that compute the same thing are one arm however their
    command lines said it (a confirmation sweep's seeds join the screen's arm), and two that
    differ are two arms even when their overrides read alike.

    Raises
    ------
    FileNotFoundError
        The job has no ``.hydra/config.yaml`` (not a Hydra job).
    """
    run_dir = Path(run_dir)
    cfg_path = run_dir / ".hydra" / "config.yaml"
    if not cfg_path.is_file():
        raise FileNotFoundError(f"{cfg_path}: no such file (a study's arm is read from each job's .hydra/)")
    # A key newer than the job reads at its default (train_defaults), as a resume reads it
    stored = {**train_defaults(), **flatten(yaml.safe_load(cfg_path.read_text()) or {})}
    cfg = {k: v for k, v in stored.items() if not ignored(k, RUN_KEYS)}
    key = hashlib.sha1(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:12]
    ov = {k: v for k, v in job_overrides(run_dir).items() if k not in RUN_KEYS and k not in _LABEL_SKIP}
    sweep = ov.pop("sweep", None)
    words = " ".join(f"{k}={v}" for k, v in sorted(ov.items())) or "default"
    return (f"{sweep}: {words}" if sweep else words), key


def find_training_runs(root: str | Path, arm_by: str = "curriculum") -> list[TrainingRun]:
    """Every ``training.json`` under `root` that has a ``policy.pt`` beside it.

    Parameters
    ----------
    root : str or Path
        A Hydra multirun directory (``runs/reproduce-seeds/train/``) or any folder above runs.
    arm_by : {"curriculum", "overrides"}
        What names a run's arm: training.json's ``curriculum`` (the seeds study: graded, direct),
        or the job's overrides minus the seed (:func:`job_arm`; a study of several sweeps).

    Returns
    -------
    list of TrainingRun
        Sorted by (arm, seed). A run without ``policy.pt`` (unfinished) is skipped, and so is a
        second run of the same (arm, seed); both are logged.
    """
    if arm_by not in ("curriculum", "overrides"):
        raise ValueError(f"arm_by: {arm_by!r}, expected 'curriculum' or 'overrides'")
    root = Path(root)
    found: dict[tuple[str, int], TrainingRun] = {}
    for path in sorted(root.rglob("training.json")):
        try:
            doc = json.loads(path.read_text())
            seed = int(doc["seed"])
            if arm_by == "curriculum":
                arm = key = str(doc["curriculum"])
            else:
                arm, key = job_arm(path.parent)
        except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as err:
            log.warning("skipping %s: %s", path, err)
            continue
        policy = path.parent / "policy.pt"
        if not policy.is_file():
            log.warning("skipping %s: no policy.pt beside it (unfinished run?)", path)
            continue
        if (key, seed) in found:
            log.warning("skipping %s: %s seed %d already found at %s", path, arm, seed,
                        found[key, seed].run_dir)
            continue
        found[key, seed] = TrainingRun(arm, seed, path.parent, policy, key=key,
                                       rel=path.parent.relative_to(root).as_posix())
    runs = list(found.values())
    if arm_by == "overrides":
        # One name per key: the name of its first job (the lowest seed, then the path), so that the
        # seeds of a confirmation sweep carry the screen's name.
        first: dict[str, str] = {}
        for r in sorted(runs, key=lambda r: (r.seed, r.rel)):
            first.setdefault(r.key, r.arm)
        # Same words, another config: the budget tells them apart when it differs (a screen and its
        # full-budget confirmation, "wear_obs: obs=history @ budget 0.2"), else the config's sha1
        keys_of: dict[str, list[str]] = {}
        for k, name in first.items():
            keys_of.setdefault(name, []).append(k)
        run_of = {r.key: r.run_dir for r in runs}
        taken: dict[str, str] = {}
        for name, keys in keys_of.items():
            budget = {k: _budget_of(run_of[k]) for k in keys} if len(keys) > 1 else {}  # read where names collide
            by_budget = len(set(budget.values())) == len(keys)
            for k in keys:
                taken[k] = name if len(keys) == 1 else (f"{name} @ budget {budget[k]:g}" if by_budget
                                                        else f"{name} [{k[:6]}]")
        runs = [TrainingRun(taken[r.key], r.seed, r.run_dir, r.policy, r.key, r.rel) for r in runs]
    return sorted(runs, key=lambda r: (r.arm, r.seed))


def _budget_of(run_dir: Path) -> float:
    """A job's ``curriculum.budget_scale`` from its ``.hydra/config.yaml`` (1 when it has none)."""
    cfg = yaml.safe_load((Path(run_dir) / ".hydra" / "config.yaml").read_text()) or {}
    return float((cfg.get("curriculum") or {}).get("budget_scale", 1.0))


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


# ----------------------------------------------------------------------------- study
def _run_config(run: TrainingRun) -> dict[str, Any]:
    """What a study needs of a run's resolved ``.hydra/config.yaml``."""
    path = run.run_dir / ".hydra" / "config.yaml"
    cfg = yaml.safe_load(path.read_text()) or {}
    try:
        valve, reward, curriculum = cfg["valve"], cfg["reward"], cfg["curriculum"]
        return {"reading": cfg.get("reading", "paper_text"),
                "own_valve": study_analysis.valve_name(valve["clip"], valve["boundary"]),
                "stop_range": [float(reward.get("min_flow", 0.0)), float(reward["max_flow"])],
                "budget_scale": float(curriculum.get("budget_scale", 1.0)),
                "curriculum": str(curriculum.get("name", "")) or None}
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: {err}") from err


def _study_runs(study_dir: Path) -> list[tuple[TrainingRun, dict[str, Any]]]:
    train_root = study_dir / "train"
    runs = find_training_runs(train_root, arm_by="overrides") if train_root.is_dir() else []
    if not runs:
        raise FileNotFoundError(f"study_dir: no training.json with a policy.pt under {train_root} "
                                "(`make study-<name>` trains the study's sweeps there)")
    return [(r, _run_config(r)) for r in runs]


def study_valves_of(cfg: Mapping[str, Any]) -> list[str]:
    """The valve models a run is evaluated on: its own, then the clipped one if that differs."""
    return list(dict.fromkeys([cfg["own_valve"], study_analysis.CLIPPED]))


def _valves_used(runs: Sequence[tuple[TrainingRun, Mapping[str, Any]]]) -> list[str]:
    """The valve models the runs are evaluated on, in :data:`~valve_torchrl.analysis.study.VALVES`'s order."""
    used = {v for _, cfg in runs for v in study_valves_of(cfg)}
    return [v for v in study_analysis.VALVES if v in used]


def study_eval_dir(study_dir: str | Path, run_rel: str, valve: str) -> Path:
    """``<study>/eval/<sweep>/<job>/<valve>/``: one evaluate multirun of a policy on a valve model."""
    return Path(study_dir) / "eval" / run_rel / valve


def study_evaluations(study_dir: str | Path, experiments=study_analysis.EXPERIMENTS) -> list[tuple[Path, str]]:
    """The evaluations a study still lacks: ``[(eval dir, evaluate overrides)]``.

    The PID once per valve model in use (``eval/pid/<valve>/``), then each finished policy on each
    of its valve models: its own under ``reading=<its reading>`` with its ``valve.*`` keys, the
    clipped one under ``reading=paper_text``. An evaluation counts as done when each experiment
    has its ``metrics.json``.
    """
    study_dir = Path(study_dir)
    runs = _study_runs(study_dir)
    todo = []

    def lacks(d: Path) -> bool:  # an unreadable metrics.json is no result (the evaluate app redoes it)
        return any(read_json(d / e / "metrics.json") is None for e in experiments)

    def valve_keys(valve: str) -> str:
        v = study_analysis.VALVES[valve]
        return f"valve.clip={str(v['clip']).lower()} valve.boundary={v['boundary']}"

    valves = _valves_used(runs)
    for valve in valves:
        d = study_dir / "eval" / PID / valve
        if lacks(d):
            todo.append((d, f"controllers=[pid] reading=paper_text {valve_keys(valve)}"))
    for run, cfg in runs:
        for valve in study_valves_of(cfg):
            d = study_eval_dir(study_dir, run.rel, valve)
            reading = cfg["reading"] if valve == cfg["own_valve"] else "paper_text"
            if lacks(d):
                todo.append((d, f"controllers=[ddpg] policy={run.policy} reading={reading} "
                                f"{valve_keys(valve)}"))
    return todo


def load_study(study_dir: str | Path, experiments: Sequence[str] = study_analysis.EXPERIMENTS) -> dict[str, Any]:
    """The training runs, evaluations and fronts of a study, as on disk.

    Layout (``make study-<name>``)::

        train/<sweep>/<job>/.hydra/{config,overrides}.yaml, training.json, policy.pt
        eval/<sweep>/<job>/<valve>/<experiment>/metrics.json, trace.csv    (<valve>: clipped | unclipped)
        eval/pid/<valve>/<experiment>/metrics.json
        frontier/<valve>/<experiment>/frontier.json                           (optional)

    Returns
    -------
    dict
        What :func:`valve_torchrl.analysis.study.study_aggregate` takes (its docstring has the
        keys); each evaluation adds :func:`~valve_torchrl.analysis.study.trace_facts` of its
        ``trace.csv`` to its metrics.

    Raises
    ------
    FileNotFoundError
        No finished training run; or a finished run, or the PID, without its evaluation on one of
        its valve models and experiments (the message names the path and the step that writes it).
        A front not on disk is not an error: the aggregate says the front was not run.
    ValueError
        A run's config holds a valve model the study does not know (the message names the file).
    """
    study_dir = Path(study_dir)
    runs = _study_runs(study_dir)
    hint = "`make study-<name>` evaluates every finished run (the study's evaluation step)"

    def metrics(d: Path, controller: str, *, trace: bool) -> dict[str, dict]:
        got = {}
        for expt in experiments:
            path = d / expt / "metrics.json"
            m = _metrics_of(path, controller)
            if m is None and path.is_file():
                raise ValueError(f"{path}: present but unreadable (truncated or malformed JSON); {hint}: "
                                 "it evaluates that run again")
            if m is None:
                raise FileNotFoundError(f"{path}: no such evaluation; {hint}")
            if trace:
                tpath = d / expt / "trace.csv"
                if not tpath.is_file():
                    raise FileNotFoundError(f"{tpath}: no such trace (the study reads the last "
                                            f"{study_analysis.TAIL_S:g} s and the flow's range from it); {hint}")
                tr = read_trace(tpath)
                if controller not in tr:
                    raise KeyError(f"{tpath} has no controller {controller!r} (has {sorted(tr)})")
                m = {**m, **study_analysis.trace_facts(tr[controller])}
            got[expt] = m
        return got

    out_runs, valves = [], {}
    for run, cfg in runs:
        evals = {}
        for valve in study_valves_of(cfg):
            valves[valve] = True
            evals[valve] = metrics(study_eval_dir(study_dir, run.rel, valve), RL, trace=True)
        # The stages' own clocks (carried in their checkpoints): every process's time, across kills
        # and resumes; wall_s counts only the processes that finished the run. Older records
        # without stage_wall_s: their wall_s.
        record = read_json(run.run_dir / "training.json") or {}
        wall = record.get("stage_wall_s", record.get("wall_s"))
        out_runs.append({"arm": run.arm, "key": run.key, "seed": run.seed, "name": run.rel,
                         "policy": str(run.policy), "train_wall_s": wall, **cfg, "evals": evals})
    pid = {v: metrics(study_dir / "eval" / PID / v, PID, trace=False) for v in valves}
    fronts = {v: load_fronts(study_dir / "frontier" / v, experiments) for v in valves}
    return {"study": str(study_dir), "experiments": list(experiments), "runs": out_runs, "pid": pid,
            "fronts": fronts}


# ----------------------------------------------------------------------------- sweep
def find_jobs(sweep_dir: str | Path) -> list[SweepJob]:
    """Every job directory directly under `sweep_dir` (those with ``.hydra/overrides.yaml``).

    A job that trained several agents (``train.agents > 1``: ``agents.json`` in its directory)
    counts as its agents, each a job of its own: each agent's directory holds its separate run's
    ``.hydra/`` (its seed, its axis values) and its ``training.json``. An agent whose directory is
    not there yet is unfinished, and every agent of a failed job has failed.

    Returns
    -------
    list of SweepJob
        In the order of the job numbers, a job's agents in the order of their index, each with
        its job's number. Overrides of ``hydra.*`` and ``hydra/...`` are dropped (how a job
        ran, not what it computed).
    """
    found = []
    for ov_path in Path(sweep_dir).glob("*/.hydra/overrides.yaml"):
        run_dir = ov_path.parent.parent
        err_path = run_dir / "error.txt"
        error = None
        if err_path.is_file():
            error = err_path.read_text().splitlines()[0] if err_path.stat().st_size else "unknown error"
        listing = read_json(run_dir / AGENTS_FILE)
        if listing is None:
            found.append(((_job_num(run_dir), 0), _job(run_dir, error, {})))
            continue
        # An agent not started yet has no .hydra/: its separate run's overrides, from the listing
        shared = {key: value for key, value in job_overrides(run_dir).items()
                  if key not in ("train.agents", "train.axes")}
        num = _job_num(run_dir)
        for k, agent in enumerate(listing["agents"]):
            planned = {**shared, "seed": str(agent["seed"]),
                       **{key: str(agent[key]) for key in listing.get("axes", {}) if key in agent}}
            found.append(((num, k), _job(run_dir / agent["dir"], error, planned)))
    found.sort(key=lambda item: item[0])
    return [dataclasses.replace(job, num=num) for (num, _), job in found]


def _job_num(run_dir: Path) -> int:
    return int(yaml.safe_load((run_dir / ".hydra" / "hydra.yaml").read_text())["hydra"]["job"]["num"])


def _job(run_dir: Path, error: str | None, planned: dict[str, str]) -> SweepJob:
    """One run of a job (the job's directory, or one of its agents'); ``planned``: its overrides
    while it has no ``.hydra/`` (an agent not started yet)."""
    overrides = job_overrides(run_dir) or planned
    res_path = run_dir / "training.json"
    if res_path.is_file():
        doc = read_json(res_path)
        if doc is None:  # a record cut by a kill, or edited: the job's result cannot be read
            return SweepJob(0, run_dir, overrides, "failed",
                            error=f"{res_path}: present but unreadable (truncated or malformed JSON)")
        return SweepJob(0, run_dir, overrides, "ok", metrics=job_metrics(doc))
    if error is not None:
        return SweepJob(0, run_dir, overrides, "failed", error=error)
    return SweepJob(0, run_dir, overrides, "unfinished")


# ------------------------------------------------------------------------------- cli
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m valve_torchrl.reporting.results",
                                     description="List what a study holds, for the Makefile's pipelines.")
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("training-runs", help="<arm>_s<seed>\\t<run dir> per finished training run")
    p.add_argument("root", type=Path)
    p = sub.add_parser("study-evaluations", help="<eval dir>\\t<evaluate overrides> per evaluation a study lacks")
    p.add_argument("study_dir", type=Path)
    p = sub.add_parser("study-valves", help="<valve>\\t<valve overrides> per valve model a study evaluates on")
    p.add_argument("study_dir", type=Path)
    p = sub.add_parser("front-matches", help="exit 0 when FRONTIER_JSON's PID equals the PID evaluation of "
                                             "METRICS_JSON (the same experiment simulated), else 1, saying why")
    p.add_argument("frontier_json", type=Path)
    p.add_argument("metrics_json", type=Path)
    args = parser.parse_args(argv)
    if args.what == "training-runs":
        for run in find_training_runs(args.root):
            print(f"{run.name}\t{run.run_dir}")
    elif args.what == "study-evaluations":
        for d, overrides in study_evaluations(args.study_dir):
            print(f"{d}\t{overrides}")
    elif args.what == "study-valves":
        for v in _valves_used(_study_runs(args.study_dir)):
            spec = study_analysis.VALVES[v]
            print(f"{v}\tvalve.clip={str(spec['clip']).lower()} valve.boundary={spec['boundary']}")
    else:
        return _front_matches(args.frontier_json, args.metrics_json)
    return 0


def _front_matches(frontier_json: Path, metrics_json: Path) -> int:
    """The frontier step's reuse check: a front computed elsewhere stands for the study's when its
    PID is the study's PID evaluation (:func:`~valve_torchrl.analysis.front_comparison.consistency`)."""
    from valve_torchrl.analysis.front_comparison import consistency

    doc, pid = read_json(frontier_json), _metrics_of(metrics_json, PID)
    if doc is None or pid is None:
        print(f"{frontier_json if doc is None else metrics_json}: missing or unreadable", file=sys.stderr)
        return 1
    ok, words = consistency(FrontierRun.from_json(doc, source=str(frontier_json)), pid)
    if not ok or words != "checked":
        print(f"{frontier_json}: not reused: {words}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
