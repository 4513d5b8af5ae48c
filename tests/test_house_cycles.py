"""No import cycles among the house's modules (logogeo/, localizers/, planners/, eval/).

The graph is read from the source with :mod:`ast`, not by importing anything, and it counts every
import of a project module wherever it stands in the file: at module level, inside a function, or
under ``if TYPE_CHECKING:``. An in-function or type-only import hides a cycle from the
interpreter but not from the reader, so here it counts like any other.

How an import becomes an edge (``importer -> imported``, both dotted module names; a package is
its ``__init__``):

* ``import a.b.c`` is an edge to ``a.b.c`` (or to the longest prefix of it that is a module of the
  house); the parent packages ``a`` and ``a.b`` that Python also runs are not edges.
* ``from a.b import name`` is an edge to the submodule ``a.b.name`` when that is a module, and to
  the package ``a.b`` (its ``__init__``) otherwise; relative imports are resolved first.
* So a package's ``__init__`` that imports its submodules to re-export their names has edges
  ``pkg -> pkg.sub``, and a submodule that imports a re-exported name from the package
  (``from pkg import X``) has the edge ``pkg.sub -> pkg``: when ``pkg/__init__`` imports
  ``pkg.sub``, that is a cycle. The cure is to import the name from the submodule that defines it.

Imports of other libraries (numpy, torch, mujoco, ...) are not edges, nor are the names a module resolves
at run time with :func:`importlib.import_module` (the lazy ``__getattr__`` of ``logogeo`` and
``logogeo.sim``, whose ``TYPE_CHECKING`` imports do count; the registries' ``"module:Class"`` strings).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("logogeo", "localizers", "planners", "eval")

# An edge: (importer, imported, "path:line" of the import statement in the importer).
Edge = tuple[str, str, str]


def _modules(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted name -> file, for every ``.py`` file under the top-level packages."""
    mods: dict[str, Path] = {}
    for top in packages:
        for path in sorted((root / top).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The longest prefix of a dotted name that is one of the house's modules."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in mods:
            return candidate
        parts.pop()
    return None


def import_graph(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, list[Edge]]:
    """Module -> its edges to other modules of ``packages`` under ``root`` (every import counts)."""
    mods = _modules(root, packages)
    graph: dict[str, list[Edge]] = {m: [] for m in mods}
    for mod, path in mods.items():
        is_package = path.name == "__init__.py"
        where = path.relative_to(root).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    # the package this module sits in; one level up per extra dot
                    base = mod.split(".") if is_package else mod.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.append(sub if alias.name != "*" and sub in mods else source)
            for target in targets:
                hit = _resolve(target, mods)
                edge = (mod, hit, f"{where}:{node.lineno}")
                if hit is not None and hit != mod and edge not in graph[mod]:
                    graph[mod].append(edge)
    return graph


def strongly_connected(graph: dict[str, list[Edge]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted({e[1] for e in graph[start]})))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted({e[1] for e in graph[child]}))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return components


def _cycle_in(component: list[str], graph: dict[str, list[Edge]], start: str) -> list[Edge]:
    """A shortest cycle through ``start`` inside the component, as its edges (breadth-first)."""
    members = set(component)
    came_by: dict[str, Edge] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for edge in graph[node]:
                target = edge[1]
                if target not in members:
                    continue
                if target == start:
                    chain = [edge]
                    while chain[0][0] != start:
                        chain.insert(0, came_by[chain[0][0]])
                    return chain
                if target not in came_by:
                    came_by[target] = edge
                    following.append(target)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")  # a component always has one


def describe_cycles(graph: dict[str, list[Edge]]) -> list[str]:
    """The cycles of each strongly connected component, as chains ``a -> b -> a`` with the file:line of each
    edge: a shortest cycle through each module of the component that no cycle printed before passes through."""
    lines = []
    for component in strongly_connected(graph):
        lines.append(f"  strongly connected: {', '.join(component)}")
        covered: set[str] = set()
        for start in component:
            if start in covered:
                continue
            chain = _cycle_in(component, graph, start)
            covered.update(edge[0] for edge in chain)
            edges = "\n".join(f"        {a} -> {b}  ({where})" for a, b, where in chain)
            lines.append(f"    {' -> '.join([start] + [edge[1] for edge in chain])}\n{edges}")
    return lines


def test_the_house_has_no_import_cycles() -> None:
    """No strongly connected component in the import graph of logogeo/, localizers/, planners/, eval/."""
    graph = import_graph(ROOT)
    assert len(graph) > 100, f"too few modules found under {ROOT}: {sorted(graph)}"
    cycles = describe_cycles(graph)
    assert not cycles, "import cycles among the house's modules:\n" + "\n".join(cycles)


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_the_cycle_check_finds_cycles(tmp_path: Path) -> None:
    """The same graph finds a module-level, an in-function, a TYPE_CHECKING and an ``__init__``
    re-export cycle in a synthetic package, and none where the imports only flow one way."""
    _write(
        tmp_path,
        {
            "toy/__init__.py": "from toy.reexp_a import A\n",
            # module level, absolute and relative
            "toy/plain_a.py": "import toy.plain_b\n",
            "toy/plain_b.py": "from . import plain_a\n",
            # inside a function
            "toy/func_a.py": "from toy.func_b import g\n\ndef f():\n    return g()\n",
            "toy/func_b.py": "def g():\n    from toy.func_a import f\n    return f\n",
            # under TYPE_CHECKING
            "toy/sub/__init__.py": "",
            "toy/sub/typed_a.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..typed_b import B\n"
            ),
            "toy/typed_b.py": "from toy.sub import typed_a\nclass B: ...\n",
            # a submodule importing a name the package's __init__ re-exports from it
            "toy/reexp_a.py": "class A: ...\n",
            "toy/reexp_b.py": "from toy import A\n",
            "toy/reexp_c.py": "from toy import reexp_b\n",
            "toy/user.py": "import numpy\nfrom toy.reexp_a import A\n",  # not a cycle: one way only
        },
    )
    graph = import_graph(tmp_path, ("toy",))
    found = {tuple(component) for component in strongly_connected(graph)}
    assert found == {
        ("toy.plain_a", "toy.plain_b"),
        ("toy.func_a", "toy.func_b"),
        ("toy.sub.typed_a", "toy.typed_b"),
    }, found
    assert ("toy.reexp_c", "toy.reexp_b", "toy/reexp_c.py:1") in graph["toy.reexp_c"]  # the submodule
    assert ("toy.reexp_b", "toy", "toy/reexp_b.py:1") in graph["toy.reexp_b"]  # the package
    assert not any(edge[1] == "numpy" for edge in graph["toy.user"])

    # the __init__ re-export cycle: toy -> toy.reexp_a, and reexp_a imports the name from toy
    _write(
        tmp_path,
        {
            "toy/__init__.py": "from toy.reexp_a import A\nfrom toy.typed_b import B\n",
            "toy/reexp_a.py": "from toy import B\nclass A: ...\n",
        },
    )
    graph = import_graph(tmp_path, ("toy",))
    assert ["toy", "toy.reexp_a"] in strongly_connected(graph)
    message = "\n".join(describe_cycles(graph))
    assert "toy -> toy.reexp_a -> toy" in message, message
    assert "toy/reexp_a.py:1" in message and "toy/__init__.py:1" in message, message
