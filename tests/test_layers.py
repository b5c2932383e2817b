"""The package's one-way layers, read from every module's imports with ast (nothing is imported).

Each module imports only modules of its own layer or below, and no import closes a circle.
Lazy imports inside functions count too: they are imports all the same.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dronenav_mj"

LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "dronenav_mj.registration",
        "dronenav_mj.io",
        "dronenav_mj.stats",
        "dronenav_mj.numerics",
        "dronenav_mj.runlog",
        "dronenav_mj.docstrings",
    ),
    ("dronenav_mj.maps", "dronenav_mj.mapf", "dronenav_mj.scenarios"),
    ("dronenav_mj.mdp",),
    ("dronenav_mj.sim", "dronenav_mj.render"),
    ("dronenav_mj.envs",),
    ("dronenav_mj.agents",),
    (
        "dronenav_mj.config",
        "dronenav_mj.train",
        "dronenav_mj.lockstep",
        "dronenav_mj.multi_train",
        "dronenav_mj.multi_run",
    ),
    ("dronenav_mj.evaluate", "dronenav_mj.multi_rollout"),
    ("dronenav_mj.video", "dronenav_mj.plots", "dronenav_mj.multi_video", "dronenav_mj.watch"),
    ("dronenav_mj.experiments",),
    ("dronenav_mj.cli", "dronenav_mj.cli_multi", "dronenav_mj.__main__"),
)
"""From the ground up; a name stands for the module or the package and everything under it.

io (atomic files, checkpoints), stats (estimators), numerics (kernel pinning, the machine
record), runlog (live metrics and TensorBoard files) and docstrings (config field docs) need
nothing of the package, so they sit at the bottom; mapf (multi-agent plans) and scenarios (.scen files) work on maps alone; render
draws frames from maps and MuJoCo models, beside sim, so the envs can render; config (the run
config and `--set` routing) sits beside train, which re-exports it; lockstep and
multi_train are training loops (multi_run a multi-drone run directory), multi_rollout an episode loop, multi_video and watch (the
browser viewer) show flights.

The package itself (`dronenav_mj/__init__.py`) is the public entry, above every layer: it
registers the gym ids and offers `parallel_env`; modules import from it only `__version__`.
"""
FACADE = "dronenav_mj"


def modules() -> dict[str, Path]:
    """Every module of the package by dotted name."""
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        found[".".join(parts).removesuffix(".__init__")] = path
    return found


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package modules `name` imports (relative imports resolved)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            candidates = [base] + [f"{base}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            candidates = [a.name for a in node.names]
        else:
            continue
        for c in candidates:
            while c and c not in known:
                c = c.rpartition(".")[0]
            # importing a submodule runs the package's __init__, which is not a dependency edge
            if c and c != name and c != FACADE:
                out.add(c)
    return out


def layer_of(name: str) -> int:
    """Index in LAYERS of a module (the most specific entry that covers it)."""
    if name == FACADE:
        return len(LAYERS)
    best, depth = -1, -1
    for i, layer in enumerate(LAYERS):
        for entry in layer:
            if (name == entry or name.startswith(entry + ".")) and entry.count(".") > depth:
                best, depth = i, entry.count(".")
    return best


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def test_every_module_has_a_layer() -> None:
    missing = sorted(name for name in modules() if layer_of(name) < 0)
    assert not missing, f"modules without a layer (add them to LAYERS in {__file__}): {missing}"


def test_no_import_goes_up_a_layer() -> None:
    upward = [
        f"{name} (layer {layer_of(name)}) imports {other} (layer {layer_of(other)})"
        for name, targets in sorted(graph().items())
        for other in sorted(targets)
        if layer_of(other) > layer_of(name)
    ]
    assert not upward, "imports that go up a layer:\n" + "\n".join(upward)


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles() -> None:
    assert circles(graph()) == []


@pytest.mark.parametrize(
    ("edges", "expected"),
    [
        ({"a": {"b"}, "b": {"a"}, "c": set()}, [["a", "b"]]),
        ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ],
)
def test_the_circle_finder_finds_circles(edges: dict, expected: list) -> None:
    assert circles(edges) == expected


def test_the_layer_check_sees_an_upward_import(tmp_path: Path) -> None:
    """A module of the envs layer importing train is reported (the check can fail)."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from dronenav_mj.train import fit\n")
    known = {**modules(), "dronenav_mj.envs.bad": bad}
    targets = imports("dronenav_mj.envs.bad", bad, known)
    assert "dronenav_mj.train" in targets
    assert layer_of("dronenav_mj.train") > layer_of("dronenav_mj.envs.bad")
