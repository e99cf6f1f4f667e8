"""The package's layers import downward only (module-level imports).

plant -> config -> controllers/envs -> agents -> training -> analysis -> reporting -> the apps'
run modules -> apps. A lazy import inside a function is checked by :func:`test_no_lazy_import_reaches_up`; ``test_layers.py`` checks that no import, lazy or not, closes a cycle.
"""

import ast
from pathlib import Path

import valve_torchrl

PACKAGE = Path(valve_torchrl.__file__).parent
LAYERS = [  # lowest first; a module may import its own layer and those below
    ("registry", "io", "checkpoint", "plant", "paper", "formatting"),
    ("config",),
    ("controllers", "envs", "simulation"),
    ("agents",),
    ("training", "evaluation"),
    ("analysis",),
    ("reporting",),
    ("stability_run", "frontier_evaluation"),  # the apps' library functions that also draw figures
    ("entry", "apps", "train", "evaluate", "stability", "report", "frontier"),
]
# Known upward edges, each to be removed when its module moves (none left: the checkpoint format
# moved from training/ to the base layer, which the policy rebuild in agents/ reads).
KNOWN_UPWARD: list[tuple[str, str]] = []
# Lazy (in-function) imports that reach up, each for a reason written where it is: the evaluation
# draws its figures when figures=true (matplotlib only then), and a checkpoint given as policy=
# is rebuilt by the agents layer, the one that knows the actor from the checkpoint's signature.
KNOWN_LAZY_UPWARD = [
    ("controllers.policy", "agents.rebuild"),
    ("evaluation", "reporting.figures"),
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
        out[name.removesuffix(".__init__") if name != "__init__" else ""] = path
    return out


def _imports(mods: dict[str, Path], lazy: bool = False) -> dict[str, set[str]]:
    """Module -> the package modules it imports: at module level, or (``lazy``) inside functions."""
    def resolve(target: str) -> str | None:
        while target and target not in mods:
            target = target.rpartition(".")[0]
        return target or None

    graph = {}
    for name, path in mods.items():
        deps = set()
        tree = ast.parse(path.read_text())
        nodes = ([n for f in ast.walk(tree) if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef)
                  for n in ast.walk(f)] if lazy else tree.body)
        for node in nodes:
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("valve_torchrl."):
                base = node.module.removeprefix("valve_torchrl.")
                for alias in node.names:
                    deps.add(resolve(f"{base}.{alias.name}") if f"{base}.{alias.name}" in mods else resolve(base))
            elif isinstance(node, ast.Import):
                deps |= {resolve(a.name.removeprefix("valve_torchrl.")) for a in node.names
                         if a.name.startswith("valve_torchrl.")}
        graph[name] = {d for d in deps if d and d != name}
    return graph


def _layer(module: str) -> int:
    top = module.split(".")[0]
    return next(i for i, names in enumerate(LAYERS) if top in names)


def test_modules_import_downward_only():
    graph = _imports(_modules())
    assert "training.stage" in graph and "config" in graph["training.stage"]  # the graph is read
    upward = sorted((m, d) for m, deps in graph.items() if m for d in deps if _layer(d) > _layer(m))
    assert upward == KNOWN_UPWARD


def test_no_lazy_import_reaches_up():
    graph = _imports(_modules(), lazy=True)
    assert "reporting.figures" in graph["evaluation"]  # the lazy imports are read
    upward = sorted({(m, d) for m, deps in graph.items() if m for d in deps if _layer(d) > _layer(m)})
    assert upward == KNOWN_LAZY_UPWARD
