"""Resuming a training run (``resume=true``) and warm-starting one (``init_from``): the rules.

A checkpoint describes the run that wrote it; continuing it with another config would make the
checkpoint, ``metrics.csv`` and ``.hydra/`` describe a run that never happened. So a resume

- **checks the config** (:func:`check_resume`): the checkpoint's stored config and this
  invocation's must agree on every key but those of :data:`RESUME_SAFE` (the budget, logging,
  progress, threads, and the speed switches that give the same numbers); each differing key is
  named, and nothing is written. A key the checkpoint lacks (added to the schema since) is no
  difference while it holds the schema's default;
- **keeps the history**: the stage's ``metrics.csv`` must hold at least the episodes the checkpoint
  knows of (the checkpoint keeps only their returns, so a lost file cannot be rebuilt from it:
  the resume is refused), and rows past the checkpoint (a kill between two checkpoints) are
  dropped, in ``metrics.csv`` (``loggers.MetricsWriter``) and in the ``CSVLogger`` scalars
  (:func:`trim_scalar_logs`), so no episode appears twice;
- **continues to a raised budget** (:func:`continue_to_budget`): a stage that ended at its budget
  (not one a rule ended: promotion, or ``train.keep_stop_at``) trains on to a larger ``train.episodes`` or ``curriculum.budget_scale``, unless a later stage
  of the curriculum has already started from it (that stage's history would then be false);
  a budget below what a stage has trained is refused;
- **says when it starts fresh** (:func:`announce_fresh_start`).

A warm start (``init_from``, and each curriculum stage from the one before) loads the source's
optimiser state, learning rates included; :func:`apply_learning_rates` puts this run's
``agent.lr_*`` back and says so when they differ.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from valve_torchrl.config import ConfigError
from valve_torchrl.config.compare import config_differences, train_defaults
from valve_torchrl.io import RunDirError, atomic_write_text, read_json, same_json
from valve_torchrl.training.plan import AGENTS_FILE

log = logging.getLogger(__name__)

__all__ = ["RESUME_SAFE", "announce_fresh_start", "apply_learning_rates", "check_resume", "continue_to_budget",
           "learning_rates", "lr_keys", "trim_scalar_logs"]

#: Keys that may differ between a checkpoint's config and its resume (``config.compare`` patterns).
RESUME_SAFE = (
    "resume",
    # the budget: raised, the stage trains on (continue_to_budget)
    "train.episodes", "grade.episodes", "curriculum.budget_scale", "curriculum.stages[*].episodes",
    # logging and progress
    "logger", "train.progress",
    # threads, and the update's speed switches (the same numbers, tested: tests/unit/test_fast_path.py)
    "threads", "agent.compile", "agent.fast_path",
)


def check_resume(checkpoint: dict, ckpt_path: Path, config: dict | None) -> None:
    """Refuse to resume ``checkpoint`` under another config, or without its ``metrics.csv`` history.

    Parameters
    ----------
    checkpoint : dict
        The stage's loaded ``checkpoint.pt``.
    ckpt_path : Path
        Its path (named in errors); ``metrics.csv`` lies beside it.
    config : dict or None
        This invocation's resolved config (``TrainPlan.resolved``); None skips the config check
        (a stage trained by hand, without a run config).

    Raises
    ------
    ConfigError
        A key outside :data:`RESUME_SAFE` differs; each one is named, with both values.
    RunDirError
        ``metrics.csv`` is missing or holds fewer episodes than the checkpoint.
    """
    stored = checkpoint.get("config") or {}
    if config is not None and stored:
        diffs = config_differences(stored, config, ignore=RESUME_SAFE, defaults=train_defaults())
        if diffs:
            raise ConfigError(
                f"resume: {ckpt_path} was trained with another config, so resume=true refuses to continue it "
                "with this one (the checkpoint, metrics.csv and .hydra/ would describe a run that never ran):\n  "
                + "\n  ".join(diffs) + "\nOnly these keys may change on resume: " + ", ".join(RESUME_SAFE)
                + ". Put the keys back, or train into a new directory (init_from= warm-starts from this checkpoint)")
    elif config is not None:
        log.warning("resume: %s stores no config, so this resume cannot check that it continues the same run",
                    ckpt_path)
    episodes = int(checkpoint["counters"].get("episodes", 0))
    metrics = ckpt_path.parent / "metrics.csv"
    rows = _data_rows(metrics)
    if rows < episodes:
        found = "is missing" if not metrics.exists() else f"holds {rows} episode rows"
        raise RunDirError(
            f"resume: {metrics} {found}, but {ckpt_path} has trained {episodes} episodes; resuming would drop "
            "their history (the checkpoint keeps only their returns), so it is refused and nothing is written. "
            "Put metrics.csv back, or train into a new directory (init_from= warm-starts from this checkpoint)")


def _data_rows(path: Path) -> int:
    """Complete rows after the header (a line cut by a kill is not counted)."""
    if not path.is_file():
        return 0
    with path.open(newline="") as fh:
        lines = fh.read().split("\n")
    complete = lines[:-1]  # the text after the last newline is an unfinished line, or empty
    return max(0, len(complete) - 1)


def continue_to_budget(state, budget: int, where: str, *, may_extend: bool) -> bool:
    """Whether a resumed stage trains on: ``state`` against the stage's (possibly new) ``budget``.

    A finished stage trains on when it ended at a smaller budget (not by promotion, nor by
    ``train.keep``'s stop rule: a rule's end is final) and ``may_extend`` (no later stage has
    started from it); its counters are reopened. An unfinished stage whose new budget is not above
    the episodes it has trained is refused.
    """
    if state.done:
        if state.ended_by_rule() or state.episodes >= budget:
            return False
        if not may_extend:
            log.warning("%s: the budget is now %d episodes, but this stage keeps its %d: a later stage of the "
                        "curriculum has already started from its end", where, budget, state.episodes)
            return False
        log.info("%s: the budget was raised to %d episodes on resume; training continues from episode %d (its "
                 "policy.pt and stage.json will be replaced)", where, budget, state.episodes)
        state.done, state.reason = False, ""
        return True
    if state.episodes >= budget:
        raise ConfigError(f"resume: {where} has trained {state.episodes} episodes and its budget is now {budget} "
                          "(train.episodes of a single stage, curriculum.budget_scale of a curriculum); a budget may be raised on resume, not lowered "
                          f"to what an unfinished stage has trained or below: give more than {state.episodes}")
    return True


def check_resume_layout(out_dir: Path, planned: list[Path], single: bool) -> None:
    """``resume=true``: refuse, before anything trains, a run directory laid out by another plan.

    ``planned`` holds the directories of the plan's stages (``out_dir`` itself for one stage).
    The config check of a resume compares each planned stage's own checkpoint; a stage the plan
    does not name was never looked at, and a planned stage without a checkpoint trained fresh. So
    a graded run resumed as ``curriculum=direct`` trained a new ``stages/01_VI`` beside its seven
    stages and published its ``policy.pt`` and ``training.json`` over the graded run's; a stacked
    run resumed without ``train.agents`` trained a single run at its top. Refused instead:

    - a stacked run's directory (``agents.json``) resumed as one run;
    - a curriculum's ``stages/`` resumed as one stage, a one-stage run (its ``checkpoint.pt`` at
      the top) resumed as a curriculum;
    - a stage directory on disk that the plan does not name.

    Raises
    ------
    RunDirError
        Naming what is on disk and the setting that would resume it.
    """
    out_dir = Path(out_dir)
    if (out_dir / AGENTS_FILE).exists():
        raise RunDirError(f"{out_dir} holds a run of several agents ({AGENTS_FILE}); resume it with its "
                          "train.agents (and train.axes), or choose a new run directory")
    stages_dir = out_dir / "stages"
    if single and stages_dir.is_dir() and any(stages_dir.iterdir()):
        raise RunDirError(f"{out_dir} holds a curriculum's stages ({stages_dir}); this plan is one stage. "
                          "Resume it with its curriculum, or choose a new run directory")
    if not single and (out_dir / "checkpoint.pt").exists():
        raise RunDirError(f"{out_dir} holds a one-stage run (its checkpoint.pt); this plan is a curriculum. "
                          "Resume it as it ran, or choose a new run directory")
    if not single and stages_dir.is_dir():
        names = {Path(d).name for d in planned}
        foreign = sorted(d.name for d in stages_dir.iterdir() if d.is_dir() and d.name not in names)
        if foreign:
            raise RunDirError(f"{stages_dir} holds stages this plan does not have: {foreign} (it plans "
                              f"{sorted(names)}); another curriculum ran here. Resume it with that "
                              "curriculum, or choose a new run directory")


def check_resume_agents(out_dir: Path, listing: dict) -> None:
    """``resume=true`` of a stacked run: refuse a directory whose ``agents.json`` lists other agents
    (another ``train.agents``, ``seed`` or ``train.axes``: new agent directories would train beside
    the old ones, orphaned) or that holds a single run's results at its top. ``listing`` is the
    plan's, as ``training.agents.run_agents`` writes it; compared as JSON holds it (``same_json``)."""
    out_dir = Path(out_dir)
    top = [n for n in ("checkpoint.pt", "policy.pt", "metrics.csv", "stages", "training.json") if (out_dir / n).exists()]
    if top:
        raise RunDirError(f"{out_dir} holds a single run's results ({top}); this plan stacks "
                          f"{listing['n_agents']} agents. Resume it without train.agents, or choose a new run directory")
    path = out_dir / AGENTS_FILE
    if not path.is_file():
        return
    old = read_json(path)
    if old is None:
        raise RunDirError(f"{path}: present but unreadable (the log names the error); the run it lists cannot be checked")
    # each agent's entry as planned (a finished run adds its objective and final return to it); the
    # lists may differ in length (another train.agents): the surplus stays and the comparison names it
    planned = [{k: a.get(k) for k in new} for a, new in zip(old.get("agents") or [], listing["agents"], strict=False)]
    old = {**old, "agents": planned + (old.get("agents") or [])[len(planned):]}
    keys = ("n_agents", "curriculum", "axes", "agents")
    differ = [k for k in keys if not same_json(old.get(k), listing.get(k))]
    if differ:
        words = "; ".join(f"{k}: {old.get(k)!r} on disk, {listing.get(k)!r} now" for k in differ)
        raise RunDirError(f"{out_dir} holds another set of agents ({path}): {words}. Resume it with its "
                          "train.agents, seed and train.axes, or choose a new run directory")


