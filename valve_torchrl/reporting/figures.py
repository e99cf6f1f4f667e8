"""Figures as pure functions: each reads result files (or a loaded summary) and writes one PNG.

Any figure can be rebuilt alone from a run directory, without re-running anything: the traces of
an evaluation (:func:`plot_trace`, :func:`plot_case_grid`), the learning curves of a curriculum
(:func:`plot_learning_curves`) and a sweep's summary (:func:`plot_sweep`). The stability figures
are :mod:`valve_torchrl.reporting.stability_figures`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from valve_torchrl.analysis.sweep import SWEEP_METRICS  # noqa: E402
from valve_torchrl.reporting.results import read_trace  # noqa: E402

__all__ = ["STYLES", "controller_styles", "plot_case_grid", "plot_learning_curves", "plot_sweep", "plot_trace",
           "read_trace"]

COLORS = {"pid": "tab:orange", "ddpg": "tab:blue", "capaci": "tab:green", "open_loop": "tab:gray"}
#: Line style and width of the known controllers. Curves that coincide stay visible: the widest is
#: drawn first (lowest z-order) and each narrower one over it, in a dash pattern or width of its own,
#: so a curve on top of another shows the one below at its sides and in its gaps. (On Expt-2 the
#: PID's flow and Capaci's coincide until Capaci's first two-move sequence.)
STYLES = {"pid": ("-", 3.4), "capaci": ((0, (5, 2)), 2.0), "open_loop": ((0, (1, 1.5)), 1.5), "ddpg": ("-", 0.8)}
#: Styles of the other controllers (the tuned PIs, further policies), in order of appearance.
EXTRA_STYLES = (((0, (3, 1, 1, 1)), 2.2), ((0, (1, 1)), 1.9), ((0, (8, 2)), 1.3), ((0, (4, 1, 1, 1, 1, 1)), 1.1),
                ((0, (2, 2)), 0.75), ((0, (6, 1, 1, 1)), 0.6))
EXTRA_COLORS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:red")


def controller_styles(controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``{controller: {color, ls, lw, zorder}}`` for ``Axes.plot``: distinct (dash, width) pairs.

    The widths decide the drawing order (widest first), so that no curve can hide another that
    coincides with it: the one on top is narrower, or dashed, or both. Controllers beyond
    :data:`STYLES` take :data:`EXTRA_STYLES` in order (cycling with a thinner width past its end).
    """
    out, extra = {}, 0
    for ctrl in dict.fromkeys(controllers):
        if ctrl in STYLES:
            ls, lw = STYLES[ctrl]
            color = COLORS[ctrl]
        else:
            ls, lw = EXTRA_STYLES[extra % len(EXTRA_STYLES)]
            lw *= 0.8 ** (extra // len(EXTRA_STYLES))
            color = EXTRA_COLORS[extra % len(EXTRA_COLORS)]
            extra += 1
        out[ctrl] = {"color": color, "ls": ls, "lw": lw}
    for z, ctrl in enumerate(sorted(out, key=lambda c: -out[c]["lw"])):
        out[ctrl]["zorder"] = 2 + 0.01 * z
    return out


def _flows(ax, traces, window=None, legend=True):
    first = next(iter(traces.values()))
    sel = slice(None) if window is None else (first["t"] >= window[0]) & (first["t"] <= window[1])
    ax.plot(first["t"][sel], first["reference"][sel], "k--", lw=1.0, label="reference", zorder=3)
    styles = controller_styles(list(traces))
    for ctrl, tr in traces.items():
        s = slice(None) if window is None else (tr["t"] >= window[0]) & (tr["t"] <= window[1])
        ax.plot(tr["t"][s], tr["y"][s], label=ctrl, **styles[ctrl])
    ax.set_ylabel("flow")
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize=8)


