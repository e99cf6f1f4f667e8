"""Do ``train.agents_matmul=batched`` agents have the distribution of separate runs? (issue 17)

``batched`` multiplies each stacked layer in one ``torch.baddbmm`` over agents, which ATen rounds
differently from the separate run's ``F.linear`` (README "Many agents in one process"): its agents
agree with their separate runs to float32 rounding over the first updates, then drift apart as
chaotic training does. So they cannot be checked bit for bit; issue 17 asks instead for a
statistical check that their results have the distribution of separate runs, same seeds, same
budget. This script makes that check on two seeds studies that differ only in the matmul mode:

- ``--separate``: a seeds study trained on the bit-for-bit default (``per_agent``: each agent is its
  separate run, tested), e.g. ``runs/reproduce-seeds``;
- ``--batched``: the same ``make reproduce-seeds`` with ``TRAIN_ARGS=train.agents_matmul=batched``
  into another ``SEEDS_DIR``.

For each arm, experiment and metric of both aggregates (``aggregate.json``: each seed's IAE and
valve travel on each evaluated experiment), it reports the two medians, the bootstrap interval of
their difference (``analysis.statistics.bootstrap_median_difference``) and rliable's probability
that a batched run does better than a separate one, with its stratified bootstrap interval
(``analysis.statistics.improvement_probability``). **The verdict for a cell is "indistinguishable"
when the difference's interval contains 0 and the probability's interval contains 0.5.** With 5
seeds a side the check has little power: it finds a gross change of distribution (a shared
gradient, a wrong seed), not a small shift. It also reports each seed's ratio batched / separate,
to show how far apart the two runs of one seed end.

Run: ``.venv/bin/python benchmarks/agents_equivalence.py --separate runs/reproduce-seeds --batched
runs/reproduce-seeds-batched``; writes ``benchmarks/results/agents_equivalence.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from _common import write_results

from valve_torchrl.analysis.statistics import bootstrap_median_difference, improvement_probability

METRICS = ("iae", "valve_travel")


def _arms(aggregate: Path) -> dict:
    data = json.loads((aggregate / "aggregate" / "aggregate.json").read_text())
    return data["arms"]


def compare(separate: Path, batched: Path) -> dict:
    """Per arm, experiment and metric: both samples, their medians and the two intervals."""
    sep, bat = _arms(separate), _arms(batched)
    out: dict = {"separate": str(separate), "batched": str(batched), "cells": []}
    for arm in sorted(set(sep) & set(bat)):
        if sep[arm]["seeds"] != bat[arm]["seeds"]:
            raise ValueError(f"arm {arm}: the studies trained other seeds ({sep[arm]['seeds']} and {bat[arm]['seeds']})")
        for exp in sorted(set(sep[arm]["experiments"]) & set(bat[arm]["experiments"])):
            for metric in METRICS:
                a = bat[arm]["experiments"][exp]["metrics"][metric]["values"]
                b = sep[arm]["experiments"][exp]["metrics"][metric]["values"]
                diff = bootstrap_median_difference(a, b)
                prob = improvement_probability(a, b)
                same = (diff["ci_low"] is not None and diff["ci_low"] <= 0 <= diff["ci_high"]
                        and prob["ci_low"] is not None and prob["ci_low"] <= 0.5 <= prob["ci_high"])
                out["cells"].append({
                    "arm": arm, "experiment": exp, "metric": metric, "seeds": sep[arm]["seeds"],
                    "batched": a, "separate": b,
                    "median_batched": statistics.median(a), "median_separate": statistics.median(b),
                    "ratio_per_seed": [x / y if y else None for x, y in zip(a, b, strict=True)],
                    "median_difference": diff, "improvement_probability": prob,
                    "indistinguishable": same,
                })
    out["indistinguishable"] = sum(c["indistinguishable"] for c in out["cells"])
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--separate", type=Path, default=Path("runs/reproduce-seeds"))
    parser.add_argument("--batched", type=Path, default=Path("runs/reproduce-seeds-batched"))
    args = parser.parse_args()
    out = compare(args.separate, args.batched)
    print(f"{'arm':8s} {'experiment':16s} {'metric':13s} {'median sep':>11s} {'median bat':>11s} "
          f"{'diff CI':>22s} {'P(bat better) CI':>24s}  verdict")
    for c in out["cells"]:
        d, p = c["median_difference"], c["improvement_probability"]
        print(f"{c['arm']:8s} {c['experiment']:16s} {c['metric']:13s} {c['median_separate']:11.0f} "
              f"{c['median_batched']:11.0f} [{d['ci_low']:9.0f}, {d['ci_high']:9.0f}] "
              f"{p['probability']:5.2f} [{p['ci_low']:4.2f}, {p['ci_high']:4.2f}]        "
              f"{'indistinguishable' if c['indistinguishable'] else 'DIFFERS'}")
    print(f"{out['indistinguishable']} of {len(out['cells'])} cells indistinguishable")
    write_results("agents_equivalence", out)
    return out


if __name__ == "__main__":
    main()
