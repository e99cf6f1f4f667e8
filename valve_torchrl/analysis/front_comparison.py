"""RL against the tracking-wear front: the report's headline and the seeds' distance to the front.

The front of a frontier run (``python -m valve_torchrl.frontier``, :mod:`valve_torchrl.analysis.frontier`)
is the best IAE that a member of its family (by default a PI) reaches at each valve travel. This
module places a controller's evaluation against it and returns plain data, for the report's
headline (:func:`headline`), the findings (``analysis.findings.beats_front``) and the seeds
aggregate (:func:`seeds_front_distances`). It reads nothing from disk:
``reporting.results`` loads ``frontier.json`` into a :class:`FrontierRun`.

Readings (ours, **reading**):

- **Whose numbers.** RL's and the PID's IAE and valve travel are the evaluation's
  (``eval/<experiment>/metrics.json``: the numbers of the report's tables); the front is the
  frontier run's. The frontier run evaluates the paper's PID alone with the same seed and noise
  (``named.pid``), so the two runs simulated the same experiment exactly when the two PIDs agree:
  they must agree to :data:`CONSISTENCY_RTOL` in IAE and travel, otherwise the comparison is
  refused (the frontier ran with another config: another duration, noise or plant), and the
  refusal names both numbers. A frontier run without the PID is compared unchecked, and says so.
- **The best PI at equal travel** is the front's IAE at RL's travel
  (:func:`valve_torchrl.analysis.frontier.interpolate`: linear in ``log10(travel)`` between two
  members of the front, held past its largest travel). Past its largest travel the reading is a
  member's own IAE, which a denser grid can only lower: there "RL does not beat the front" is the
  firm statement. Between two members the line is an interpolation, not a bound (the grid
  guarantees only the member with less travel, whose IAE is higher), so a ratio near 1 within the
  front's travel range means "at the front's level".
- **RL beats the best PI at equal travel** when its IAE is at most :data:`FRONT_IAE_RATIO_MAX`
  times the front's there (the findings' threshold). **Beyond the front** (the seeds aggregate)
  is the geometric statement: an IAE ratio below 1.
- RL's travel below the front's smallest (RL gentler than every member, or a valve that never
  moves) cannot be compared at equal travel: the comparison is ``not comparable`` and says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from valve_torchrl.analysis.frontier import Front, distance_to_front
from valve_torchrl.analysis.statistics import quartiles

__all__ = [
    "CONSISTENCY_RTOL",
    "EXPERIMENTS",
    "FRONT_IAE_RATIO_MAX",
    "FrontierRun",
    "Fronts",
    "NO_FRONT",
    "PID",
    "RL",
    "compare_with_front",
    "front_missing",
    "headline",
    "seeds_front_distances",
]

RL, PID = "ddpg", "pid"
#: The experiments of the headline, the findings' front rows and the pipelines' frontier step
#: (the Makefile's FRONTIER_EXPERIMENTS; a test checks they agree): the step response and the two
#: tracking experiments of which the paper says "RL tracks better".
EXPERIMENTS = ("expt1_constant", "expt2_benchmark", "expt5_arbitrary")
#: "RL beats the best PI at equal travel": RL's IAE is at most this fraction of the front's IAE at
#: RL's travel. The 5 % margin of the findings' "tracks better" (``TRACKING_IAE_RATIO_MAX``); it is
#: also above what moves a limit-cycling member's IAE between two summation orders (about 1 %,
#: README "the frontier app"), so a member's rounding cannot decide the verdict.
FRONT_IAE_RATIO_MAX = 0.95
#: The frontier run's PID and the evaluation's agree to this (relative) when both simulated the
#: same experiment: they are the same computation (measured: bit for bit on the seed-0 run).
CONSISTENCY_RTOL = 1e-6


#: Why an experiment has no front to compare with, when no frontier.json is on disk.
NO_FRONT = "no frontier run"


class Fronts(dict):
    """``{experiment: FrontierRun}`` as loaded (``reporting.results.load_fronts``), and
    ``problems``: ``{experiment: why its frontier.json, on disk, was left out}`` (unreadable,
    malformed, another experiment's front), so that the tables say so, not "no frontier run"."""

    def __init__(self, *args, problems: Mapping[str, str] | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.problems = dict(problems or {})


def front_missing(fronts: Mapping[str, Any] | None, experiment: str) -> str:
    """Why ``fronts`` has no front of ``experiment``: its problem (:class:`Fronts`), else :data:`NO_FRONT`."""
    return (getattr(fronts, "problems", None) or {}).get(experiment) or NO_FRONT


@dataclass(frozen=True)
class FrontierRun:
    """What the report reads of one ``frontier.json``.

    Attributes
    ----------
    experiment : str
        The frontier run's ``experiment``.
    front : Front
        Its (IAE, valve travel) front: the members listed in ``front_travel``, travel ascending.
    named : mapping
        The named controllers as in ``frontier.json`` (``pid``, ``capaci``, ``simc``,
        ``policy_<i>``), each its SPEC metrics.
    family, mode : str
        The member family (``pi``, ``pid``, ``simc``) and ``grid`` or the Sobol sample count.
    n_members : int
    source : str
        Where it was read from (for the report's words).
    """

    experiment: str
    front: Front
    named: Mapping[str, Any] = field(default_factory=dict)
    family: str = "pi"
    mode: str = "grid"
    n_members: int = 0
    source: str = ""

    @classmethod
    def from_json(cls, doc: Mapping[str, Any], source: str = "") -> FrontierRun:
        """From ``frontier.json``'s content; ``KeyError``/``ValueError`` if it lacks the front."""
        points = doc["points"]
        idx = [int(i) for i in doc["front_travel"]]
        front = Front(wear=np.asarray([points[i]["valve_travel"] for i in idx], dtype=float),
                      cost=np.asarray([points[i]["iae"] for i in idx], dtype=float))
        if front.wear.size and np.any(np.diff(front.wear) < 0):
            raise ValueError(f"{source or 'frontier.json'}: front_travel is not sorted by travel")
        return cls(experiment=str(doc.get("experiment", "")), front=front, named=dict(doc.get("named") or {}),
                   family=str(doc.get("family", "")), mode=str(doc.get("mode", "")),
                   n_members=int(doc.get("n_members", len(points))), source=source)

    def policies(self) -> list[Mapping[str, Any]]:
        """The policies overlaid (``named.policy_<i>``), in their order."""
        keys = sorted((k for k in self.named if k.startswith("policy_")), key=lambda k: int(k.split("_")[1]))
        return [self.named[k] for k in keys]


def _close(a: float, b: float, rtol: float) -> bool:
    return abs(a - b) <= rtol * max(abs(a), abs(b), 1e-12)


def consistency(frontier: FrontierRun, pid: Mapping[str, Any] | None, rtol: float = CONSISTENCY_RTOL
                ) -> tuple[bool, str]:
    """Whether a frontier run simulated the evaluation's experiment: ``(ok, words)``.

    Parameters
    ----------
    frontier : FrontierRun
    pid : mapping or None
        The evaluation's PID metrics (``metrics.json``'s ``pid``).

    Returns
    -------
    (bool, str)
        False with the two PIDs' numbers when they differ beyond `rtol`; True with
        ``"checked"`` or ``"unchecked: ..."`` (no PID on one side) otherwise.
    """
    fp = frontier.named.get(PID)
    if not isinstance(fp, Mapping):
        return True, "unchecked: the frontier run has no pid (frontier.named)"
    if not isinstance(pid, Mapping):
        return True, "unchecked: the evaluation has no pid"
    for key in ("iae", "valve_travel"):
        a, b = fp.get(key), pid.get(key)
        if a is None or b is None or not _close(float(a), float(b), rtol):
            return False, (f"{frontier.source or 'the frontier run'} simulated another experiment config: its PID "
                           f"{key} {a!r} against the evaluation's {b!r} (the frontier must run with the "
                           "evaluation's settings)")
    return True, "checked"


def compare_with_front(controller: Mapping[str, Any] | None, frontier: FrontierRun | None,
                       pid: Mapping[str, Any] | None = None, *, name: str = "RL",
                       missing: str = NO_FRONT) -> dict[str, Any]:
    """A controller's evaluation placed against a frontier run's (IAE, travel) front.

    Parameters
    ----------
    controller : mapping or None
        Its metrics (``iae``, ``valve_travel``) from the evaluation's ``metrics.json``.
    frontier : FrontierRun or None
    pid : mapping or None
        The evaluation's PID metrics, for the :func:`consistency` check.
    name : str
        The controller's name in the words.

    Returns
    -------
    dict
        ``iae``, ``valve_travel``; ``front_iae`` (the front's IAE at that travel), ``iae_ratio``,
        ``front_travel`` (the travel the front needs for that IAE; None: no member reaches it), ``travel_ratio`` (0
        where no member reaches the IAE; see
        :func:`~valve_torchrl.analysis.frontier.distance_to_front`); ``beats`` (``iae_ratio <=``
        :data:`FRONT_IAE_RATIO_MAX`); ``beyond`` (``iae_ratio < 1``); ``consistency`` (words);
        ``status``: None when compared, else why not (the other values are then None).
    """
    out: dict[str, Any] = {"iae": None, "valve_travel": None, "front_iae": None, "iae_ratio": None,
                           "front_travel": None, "travel_ratio": None, "beats": None, "beyond": None,
                           "consistency": None, "status": None}
    if frontier is None:  # ``missing``: why (front_missing)
        return {**out, "status": missing}
    if not isinstance(controller, Mapping) or controller.get("iae") is None or controller.get("valve_travel") is None:
        return {**out, "status": f"{name} not evaluated"}
    ok, words = consistency(frontier, pid)
    iae, travel = float(controller["iae"]), float(controller["valve_travel"])
    out.update(iae=iae, valve_travel=travel, consistency=words)
    if not ok:
        return {**out, "status": words}
    if frontier.front.wear.size == 0:
        return {**out, "status": "the frontier run has an empty front"}
    d = distance_to_front(frontier.front, iae, travel)
    positive = frontier.front.wear[frontier.front.wear > 0]
    if not math.isfinite(d["front_iae"]):
        gentlest = float(positive[0]) if positive.size else float("nan")
        return {**out, "status": f"not comparable: {name}'s valve travel {travel:.4g} lies below the front's "
                                 f"smallest, {gentlest:.4g} (widen the frontier grid towards gentler members)"}
    ratio = d["iae_ratio"]
    # An IAE below the front's best: no member reaches it at any travel (front_travel None, "never"),
    # so the travel ratio is 0, better than every member; it used to be None, and the summaries over
    # seeds dropped exactly the seeds that beat the front
    never = not math.isfinite(d["front_travel"]) and iae < float(np.min(frontier.front.cost))
    out.update(front_iae=d["front_iae"], iae_ratio=ratio,
               front_travel=d["front_travel"] if math.isfinite(d["front_travel"]) else None,
               travel_ratio=d["travel_ratio"] if math.isfinite(d["travel_ratio"]) else (0.0 if never else None),
               beats=bool(ratio <= FRONT_IAE_RATIO_MAX), beyond=bool(ratio < 1.0))
    return out


def headline(results: Mapping[str, Mapping | None], fronts: Mapping[str, FrontierRun],
             experiments: Sequence[str] = EXPERIMENTS) -> list[dict[str, Any]]:
    """RL against the paper's PID and against the best PI at equal travel, per experiment.

    Parameters
    ----------
    results : mapping
        ``{experiment: metrics.json content}`` (``{controller: {metric: value}}``).
    fronts : mapping
        ``{experiment: FrontierRun}`` of the experiments whose frontier ran.
    experiments : sequence of str
        The rows, in order.

    Returns
    -------
    list of dict
        Per experiment: ``experiment``; ``rl`` and ``pid`` (``{"iae", "valve_travel"}`` or None);
        ``rl_over_pid`` (``{"iae", "valve_travel"}`` ratios, or None); ``rl_front`` and
        ``pid_front`` (:func:`compare_with_front` of each); ``frontier`` (``{"family", "mode",
        "n_members", "source"}`` or None).
    """
    rows = []
    for expt in experiments:
        m = results.get(expt) or {}
        rl, pid = m.get(RL), m.get(PID)

        def wear(c):  # None where the evaluation holds no number (a diverged run's null, a missing key)
            if not isinstance(c, Mapping) or c.get("iae") is None or c.get("valve_travel") is None:
                return None
            return {"iae": c["iae"], "valve_travel": c["valve_travel"]}

        ratio = None
        if wear(rl) and wear(pid) and pid["iae"] and pid["valve_travel"]:  # both measured, the PID's nonzero
            ratio = {"iae": rl["iae"] / pid["iae"], "valve_travel": rl["valve_travel"] / pid["valve_travel"]}
        fr, missing = fronts.get(expt), front_missing(fronts, expt)
        rows.append({
            "experiment": expt, "rl": wear(rl), "pid": wear(pid), "rl_over_pid": ratio,
            "rl_front": compare_with_front(rl, fr, pid, name="RL", missing=missing),
            "pid_front": compare_with_front(pid, fr, pid, name="the PID", missing=missing),
            "frontier": None if fr is None else {"family": fr.family, "mode": fr.mode, "n_members": fr.n_members,
                                                 "source": fr.source},
        })
    return rows


def seeds_front_distances(runs: Sequence[Mapping[str, Any]], experiments: Sequence[str],
                          fronts: Mapping[str, FrontierRun], pid: Mapping[str, Mapping] | None = None
                          ) -> dict[str, Any]:
    """Each seed's distance to the front, summarised per arm and experiment.

    Parameters
    ----------
    runs : sequence of mapping
        ``[{"arm", "seed", "name", "metrics": {experiment: {metric: value}}}]`` (the seeds study).
    experiments : sequence of str
    fronts : mapping
        ``{experiment: FrontierRun}``.
    pid : mapping, optional
        ``{experiment: metrics}`` of the study's PID evaluation (the consistency check).

    Returns
    -------
    dict
        ``{"threshold": 1.0, "experiments": {experiment: {"status", "consistency", "source",
        "n_policies"}}, "arms": {arm: {experiment: {"iae_ratio": quartiles, "travel_ratio":
        quartiles, "beyond": {"count", "n"}, "not_placed": [{"name", "reason"}]}}}}``. An
        experiment without a (consistent) frontier run has a ``status`` and no arm entries.
    """
    pid = pid or {}
    out: dict[str, Any] = {"threshold": 1.0, "experiments": {}, "arms": {}}
    for expt in experiments:
        fr = fronts.get(expt)
        if fr is None:
            out["experiments"][expt] = {"status": front_missing(fronts, expt), "consistency": None, "source": None,
                                        "n_policies": 0}
            continue
        ok, words = consistency(fr, pid.get(expt))
        out["experiments"][expt] = {"status": None if ok else words, "consistency": words, "source": fr.source,
                                    "n_policies": len(fr.policies())}
        if not ok:
            continue
        by_arm: dict[str, list[dict[str, Any]]] = {}
        for r in runs:
            c = compare_with_front((r["metrics"] or {}).get(expt), fr, pid.get(expt), name=r["name"])
            by_arm.setdefault(r["arm"], []).append({"name": r["name"], **c})
        for arm, placed in sorted(by_arm.items()):
            done = [p for p in placed if p["status"] is None]
            out["arms"].setdefault(arm, {})[expt] = {
                "iae_ratio": quartiles([p["iae_ratio"] for p in done]),
                "travel_ratio": quartiles([p["travel_ratio"] for p in done]),
                "beyond": {"count": sum(bool(p["beyond"]) for p in done), "n": len(done)},
                "not_placed": [{"name": p["name"], "reason": p["status"]} for p in placed if p["status"] is not None],
            }
    return out
