"""The package's imports run downward only: no cycles, no module importing a layer above its own.

Every import statement counts, wherever it stands (module level, inside a function, under
``TYPE_CHECKING``), read from the source with :mod:`ast`, so nothing can hide an upward import.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hybridnav"

#: The layers, lowest first. A module may import its own unit (a subpackage or a top-level module) and
#: any unit of a lower layer; never a unit of its own layer or of a higher one.
LAYERS: list[set[str]] = [
    {"config", "files", "resources"},
    {"maps", "obstacles", "rendering", "compose"},
    {"planning"},
    {"worlds"},
    {"env", "models"},
    {"experts", "checkpoint"},
    {"rollout"},
    {"evaluation", "training", "gym"},
    {"cli", "sb3"},
    {"apps"},
]
LAYER_OF = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str) -> set[str]:
    """The hybridnav modules ``name`` imports (``from pkg import sub`` resolves to the submodule)."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in MODULES else base)
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: imports_of(name) for name in MODULES}


def unit(name: str) -> str | None:
    """``hybridnav.training.ppo`` -> ``training``; the root package has no unit."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_unit_has_a_layer():
    assert {unit(m) for m in MODULES} - {None} == set(LAYER_OF)


def upward_imports(name: str, graph: dict[str, set[str]]) -> list[str]:
    """The modules ``name`` imports from another unit of its own layer or of a higher one."""
    here = unit(name)
    return [
        target
        for target in sorted(graph[name])
        if unit(target) != here and (unit(target) is None or LAYER_OF[unit(target)] >= LAYER_OF[here])
    ]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (``[a, b, a]``), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = 1
        stack.append(name)
        for target in sorted(graph.get(name, ())):
            if state.get(target) == 1:
                return stack[stack.index(target) :] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        stack.pop()
        state[name] = 2
        return None

    for name in sorted(graph):
        if name not in state and (cycle := visit(name)):
            return cycle
    return None


@pytest.mark.parametrize("name", sorted(m for m in MODULES if unit(m) is not None))
def test_imports_run_downward(name):
    assert not upward_imports(name, GRAPH), (
        f"{name} imports {upward_imports(name, GRAPH)} from its layer or above"
    )


def test_no_import_cycles():
    assert find_cycle(GRAPH) is None


def test_no_module_level_getattr():
    """No package hides an import behind a module ``__getattr__``."""
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        assert not any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in tree.body), name


def test_the_checks_see_function_level_imports_cycles_and_upward_edges():
    """The graph holds imports made inside functions and package re-exports, and the checks fail on a
    cycle or an upward import."""
    assert "hybridnav.compose" in GRAPH["hybridnav.env.grid_env"]  # imported inside a method
    assert "hybridnav.training.trainer" in GRAPH["hybridnav.training"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    bad = {
        **GRAPH,
        "hybridnav.rollout.runner": GRAPH["hybridnav.rollout.runner"] | {"hybridnav.training.trainer"},
    }
    assert upward_imports("hybridnav.rollout.runner", bad) == ["hybridnav.training.trainer"]
    peer = {**GRAPH, "hybridnav.evaluation.evaluate": {"hybridnav.training.config"}}
    assert upward_imports("hybridnav.evaluation.evaluate", peer) == ["hybridnav.training.config"]