def announce_fresh_start(out_dir: Path) -> None:
    """``resume=true`` where no checkpoint is: say that training starts from scratch."""
    if not any(Path(out_dir).glob("checkpoint.pt")) and not any(Path(out_dir).glob("stages/*/checkpoint.pt")):
        log.warning("resume=true: %s holds no checkpoint, so training starts fresh", out_dir)


def trim_scalar_logs(logs_dir: Path, last_step: int) -> list[Path]:
    """Drop the ``CSVLogger`` rows logged after the checkpoint (step > ``last_step``); the files changed.

    ``CSVLogger`` appends ``step,value`` lines to ``<logs>/<experiment>/scalars/<key>.csv``; rows of
    episodes that no checkpoint knows of are logged again when the resumed run replays them.
    """
    changed = []
    for path in sorted(Path(logs_dir).rglob("scalars/**/*.csv")):
        lines = path.read_text().split("\n")
        keep = [ln for ln in lines[:-1] if _step(ln) is not None and _step(ln) <= last_step]
        if len(keep) != len(lines) - 1 or lines[-1]:
            atomic_write_text(path, "".join(f"{ln}\n" for ln in keep))
            changed.append(path)
    if changed:
        log.info("resume: dropped the scalar rows after episode %d from %d CSVLogger file(s)", last_step, len(changed))
    return changed


