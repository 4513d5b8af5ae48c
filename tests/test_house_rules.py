"""The house rules as tests, over every module of logogeo/, localizers/, planners/ and eval/ (parsed with ast,
so comments never count and docstrings only where a check says so).

1. **Small modules.** No module over 500 lines, outside the Lie group kernels (``logogeo/lie/``); no other
   exemption. This is the one place that checks it.
2. **Pose maths through the core.** No point transform written by hand outside ``logogeo/lie/``: call
   :mod:`logogeo.lie.matrix` (``transform_points``, ``inverse_transform_points``, ``transform_points_xy``,
   ``act_points``) or the group types. A *rotation block* is a subscript whose last two indices are slices with an
   upper bound (``T[:3, :3]``, ``T[..., :2, :3]``, ``M[:d, :d]``), transposed or not (``.T``, ``.mT``), or a name
   assigned one in the same scope (``R = T[:3, :3]``, ``R, t = T[:3, :3], T[:3, 3]``); a *translation block* is a
   subscript whose last two indices are a slice with an upper bound and one index (``T[:3, 3]``, ``T[..., :d, d]``),
   or a name assigned one. Flagged:

   - a ``+`` of a translation block and a matmul with a rotation-block operand, the matmul transposed or indexed
     or not: ``p @ T[:3, :3].T + T[:3, 3]``, ``x @ R.T + t``, ``R @ p.T + t``, ``(R @ p[..., None])[..., 0] + t``,
     ``t + p @ R.T``;
   - a matmul of a rotation block with a difference whose subtracted term is a translation block:
     ``(X - t) @ R``, ``R.T @ (X - t)``.

   Matrices that are not pose blocks (``S @ normals.T + offsets``) are not flagged.
3. **One name for the default sensor.** No string constant ``"kinect-v1"`` outside ``logogeo/sim/sensor.py``:
   use ``DEFAULT_SENSOR`` or the profile's ``name``. Prose that mentions the profile (a docstring, a help text) is
   a string of another value and passes.
4. **One field of view.** The number 58 (int or float) is a numeric literal in one file only,
   ``logogeo/sim/config.py`` (``FOV_Y_DEG``); everything else imports the constant. Docstrings are strings, not
   numbers, and pass.

Each check is a function of source text with a synthetic case showing that it fails on a bad source and passes
the core's call. Failure messages list ``path:line``.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("logogeo", "localizers", "planners", "eval")
MAX_LINES = 500
CORE = "logogeo/lie/"  # the Lie group kernels: exempt from the size and transform rules
SENSOR_MODULE = "logogeo/sim/sensor.py"
FOV_MODULE = "logogeo/sim/config.py"
DEFAULT_PROFILE = "kinect-v1"
FOV_DEG = 58


@functools.cache
def _modules() -> tuple[tuple[str, str], ...]:
    """``(path relative to the repository, source)`` of every module of the four packages."""
    out = []
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            out.append((path.relative_to(ROOT).as_posix(), path.read_text()))
    return tuple(out)


# ------------------------------------------------------------------------------ the checks, on source text
def oversized(text: str) -> list[int]:
    """``[MAX_LINES + 1]`` (the first line past the limit) when the module is longer than the limit, else ``[]``."""
    return [MAX_LINES + 1] if len(text.splitlines()) > MAX_LINES else []


def _bounded(s: ast.expr) -> bool:
    return isinstance(s, ast.Slice) and s.lower is None and s.step is None and s.upper is not None


def _index(s: ast.expr) -> bool:
    return isinstance(s, (ast.Constant, ast.Name)) and not isinstance(getattr(s, "value", None), (str, bytes))


def _last_two(node: ast.expr) -> list[ast.expr] | None:
    if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Tuple) and len(node.slice.elts) >= 2:
        return node.slice.elts[-2:]
    return None


def _rotation_block(node: ast.expr) -> bool:
    last = _last_two(_untransposed(node))
    return last is not None and _bounded(last[0]) and _bounded(last[1])


def _translation_block(node: ast.expr) -> bool:
    last = _last_two(node)
    return last is not None and _bounded(last[0]) and _index(last[1])


def _untransposed(node: ast.expr) -> ast.expr:
    while isinstance(node, ast.Attribute) and node.attr in ("T", "mT"):
        node = node.value
    return node


_SCOPES = (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)


def _scope_nodes(scope: ast.AST) -> list[ast.AST]:
    """The nodes of one scope, not those of the functions and classes defined in it (their own scopes)."""
    out: list[ast.AST] = []
    todo = list(ast.iter_child_nodes(scope))
    while todo:
        node = todo.pop()
        out.append(node)
        if not isinstance(node, _SCOPES):
            todo.extend(ast.iter_child_nodes(node))
    return out


def _bindings(nodes: list[ast.AST]) -> tuple[set[str], set[str]]:
    """Names assigned a rotation block and names assigned a translation block in a scope."""
    rot: set[str] = set()
    trans: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Assign):
            pairs = []
            for target in node.targets:
                if isinstance(target, ast.Name):
                    pairs.append((target, node.value))
                elif isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple) \
                        and len(target.elts) == len(node.value.elts):
                    pairs.extend(zip(target.elts, node.value.elts))
        elif isinstance(node, ast.AnnAssign) and node.value is not None:
            pairs = [(node.target, node.value)]
        else:
            continue
        for target, value in pairs:
            if isinstance(target, ast.Name):
                if _rotation_block(value):
                    rot.add(target.id)
                if _translation_block(value):
                    trans.add(target.id)
    return rot, trans


def hand_transforms(source: str) -> list[int]:
    """Lines of the hand point transforms in ``source`` (the patterns of the module docstring)."""
    hits: set[int] = set()
    tree = ast.parse(source)
    for scope in ast.walk(tree):
        if not isinstance(scope, _SCOPES):
            continue
        nodes = _scope_nodes(scope)
        rot_names, trans_names = _bindings(nodes)

        def rotation(x: ast.expr) -> bool:
            x = _untransposed(x)
            return _rotation_block(x) or (isinstance(x, ast.Name) and x.id in rot_names)

        def translation(x: ast.expr) -> bool:
            return _translation_block(x) or (isinstance(x, ast.Name) and x.id in trans_names)

        def rotated(x: ast.expr) -> bool:  # a matmul with a rotation operand, maybe transposed or indexed
            while True:
                x = _untransposed(x)
                if isinstance(x, ast.Subscript) and not _rotation_block(x):
                    x = x.value
                    continue
                break
            return isinstance(x, ast.BinOp) and isinstance(x.op, ast.MatMult) and (rotation(x.left) or
                                                                                     rotation(x.right))

        for node in nodes:
            if not isinstance(node, ast.BinOp):
                continue
            if isinstance(node.op, ast.Add) and ((rotated(node.left) and translation(node.right)) or
                                                 (rotated(node.right) and translation(node.left))):
                hits.add(node.lineno)
            if isinstance(node.op, ast.MatMult):
                for a, b in ((node.left, node.right), (node.right, node.left)):
                    a = _untransposed(a)
                    if isinstance(a, ast.BinOp) and isinstance(a.op, ast.Sub) and translation(a.right) \
                            and rotation(b):
                        hits.add(node.lineno)
    return sorted(hits)


def string_constants(source: str, value: str) -> list[int]:
    """Lines of the string constants equal to ``value`` (a docstring or a help text that mentions it is another
    string)."""
    return sorted({n.lineno for n in ast.walk(ast.parse(source))
                   if isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value == value})


def number_literals(source: str, value: float) -> list[int]:
    """Lines of the int or float literals equal to ``value`` (not bools, not strings: docstrings never count)."""
    return sorted({n.lineno for n in ast.walk(ast.parse(source))
                   if isinstance(n, ast.Constant) and type(n.value) in (int, float) and n.value == value})


def _where(check: Callable[[str], list[int]], skip: tuple[str, ...] = ()) -> dict[str, list[int]]:
    found = {}
    for rel, text in _modules():
        if rel.startswith(skip):
            continue
        lines = check(text)
        if lines:
            found[rel] = lines
    return found


def _listing(found: dict[str, list[int]]) -> str:
    return "\n".join(f"  {rel}:{line}" for rel, lines in sorted(found.items()) for line in lines)


# ------------------------------------------------------------------------------ the rules over the code
def test_modules_do_one_thing_and_stay_small() -> None:
    """No module of logogeo/, localizers/, planners/ or eval/ above 500 lines, except the Lie group kernels."""
    found = _where(oversized, skip=(CORE,))
    sizes = {rel: len(dict(_modules())[rel].splitlines()) for rel in found}
    assert not found, f"modules over {MAX_LINES} lines (split them by job): {sizes}\n{_listing(found)}"


def test_no_hand_point_transform_outside_the_core() -> None:
    """Point transforms go through logogeo.lie.matrix (or the group types), never ``p @ R.T + t`` by hand."""
    found = _where(hand_transforms, skip=(CORE,))
    assert not found, ("hand point transforms (use logogeo.lie.matrix.transform_points, inverse_transform_points, "
                       f"transform_points_xy or act_points):\n{_listing(found)}")


def test_default_sensor_name_is_written_once() -> None:
    """The default sensor profile's name is a string constant in logogeo/sim/sensor.py only."""
    found = _where(lambda text: string_constants(text, DEFAULT_PROFILE), skip=(SENSOR_MODULE,))
    assert not found, (f"the string {DEFAULT_PROFILE!r} outside {SENSOR_MODULE} (use "
                       f"logogeo.sim.sensor.DEFAULT_SENSOR or the profile's name):\n{_listing(found)}")


