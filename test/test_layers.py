"""The package's layers, read from its imports (ast, no module is imported): commands/ and cli.py on top,
core/ at the bottom, and no import circle, neither between subpackages nor between modules, counting the
imports inside functions and under ``TYPE_CHECKING`` too (a lazy import back into a module that imports this
one is a circle all the same, only deferred). ``from pkg import mod`` imports the module pkg.mod; the
implicit import of a module's parent packages is not counted (a package may re-export its modules)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "llm_nar_ros"
TOP = "llm_nar_ros"
# What a ROS-free, torch-free core must not import (core/__init__.py says so).
CORE_FORBIDDEN = ("rclpy", "torch")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


class _Imports(ast.NodeVisitor):
    """Every import of one module as (absolute name, at top level); a function's body is not top level (it
    runs when called), a class body is (it runs at import)."""

    def __init__(self, module: str, is_package: bool):
        self.base = module.split(".") if is_package else module.split(".")[:-1]
        self.found: list[tuple[str, bool]] = []
        self.depth = 0

    def _visit_function(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _visit_function

    def visit_Import(self, node: ast.Import) -> None:
        self.found += [(a.name, self.depth == 0) for a in node.names]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.base[:len(self.base) - (node.level - 1)]
            module = ".".join(base + ([node.module] if node.module else []))
        else:
            module = node.module or ""
        for a in node.names:
            # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name`` only mod.
            self.found.append((f"{module}.{a.name}" if f"{module}.{a.name}" in MODULES else module, self.depth == 0))


def _imports() -> dict[str, list[tuple[str, bool]]]:
    out = {}
    for name, path in MODULES.items():
        visitor = _Imports(name, path.name == "__init__.py")
        visitor.visit(ast.parse(path.read_text(), str(path)))
        out[name] = visitor.found
    return out


IMPORTS = _imports()


def _layer(module: str) -> str:
    """The subpackage (or top-level module) a module of the package belongs to: core, nodes, cli, ..."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _inside(module: str, layer: str) -> bool:
    return module == f"{TOP}.{layer}" or module.startswith(f"{TOP}.{layer}.")


def test_the_walk_sees_the_package():
    assert f"{TOP}.cli" in MODULES and f"{TOP}.core.grid" in MODULES and f"{TOP}.commands.options" in MODULES
    assert (f"{TOP}.commands.options", True) in IMPORTS[f"{TOP}.commands.solve"]   # a relative import resolved


def test_only_the_commands_and_the_cli_import_them():
    wrong = [f"{m} -> {t}" for m, found in IMPORTS.items() for t, _ in found
             if (_inside(t, "commands") or _inside(t, "cli"))
             and not (_inside(m, "commands") or _inside(m, "cli"))]
    assert not wrong, "the command line is the top layer; below it, import the library instead:\n" + "\n".join(wrong)


def test_core_is_the_bottom_layer():
    # Today core imports nothing of the package outside itself: every other subpackage builds on it.
    wrong = [f"{m} -> {t}" for m, found in IMPORTS.items() if _inside(m, "core") for t, _ in found
             if (t.startswith(f"{TOP}.") and not _inside(t, "core")) or t.split(".")[0] in CORE_FORBIDDEN]
    assert not wrong, "core/ imports only core/, the standard library and plain third-party code:\n" + "\n".join(wrong)


def _edges(top_level_only: bool) -> dict[tuple[str, str], str]:
    edges = {}
    for m, found in IMPORTS.items():
        for t, top in found:
            if (top or not top_level_only) and t.startswith(f"{TOP}.") and _layer(m) not in ("", _layer(t)):
                edges.setdefault((_layer(m), _layer(t)), f"{m} -> {t}" + ("" if top else " (in a function)"))
    return edges


def _cycles(edges) -> list[list[str]]:
    """The strongly connected components of more than one layer (Tarjan)."""
    graph: dict[str, set[str]] = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
        graph.setdefault(b, set())
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


@pytest.mark.parametrize("top_level_only", [True, False], ids=["when loaded", "in functions too"])
def test_no_import_cycle_between_subpackages(top_level_only):
    edges = _edges(top_level_only)
    cycles = _cycles(edges)
    detail = "\n".join(f"{' <-> '.join(c)}: " + "; ".join(e for (a, b), e in sorted(edges.items())
                                                         if a in c and b in c) for c in cycles)
    assert not cycles, "subpackages that import each other:\n" + detail


def _module_edges() -> dict[tuple[str, str], str]:
    """Every import of one module of the package by another, at module level or inside a function."""
    edges = {}
    for m, found in IMPORTS.items():
        for t, top in found:
            if t in MODULES and t != m:
                edge = edges.get((m, t))
                if edge is None or (top and edge.endswith(" (in a function)")):
                    edges[(m, t)] = f"{m} -> {t}" + ("" if top else " (in a function)")
    return edges


def test_no_import_circle_between_modules():
    # Within a subpackage too: a mixin that imports the class it is mixed into, a helper module that imports
    # its caller back. Pass what the lower module needs in (an object, a callable) instead.
    edges = _module_edges()
    cycles = _cycles(edges)
    detail = "\n".join(f"{' <-> '.join(c)}:\n  " + "\n  ".join(e for (a, b), e in sorted(edges.items())
                                                              if a in c and b in c) for c in cycles)
    assert not cycles, "modules that import each other (directly or round a circle):\n" + detail


def test_the_walk_sees_deferred_and_type_checking_imports():
    # What a circle can hide behind: an import inside a function (or a method), one under TYPE_CHECKING.
    source = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .cbs import CBS\n"
              "class Mixin:\n    def solve(self):\n        from . import grid\n")
    walk = _Imports(f"{TOP}.core.cbs_heuristics", is_package=False)
    walk.visit(ast.parse(source))
    assert (f"{TOP}.core.cbs", True) in walk.found and (f"{TOP}.core.grid", False) in walk.found
    edges = _module_edges()
    assert edges[(f"{TOP}.llm.backends", f"{TOP}.llm.backends.embedded")].endswith("(in a function)")


@pytest.mark.parametrize("edges,cycles", [
    ({("a", "b"): "", ("b", "c"): ""}, []),
    ({("a", "b"): "", ("b", "c"): "", ("c", "a"): "", ("c", "d"): ""}, [["a", "b", "c"]]),
])
def test_the_cycle_finder_finds_cycles(edges, cycles):
    assert _cycles(edges) == cycles
