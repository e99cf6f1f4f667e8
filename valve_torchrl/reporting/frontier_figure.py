"""The tracking-wear figure of a frontier run, as a pure function of ``frontier.json``.

Two panels: IAE against valve travel (log axis) and IAE against valve reversals. Every member is a
faint dot, the front a line through its non-dominated members, and the named controllers are
overlaid: the paper's PID, Capaci, the SIMC family (a line of markers labelled with tau_c), and
the policies. Policies whose training run names its arm (``arm``, ``seed`` in ``frontier.json``,
from the ``training.json`` beside the policy) share one marker and colour per arm, one legend
entry per arm, so that a seeds study shows each arm as a cloud; any other policy has a marker of
its own.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["ARM_COLORS", "POLICY_MARKERS", "plot_frontier", "policy_styles"]

NAMED_STYLE = {  # controller option -> (marker, colour)
    "pid": ("s", "tab:orange"),
    "capaci": ("D", "tab:green"),
    "pi_simc": ("v", "tab:purple"),
    "pi_lambda": ("<", "tab:brown"),
    "pi_amigo": (">", "tab:pink"),
    "pi_zn": ("^", "tab:olive"),
    "open_loop": ("x", "tab:gray"),
}
POLICY_MARKERS = ("*", "P", "X", "h", "p", "8", "H", "d")
ARM_COLORS = ("tab:blue", "tab:red", "tab:cyan", "tab:brown", "tab:pink", "tab:olive")


def policy_styles(policies: list[dict]) -> list[tuple[str, str, str | None]]:
    """``(marker, colour, legend label or None)`` per policy, in order.

    Policies with an ``arm`` share that arm's marker and colour (arms in order of appearance), and
    only the arm's first policy carries the legend label (``<arm> (<n> seeds)``, or the policy's own
    label when it is the arm's only one); policies without
    an arm take the next marker each, in the policies' blue, labelled alone.
    """
    arms = list(dict.fromkeys(m["arm"] for m in policies if m.get("arm")))
    counts = {a: sum(m.get("arm") == a for m in policies) for a in arms}
    out, seen, k = [], set(), len(arms)
    for j, m in enumerate(policies):
        arm = m.get("arm")
        if arm:
            i = arms.index(arm)
            label = (None if arm in seen else f"{arm} ({counts[arm]} seeds)" if counts[arm] > 1
                     else m.get("label") or arm)
            seen.add(arm)
            out.append((POLICY_MARKERS[i % len(POLICY_MARKERS)], ARM_COLORS[i % len(ARM_COLORS)], label))
        else:
            out.append((POLICY_MARKERS[k % len(POLICY_MARKERS)], "tab:blue", m.get("label", f"policy {j}")))
            k += 1
    return out


def _panel(ax, data: dict, wear: str, front_key: str, log_x: bool) -> None:
    pts = data["points"]
    iae = np.array([p["iae"] for p in pts], dtype=float)
    w = np.array([p[wear] for p in pts], dtype=float)
    shown = w > 0 if log_x else np.ones_like(w, dtype=bool)
    ax.scatter(w[shown], iae[shown], s=7, color="0.55", alpha=0.35, lw=0, label=f"members ({len(pts)})")
    idx = [i for i in data[front_key] if shown[i]]
    ax.plot(w[idx], iae[idx], "-", color="k", lw=1.6, marker=".", ms=4, label="front")
    named = data["named"]
    if idx and wear == "valve_travel":
        # Past its largest travel the front's IAE holds (analysis.frontier.interpolate: more travel
        # allowed cannot make the best IAE worse): drawn dotted out to the farthest point shown.
        far = max([float(w[shown].max()), *(float(m[wear]) for k, m in named.items() if k != "simc")])
        if far > w[idx[-1]]:
            ax.plot([w[idx[-1]], far], [iae[idx[-1]]] * 2, ":", color="k", lw=1.2, label="front, held")
    for name, m in named.items():
        if name == "simc" or name.startswith("policy_"):
            continue
        marker, color = NAMED_STYLE.get(name, ("o", None))
        ax.plot(m[wear], m["iae"], marker, color=color, ms=9, mec="k", ls="none", label=name)
    if "simc" in named:
        s = named["simc"]
        ax.plot([m[wear] for m in s], [m["iae"] for m in s], "--", color="tab:purple", marker="v", ms=6,
                lw=1.0, label="SIMC PI (tau_c)")
        for m in s:
            ax.annotate(f"{m['tau_c']:g}", (m[wear], m["iae"]), fontsize=6, color="tab:purple",
                        xytext=(3, 3), textcoords="offset points")
    keys = sorted((k for k in named if k.startswith("policy_")), key=lambda k: int(k.split("_")[1]))
    policies = [named[k] for k in keys]
    for m, (marker, color, label) in zip(policies, policy_styles(policies), strict=True):
        ax.plot(m[wear], m["iae"], marker, color=color, ms=11, mec="k", ls="none", alpha=0.85,
                label=label if label is not None else "_nolegend_")
    if log_x:
        ax.set_xscale("log")
    else:
        ax.set_xscale("symlog", linthresh=1.0)
    ax.grid(alpha=0.3, which="both")
    ax.set_ylabel("IAE")


def plot_frontier(frontier_json: str | Path, out_png: str | Path, title: str = "") -> Path:
    """Draw ``frontier.json`` into ``out_png``; returns the path."""
    data = json.loads(Path(frontier_json).read_text())
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    _panel(axes[0], data, "valve_travel", "front_travel", log_x=True)
    axes[0].set_xlabel("valve travel, % (log)")
    _panel(axes[1], data, "valve_reversals", "front_reversals", log_x=False)
    axes[1].set_xlabel("valve reversals")
    axes[0].legend(fontsize=7, loc="best")
    n_zero = sum(1 for p in data["points"] if not p["valve_travel"] > 0)
    note = f"; {n_zero} members never move the valve (travel 0, off the log axis)" if n_zero else ""
    fig.suptitle(f"{title}: tracking against wear, {data['family']} family, {data['n_members']} members{note}",
                 fontsize=10)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return out_png
