"""Run one pipeline step and record its wall time in ``provenance.json``.

``python -m valve_torchrl.reporting.timed --dir runs/reproduce --step train -- <command ...>``

The Makefile's reproduce targets wrap each step with it, so the report's provenance holds real
per-step times. The step's exit status is passed through; a failed step records nothing, and so
does a step under ``make -n``, which GNU make still runs when its line names ``$(MAKE)``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from valve_torchrl.reporting.provenance import write_provenance


def under_make_dry_run(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether this runs under ``make -n`` (``--dry-run``, ``--just-print``).

    GNU make writes its single-letter flags as MAKEFLAGS' first word, without a dash (``n``,
    ``kn``, ``n -j2 ...``); long options and variables follow, each word starting with ``-`` or
    after `` -- ``.
    """
    words = environ.get("MAKEFLAGS", "").split()
    return bool(words) and not words[0].startswith("-") and "=" not in words[0] and "n" in words[0]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", required=True, type=Path, help="the reproduce run directory")
    parser.add_argument("--step", required=True, help="the step's name in provenance.json")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command to run")
    args = parser.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        parser.error("no command given after --")
    t0 = time.perf_counter()
    rc = subprocess.call(cmd)
    if under_make_dry_run():
        return rc  # `make -n` still runs the recipe lines that name $(MAKE): a dry run's time is no step's
    if rc == 0:
        args.dir.mkdir(parents=True, exist_ok=True)
        write_provenance(args.dir, {args.step: time.perf_counter() - t0})
    return rc


if __name__ == "__main__":
    sys.exit(main())