def plot_trace(
    trace_csv: str | Path, out_png: str | Path, title: str = "",
    zooms: Sequence[tuple[float, float]] = (),
) -> Path:
    """Reference and each controller's flow, their valve positions, and optional zoomed panels."""
    traces = read_trace(trace_csv)
    n_zoom = len(zooms)
    fig = plt.figure(figsize=(10, 6 + 2.5 * ((n_zoom + 1) // 2)), constrained_layout=True)
    rows = 2 + (n_zoom + 1) // 2
    gs = fig.add_gridspec(rows, 2, height_ratios=[2, 1] + [1.2] * (rows - 2))
    ax = fig.add_subplot(gs[0, :])
    _flows(ax, traces)
    ax.set_title(title)
    axv = fig.add_subplot(gs[1, :], sharex=ax)
    styles = controller_styles(list(traces))
    for ctrl, tr in traces.items():
        axv.plot(tr["t"], tr["x"], label=f"{ctrl} valve x", **styles[ctrl])
    axv.set_ylabel("valve position, %")
    axv.set_xlabel("t, s")
    axv.grid(alpha=0.3)
    for i, window in enumerate(zooms):
        axz = fig.add_subplot(gs[2 + i // 2, i % 2])
        _flows(axz, traces, window, legend=False)
        axz.set_title(f"zoom {window[0]:g}-{window[1]:g} s", fontsize=9)
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def plot_case_grid(case_traces: dict[str, str | Path], out_png: str | Path, title: str = "", ncols: int = 2) -> Path:
    """One flow panel per case (the DoE's 2 x 2 grid), from each case's ``trace.csv``."""
    n = len(case_traces)
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.5 * ncols, 3.5 * nrows), squeeze=False,
                             constrained_layout=True)
    for ax, (case, path) in zip(axes.flat, case_traces.items(), strict=False):
        _flows(ax, read_trace(path))
        ax.set_title(case, fontsize=9)
        ax.set_xlabel("t, s")
    return _save_grid(fig, axes, n, title, out_png)


def _save_grid(fig, axes, n_used: int, title: str, out_png: str | Path) -> Path:
    """Hide a grid's unused panels, title it, save it as PNG and close it."""
    for ax in list(axes.flat)[n_used:]:
        ax.set_visible(False)
    fig.suptitle(title)
    out_png = Path(out_png)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def _running_mean(x: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(x, 0, 0.0))
    n = np.arange(1, len(x) + 1)
    lo = np.clip(n - window, 0, None)
    return (c[n] - c[lo]) / (n - lo)


def plot_learning_curves(metrics_csvs: Sequence[str | Path], out_png: str | Path, title: str = "",
                         window: int = 50) -> Path:
    """Per stage, the episode return and its running mean, in stage order on one page.

    Like the paper's Graded-Learning figure: one panel per stage, the x axis counting the stage's
    episodes, and the cumulative episode count in each panel's title.
    """
    import csv

    stages = []
    for path in metrics_csvs:
        with Path(path).open(newline="") as fh:
            rows = list(csv.DictReader(fh))
        ret = np.array([float(r["return"]) for r in rows])
        name = rows[0]["stage"] if rows else Path(path).parent.name
        stages.append((name, ret))
    n = len(stages)
    ncols = 2 if n > 1 else 1
    nrows = (n + ncols - 1) // ncols
    fig, axes = plt.subplots(nrows, ncols, figsize=(6 * ncols, 2.8 * nrows), squeeze=False, constrained_layout=True)
    total = 0
    for ax, (name, ret) in zip(axes.flat, stages, strict=False):
        ep = np.arange(1, len(ret) + 1)
        ax.plot(ep, ret, lw=0.6, alpha=0.5, color="tab:blue", label="episode return")
        if len(ret):
            ax.plot(ep, _running_mean(ret, window), lw=1.5, color="tab:red", label=f"{window}-episode mean")
        ax.set_title(f"{name} (episodes {total + 1}-{total + len(ret)})", fontsize=9)
        ax.set_xlabel("episode in stage")
        ax.set_ylabel("return")
        ax.grid(alpha=0.3)
        total += len(ret)
    axes.flat[0].legend(fontsize=8, loc="lower right")
    return _save_grid(fig, axes, n, title, out_png)


def plot_sweep(summary: Mapping[str, Any], path: str | Path, title: str = "Sweep") -> Path:
    """Each metric of a sweep's summary against the sweep value: seeds as dots, median and CI as a bar.

    Parameters
    ----------
    summary : mapping
        :func:`valve_torchrl.analysis.sweep.summarize`'s result (or ``sweep.json``).
    path : str or Path
        The PNG to write.
    """
    rows = summary["rows"]
    fig, axes = plt.subplots(1, len(SWEEP_METRICS), figsize=(4.2 * len(SWEEP_METRICS), 4.0), squeeze=False)
    x = np.arange(len(rows))
    for ax, (key, label) in zip(axes[0], SWEEP_METRICS, strict=True):
        for i, r in enumerate(rows):
            m = r[key]
            ax.plot(np.full(len(m["values"]), i), m["values"], "o", color="0.6", ms=4, zorder=1)
            if m["median"] is None:
                continue
            lo = m["median"] if m["ci_low"] is None else m["ci_low"]
            hi = m["median"] if m["ci_high"] is None else m["ci_high"]
            ax.errorbar([i], [m["median"]], yerr=[[m["median"] - lo], [hi - m["median"]]], fmt="s", color="C0",
                        capsize=4, zorder=2)
        ax.set_xticks(x, [r["value"].split("=", 1)[-1] if len(summary["keys"]) == 1 else r["value"] for r in rows],
                      rotation=30, ha="right", fontsize=8)
        finite = [v for r in rows for v in r[key]["values"]]
        if finite and min(finite) > 0 and max(finite) > 20 * min(finite):  # IAE spans decades
            ax.set_yscale("log")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title}: {', '.join(summary['keys']) or 'seeds'} (median, "
                 f"{round(100 * summary['confidence'])} % CI, seeds as dots)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