def _step(line: str) -> float | None:
    try:
        step, value = line.split(",")
        float(value)
        return float(step)
    except ValueError:
        return None


def learning_rates(optim: torch.optim.Optimizer) -> list[float]:
    """The learning rate of each parameter group (what the agent was built with, before a load)."""
    return [group["lr"] for group in optim.param_groups]


def lr_keys(agent_cfg, configured: list[float]) -> list[str]:
    """Name each parameter group by the ``agent.lr_*`` key that gave its rate (``group i`` if none does)."""
    keys = [k for k in vars(agent_cfg) if k.startswith("lr_")]
    out = []
    for i, lr in enumerate(configured):
        match = [f"agent.{k}" for k in keys if getattr(agent_cfg, k) == lr]
        out.append("/".join(match) if match else f"group {i}")
    return out


def apply_learning_rates(optim: torch.optim.Optimizer, configured: list[float], where, names=None) -> list[str]:
    """Put this run's learning rates back after a warm start loaded the source's; the changes, logged.

    The optimiser's moments and step counts carry over from the source; only ``lr`` is this run's.
    ``names`` label the groups in the message (default ``group 0``, ``group 1``, ...).
    """
    names = names or [f"group {i}" for i in range(len(configured))]
    changes = []
    for group, lr, name in zip(optim.param_groups, configured, names, strict=True):
        if group["lr"] != lr:
            changes.append(f"{name} {group['lr']:g} -> {lr:g}")
        group["lr"] = lr
    if changes:
        log.warning("init_from %s: its optimiser state is loaded with this run's learning rates (%s); the Adam "
                    "moments carry over", where, ", ".join(changes))
    return changes
