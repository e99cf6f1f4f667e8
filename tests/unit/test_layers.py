"""The package's layers, read from its source: who imports whom (every import, function-level too).

plant -> controllers/envs -> agents/training -> analysis -> reporting -> apps. Checked here:
no import cycle anywhere; ``analysis`` is pure (no reporting, plotting, Markdown, Hydra or app
code); ``reporting`` calls no app; no library module touches Hydra's global state.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[2] / "valve_torchrl"
#: Modules that run things (the apps, their library functions and the simulator they drive).
APPS = {"valve_torchrl.train", "valve_torchrl.evaluate", "valve_torchrl.stability", "valve_torchrl.report",
        "valve_torchrl.evaluation", "valve_torchrl.stability_run", "valve_torchrl.simulation"}


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every module `path` imports, at the top or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}  # `from pkg import module`
    return out


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = {module_name(p): p for p in PKG.rglob("*.py")}
    return {m: {i for i in imports_of(p) if i in mods and i != m} for m, p in mods.items()} | {
        f"{m}:external": {i for i in imports_of(p) if not i.startswith("valve_torchrl")} for m, p in mods.items()}


def internal(graph):
    return {m: deps for m, deps in graph.items() if not m.endswith(":external")}


def test_no_import_cycle(graph):
    g = internal(graph)
    # A package imports its own submodules' parents implicitly; only module-to-module edges count.
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in g.get(m, ()):
            if state.get(d) == 1:
                cycles.append(" -> ".join(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)
    assert not cycles, "import cycles: " + "; ".join(cycles)


def test_analysis_is_pure(graph):
    g = internal(graph)
    analysis = [m for m in g if m.startswith("valve_torchrl.analysis.")]
    assert "valve_torchrl.analysis.stability" in analysis and "valve_torchrl.analysis.aggregate" in analysis
    for m in analysis:
        bad = {d for d in g[m] if d.startswith("valve_torchrl.reporting") or d in APPS
               or d.startswith(("valve_torchrl.training", "valve_torchrl.agents", "valve_torchrl.envs"))}
        assert not bad, f"{m} imports {sorted(bad)}"
        ext = graph[f"{m}:external"]
        assert not {e for e in ext if e.split(".")[0] in ("matplotlib", "markdown_it", "hydra")}, (m, ext)


def test_reporting_calls_no_app(graph):
    g = internal(graph)
    for m in (m for m in g if m.startswith("valve_torchrl.reporting")):
        assert not g[m] & APPS, f"{m} imports {sorted(g[m] & APPS)}"


def test_no_library_module_touches_hydras_global_state():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        assert "GlobalHydra" not in text and "initialize_config_dir" not in text, path
