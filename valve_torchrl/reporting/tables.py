"""The one Markdown table writer, and the cell formats every table of the project shares.

The report, the seeds aggregate and the sweep table all write their tables, headings and figure
links here, numbers through :func:`valve_torchrl.formatting.fmt_number`; a new table (issue 13's
frontier, say) is one call of :func:`markdown_table`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from valve_torchrl.formatting import fmt_number

__all__ = ["ci_cell", "code", "figure", "heading", "iqr_cell", "markdown_table", "over_seeds", "range_cell",
           "relative_link"]


def _cell(v: Any) -> str:
    return str(v).replace("|", "\\|").replace("\n", " ")


def code(text: Any) -> str:
    """``text`` as a Markdown code span, literal whatever it holds (``__init__``, ``*``, backticks):
    the fence is one backtick longer than the longest run inside (CommonMark), a newline a space."""
    text = str(text).replace("\n", " ")
    runs = [len(r) for r in re.findall(r"`+", text)]
    fence = "`" * (max(runs, default=0) + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def markdown_table(header: Sequence[Any], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A pipe table as lines, then a blank line; ``|`` in a cell is escaped, a newline a space."""
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |",
             "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return lines + [""]


def heading(level: int, text: str) -> list[str]:
    """A heading of `level` (1 is ``#``) and a blank line."""
    return ["#" * level + " " + text, ""]


def relative_link(path: Path, md_dir: Path) -> str:
    """`path` relative to the folder of the Markdown file that links it, with ``/``."""
    return Path(os.path.relpath(path.resolve(), md_dir.resolve())).as_posix()


def figure(path: Path, alt: str, md_dir: Path) -> list[str]:
    """An image line if the file exists; nothing otherwise (a report links only what exists).

    A destination with a space or a parenthesis is written in angle brackets, CommonMark's form for
    it: bare, ``![a](my runs/x.png)`` is no image, and the HTML embedded no figure."""
    link = relative_link(path, md_dir)
    if any(ch in link for ch in " ()"):
        link = f"<{link}>"
    return [f"![{alt}]({link})", ""] if path.is_file() else []


def iqr_cell(q: Mapping[str, Any]) -> str:
    """``median [q25, q75]`` of :func:`valve_torchrl.analysis.statistics.quartiles`, or ``n/a``."""
    if q["median"] is None:
        return "n/a"
    return f"{fmt_number(q['median'])} [{fmt_number(q['q25'])}, {fmt_number(q['q75'])}]"


def range_cell(r: Mapping[str, Any]) -> str:
    """``median [min, max]`` of :func:`valve_torchrl.analysis.statistics.value_range`, or ``n/a``."""
    if not r["n"]:
        return "n/a"

    def stat(v):  # with values present, a null statistic is an infinity the JSON writer stored as null
        return "\u221e" if v is None and r.get("n_infinite") else fmt_number(v)

    return f"{stat(r['median'])} [{stat(r['min'])}, {stat(r['max'])}]"


def over_seeds(cell: str, stat: Mapping[str, Any], n: int) -> str:
    """``cell`` (a median of ``stat``: ``quartiles`` or ``median_ci``, each with ``n`` and
    ``median``) marked ``(k/n)`` when it is over fewer than the ``n`` seeds: the others have no
    value (unplaced on the front, diverged, or the metric does not apply to them)."""
    return f"{cell} ({stat['n']}/{n})" if stat["median"] is not None and stat["n"] < n else cell


def ci_cell(value: Any, low: Any, high: Any) -> str:
    """``value [low, high]``; ``value`` alone without an interval, ``n/a`` without a value."""
    if value is None:
        return "n/a"
    if low is None:
        return fmt_number(value)
    return f"{fmt_number(value)} [{fmt_number(low)}, {fmt_number(high)}]"
