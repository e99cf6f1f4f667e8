"""Experiment figures: controllers whose curves coincide stay visible (issue 13).

On Expt-2 the PID's flow and Capaci's coincide until Capaci's first two-move sequence; drawn in
one width and style, the later curve hid the earlier. The check is on the rendered pixels: both
colours must show where the curves lie on top of each other.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from matplotlib import colors as mcolors
from matplotlib import image as mimage

from valve_torchrl.reporting.figures import STYLES, controller_styles, plot_case_grid, plot_trace

HEADER = "t,reference,y,error,u,x,y_true,reference_seen,controller"
STYLES_COLOURS = {"pid": "tab:orange", "capaci": "tab:green", "ddpg": "tab:blue"}


def write_trace(path, curves: dict[str, np.ndarray], t: np.ndarray) -> None:
    """A long-format trace.csv with the given flow per controller (valve x = flow / 4)."""
    rows = [HEADER]
    for ctrl, y in curves.items():
        for ti, yi in zip(t, y, strict=True):
            rows.append(f"{ti},50,{yi},{50 - yi},{yi / 4},{yi / 4},{yi},50,{ctrl}")
    path.write_text("\n".join(rows) + "\n")


def colour_pixels(png, colour: str, tol: float = 0.08) -> int:
    """How many pixels of the image are within `tol` (RGB, 0-1) of `colour`."""
    img = mimage.imread(png)[..., :3]
    return int((np.abs(img - np.asarray(mcolors.to_rgb(colour))).max(axis=-1) < tol).sum())


@pytest.mark.parametrize("plot", ["trace", "grid"])
def test_coinciding_curves_both_show(tmp_path, plot):
    t = np.linspace(0.0, 2000.0, 401)
    y = 50.0 + 30.0 * np.sin(t / 200.0)
    trace = tmp_path / "trace.csv"
    write_trace(trace, {"pid": y, "capaci": y.copy(), "ddpg": y.copy()}, t)  # all three on one curve
    png = tmp_path / "fig.png"
    if plot == "trace":
        plot_trace(trace, png, title="coinciding")
    else:
        plot_case_grid({"case": trace}, png, title="coinciding")
    counts = {c: colour_pixels(png, STYLES_COLOURS[c]) for c in ("pid", "capaci", "ddpg")}
    # Each colour covers a visible share of the curve: the widest (PID) shows at the sides of the
    # others and in Capaci's dash gaps, Capaci at the sides of the thin DDPG line. (Drawn alike,
    # the last curve left the one below it under 2 % of the pixels of the one on top.)
    assert min(counts.values()) > 0.15 * max(counts.values()) and min(counts.values()) > 100, counts


def test_styles_are_distinct_and_the_widest_is_drawn_first():
    ctrls = ["pid", "ddpg", "capaci", "open_loop", "pi_simc", "pi_lambda", "pi_amigo", "pi_zn", "p4", "p5",
             "p6", "p7", "p8"]
    s = controller_styles(ctrls)
    assert list(s) == ctrls
    for a, b in itertools.combinations(ctrls, 2):
        assert (str(s[a]["ls"]), s[a]["lw"]) != (str(s[b]["ls"]), s[b]["lw"]), (a, b)
    by_z = sorted(ctrls, key=lambda c: s[c]["zorder"])
    widths = [s[c]["lw"] for c in by_z]
    assert widths == sorted(widths, reverse=True)  # a curve on top is never wider than one below it
    assert {c: s[c]["color"] for c in STYLES_COLOURS} == STYLES_COLOURS  # the report's colours kept
    assert set(STYLES) >= set(STYLES_COLOURS)