def test_field_of_view_is_written_once() -> None:
    """The camera's field of view, 58 degrees, is a numeric literal in one file only (logogeo.sim.config)."""
    found = _where(lambda text: number_literals(text, FOV_DEG))
    assert set(found) <= {FOV_MODULE}, (f"the field of view {FOV_DEG} written outside {FOV_MODULE} (import "
                                        f"logogeo.sim.config.FOV_Y_DEG):\n{_listing(found)}")
    assert len(found.get(FOV_MODULE, [])) == 1, f"FOV_Y_DEG is defined once:\n{_listing(found)}"


# ------------------------------------------------------------------------------ each check can fail
def test_oversized_flags_a_long_module() -> None:
    assert oversized("x = 1\n" * (MAX_LINES + 1)) == [MAX_LINES + 1]
    assert oversized("x = 1\n" * MAX_LINES) == []


def test_hand_transforms_flags_the_patterns_and_not_the_core_call() -> None:
    bad = {
        "y = p @ T[:3, :3].T + T[:3, 3]": [1],
        "y = T[:3, 3] + p @ T[:3, :3].T": [1],
        "xy = P @ T_base_world[:2, :3].T + T_base_world[:2, 3]": [1],
        "y = x @ M[..., :d, :d].mT + M[..., :d, d]": [1],
        "R, t = T[:3, :3], T[:3, 3]\nXp = (X - t) @ R": [2],
        "R = T[:3, :3]\nt = T[:3, 3]\nq = R.T @ (p - t)": [3],
        "def f(T, p):\n    R = T[..., :3, :3]\n    t = T[..., :3, 3]\n    return (R @ p[..., None])[..., 0] + t": [4],
        "R, t = T[:3, :3], T[:3, 3]\ny = (R @ p.T).T + t": [2],
    }
    for source, lines in bad.items():
        assert hand_transforms(source) == lines, source
    good = [
        "y = transform_points(T, p)",
        "Xp = inverse_transform_points(T, X)",
        "xy = transform_points_xy(T, P)",
        "counts = S @ normals.T + offsets",  # not a pose block
        "T[:3, :3], T[:3, 3] = R, cd - R @ cs",  # a translation computed, no point moved
        "d = T[:3, :3] @ T2[:3, :3]",  # rotations composed
        '"""p @ T[:3, :3].T + T[:3, 3]"""',  # prose
        "# p @ T[:3, :3].T + T[:3, 3]",  # a comment
        "def f(T):\n    R = T[:3, :3]\n\ndef g(p, R, t):\n    return p @ R.T + t",  # R of another scope
    ]
    for source in good:
        assert hand_transforms(source) == [], source


def test_string_constants_flags_the_literal_not_the_prose() -> None:
    assert string_constants('profile = get_profile("kinect-v1")', DEFAULT_PROFILE) == [1]
    assert string_constants('x = 1\nname = f"kinect-v1"', DEFAULT_PROFILE) == [2]
    assert string_constants("profile = get_profile(DEFAULT_SENSOR)", DEFAULT_PROFILE) == []
    assert string_constants('"""The default is ``kinect-v1``."""\nhelp = "kinect-v1 or clean"',
                            DEFAULT_PROFILE) == []


def test_number_literals_flags_the_number_not_the_text() -> None:
    assert number_literals("cam = from_fov(w, h, math.radians(58.0))", FOV_DEG) == [1]
    assert number_literals("fovy: float = 58", FOV_DEG) == [1]
    assert number_literals("cam = from_fov(w, h, math.radians(FOV_Y_DEG))", FOV_DEG) == []
    assert number_literals('"""fovy 58 degrees"""\nx = 0.58  # 58\ny = "58"', FOV_DEG) == []
