"""The house's function length: no function or method of logogeo/, localizers/, planners/ or eval/ runs over
80 lines (issue 22: commands are thin, the checks in the config's ``validate``, the work in named steps that
read top to bottom, as KISS-ICP's pipeline does).

A function's length is counted from its ``def`` line to its last line: decorators excluded, docstring, comments
and blank lines included. Methods and nested functions are measured on their own too (``Class.method``,
``outer.inner``).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("logogeo", "localizers", "planners", "eval")
MAX_LINES = 80

# Functions still over the limit, each being split by the engineer who owns its module; skipped by
# test_no_function_runs_over_80_lines until then. test_pending_functions_are_still_long fails once one of them
# is split (or renamed, or removed): then take it off this list.
PENDING = {
}


def function_lengths(source: str) -> list[tuple[int, str, int]]:
    """``(line of def, dotted name, lines)`` of every function and method in ``source``."""
    found: list[tuple[int, str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert child.end_lineno is not None
                found.append((child.lineno, prefix + child.name, child.end_lineno - child.lineno + 1))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def too_long(source: str) -> list[tuple[int, str, int]]:
    """The functions of ``source`` over :data:`MAX_LINES`."""
    return [f for f in function_lengths(source) if f[2] > MAX_LINES]


def _house() -> dict[str, list[tuple[int, str, int]]]:
    """Every module of the packages (relative posix path) with its functions' lengths."""
    return {path.relative_to(ROOT).as_posix(): function_lengths(path.read_text())
            for top in PACKAGES for path in sorted((ROOT / top).rglob("*.py"))}


def test_no_function_runs_over_80_lines() -> None:
    """Every function and method of the packages is at most 80 lines long (but for the PENDING ones)."""
    long = [f"{path}:{line} {name} ({n} lines)" for path, funcs in _house().items()
            for line, name, n in funcs if n > MAX_LINES and (path, name) not in PENDING]
    assert not long, (f"functions over {MAX_LINES} lines (split each into named steps of at most {MAX_LINES} "
                      "lines: the checks, the work, the writing):\n" + "\n".join(long))


def test_pending_functions_are_still_long() -> None:
    """Each PENDING entry still exists and is still over 80 lines, so that the list cannot go stale."""
    house = _house()
    stale = []
    for path, name in sorted(PENDING):
        lengths = [n for _, fname, n in house.get(path, []) if fname == name]
        if not lengths:
            stale.append(f"{path} {name}: not found")
        elif max(lengths) <= MAX_LINES:
            stale.append(f"{path} {name}: now {max(lengths)} lines")
        # else: still over the limit, still pending
    assert not stale, "PENDING entries to take off the list in tests/test_house_functions.py:\n" + "\n".join(stale)


def _function(lines: int, indent: str = "") -> str:
    """A decorated function of exactly ``lines`` lines (def and docstring included)."""
    body = "".join(f"{indent}    x{i} = {i}\n" for i in range(lines - 2))
    return f'{indent}@decorator\n{indent}def f():\n{indent}    """Doc."""\n{body}'


def test_the_measure_flags_81_lines_and_passes_80() -> None:
    assert function_lengths(_function(80)) == [(2, "f", 80)]
    assert too_long(_function(80)) == []
    assert too_long(_function(81)) == [(2, "f", 81)]
    assert too_long("class C:\n" + _function(81, "    ")) == [(3, "C.f", 81)]  # a method, by its dotted name
    assert too_long("def outer():\n" + _function(81, "    ")) == [(1, "outer", 83), (3, "outer.f", 81)]
