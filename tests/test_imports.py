"""The import graph of the four packages: no import cycles between modules, and no layer imports a layer
above it (docs/design.md §1, "The rooms of dos_envs").

Every module is parsed with `ast`, so nothing is imported and no import has side effects. Every import in a
module is an edge, wherever it stands: at the top, inside a function, or under `if TYPE_CHECKING:` (an
annotation that names a module is a dependency on it as much as a call is). `import a.b` and `from a import
b` are edges to the module `a.b` where there is one, else to the package `a`; imports of other packages
(numpy, highway-env, ...) are not edges. The package `__init__` modules that Python runs on the way to a
module are not counted: they are the packages' doors, not what the module uses.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dos_envs", "experts", "reasonnet_agent", "rl_agent")

# The layers, lowest first: a module may import modules of its own layer and of the layers below, never one
# above. A pattern "p.*" covers the package p and everything in it, a plain name that module alone; a
# module belongs to the layer of its most specific pattern (a plain name, else the longest package).
LAYERS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("plumbing", ("dos_envs.plumbing.*",),
     "processes, pools, files, command lines and config schemas know nothing of driving"),
    ("contract", ("dos_envs", "dos_envs.contract"),
     "the scenario names and the constants everything agrees on hold no simulator, so anything may use them"),
    ("simulation", ("dos_envs.simulation.*",),
     "the world and its actors know nothing of who observes or judges them"),
    ("sensors and scoring", ("dos_envs.sensors.*", "dos_envs.views", "dos_envs.labels", "dos_envs.observations",
                             "dos_envs.scoring.*"),
     "what can be seen of the world and how a drive is judged only read the simulation"),
    ("envs", ("dos_envs.envs.*",),
     "the scenarios make a world, its sensors and its scoring into Gymnasium envs"),
    ("agents", ("dos_envs.agent", "dos_envs.rollout", "experts.*", "reasonnet_agent.*", "rl_agent.*"),
     "agents and the data they learn from drive an env through the Gymnasium API"),
    ("programs", ("dos_envs.benchmark.*", "dos_envs.analysis.*", "dos_envs.tools.*", "experts.dataset.collect",
                  "reasonnet_agent.train", "reasonnet_agent.ablations", "rl_agent.train"),
     "the command-line programs run agents on envs, so nothing runs them in turn"),
)

# Cycles known and left for now, each with the reason: a cycle found here that is not listed fails, and so
# does a listed one that is gone (take its line out).
KNOWN_CYCLES: tuple[tuple[frozenset[str], str], ...] = ()


def modules(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    """Every module of `packages` under `root` by its dotted name (a package by its own name)."""
    found = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def import_graph(found: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules among `found` that it imports (see the module docstring)."""

    def target(name: str) -> str | None:
        while name and name not in found:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for module, path in found.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        names = []
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([node.module] if node.module else []))
                names += [f"{base}.{alias.name}" if f"{base}.{alias.name}" in found else base for alias in node.names]
        graph[module] = {t for t in map(target, names) if t is not None and t != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as one cycle through all
    of them in import order, starting at its first module by name."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                components.append(set(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_cycle_through(graph, component) for component in components]


def _cycle_through(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest import path from the component's first module back to itself, within the component."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        step = []
        for v in frontier:
            for w in sorted(graph[v] & component):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    step.append(w)
        frontier = step
    raise AssertionError(f"{sorted(component)} is not strongly connected")


def layer_of(module: str) -> int | None:
    """The index in LAYERS of the module's layer (None: no pattern covers it)."""
    best: tuple[int, int] | None = None  # (specificity, layer)
    for k, (_, patterns, _) in enumerate(LAYERS):
        for pattern in patterns:
            package = pattern.removesuffix(".*")
            if pattern == module:
                specificity = 10_000
            elif pattern.endswith(".*") and (module == package or module.startswith(package + ".")):
                specificity = len(package)
            else:
                continue
            if best is None or specificity > best[0]:
                best = (specificity, k)
    return None if best is None else best[1]


def test_no_import_cycles():
    found = cycles(import_graph(modules()))
    known = {members: reason for members, reason in KNOWN_CYCLES}
    new = [" -> ".join(cycle) for cycle in found if frozenset(cycle) not in known]
    gone = [" <-> ".join(sorted(members)) for members in known if members not in {frozenset(c) for c in found}]
    assert not new, "import cycles:\n  " + "\n  ".join(new)
    assert not gone, "cycles in KNOWN_CYCLES that are gone (take them out):\n  " + "\n  ".join(gone)


def test_every_module_has_a_layer():
    unplaced = [m for m in modules() if layer_of(m) is None]
    assert not unplaced, "modules in no layer of LAYERS (add each where it belongs):\n  " + "\n  ".join(unplaced)


def test_no_module_imports_a_layer_above_its_own():
    upward = []
    for module, imported in sorted(import_graph(modules()).items()):
        own = layer_of(module)
        for other in sorted(imported):
            theirs = layer_of(other)
            if own is not None and theirs is not None and theirs > own:
                upward.append(f"{module} ({LAYERS[own][0]}) imports {other} ({LAYERS[theirs][0]}: {LAYERS[theirs][2]})")
    assert not upward, "imports up the layers:\n  " + "\n  ".join(upward)


def test_the_graph_sees_every_kind_of_import(tmp_path):
    """The check is only as good as its edges: absolute, relative, in-function and TYPE_CHECKING imports
    are all edges, and a cycle through them is found."""
    files = {
        "pkg/__init__.py": "from . import a\n",
        "pkg/a.py": "import numpy\nfrom pkg.sub import b\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/b.py": "def f():\n    from ..c import thing\n",
        "pkg/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.a\nthing = 1\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    graph = import_graph(modules(tmp_path, ("pkg",)))
    assert graph == {"pkg": {"pkg.a"}, "pkg.a": {"pkg.sub.b"}, "pkg.sub": set(), "pkg.sub.b": {"pkg.c"},
                     "pkg.c": {"pkg.a"}}
    assert cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.c", "pkg.a"]]
