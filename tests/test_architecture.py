"""The house's architecture as tests: the import layering (import-linter) and light imports.

The layering (eval > planners > localizers > logogeo, imports flow downward only) and the rule that
each heavy optional library is imported by the one module that wraps it are import-linter
contracts in pyproject.toml (``[tool.importlinter]``), checked over every subpackage, lazy
function-level imports included. ``make lint`` runs the same check. The rules on the code itself (module
size, pose maths through the core, the named constants) are tests/test_house_rules.py.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "mujoco", "open3d", "gtsam", "kiss_icp", "ray", "cv2", "PIL", "matplotlib", "scipy")
LIGHT_MODULES = (
    "logogeo",
    "logogeo.lie",
    "logogeo.lie.matrix",
    "logogeo.camera",
    "logogeo.mount",
    "logogeo.trajectory",
    "logogeo.alignment",
    "logogeo.tum_file",
    "logogeo.metrics",
    "logogeo.io",
)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_import_contracts_hold() -> None:
    """`lint-imports`: the layers contract and the one-wrapper-per-library contracts."""
    if importlib.util.find_spec("importlinter") is None:
        pytest.skip("import-linter is not installed (pip install 'logogeo[dev]'); layering not checked")
    code = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"
    proc = subprocess.run(
        [sys.executable, "-c", code, "--no-cache"], cwd=ROOT, env=_env(), capture_output=True, text=True
    )
    assert proc.returncode == 0, f"lint-imports failed:\n{proc.stdout}\n{proc.stderr}"
    assert "0 broken" in proc.stdout, proc.stdout


def test_import_logogeo_loads_numpy_only() -> None:
    """`import logogeo` and its core modules load none of the heavy or optional libraries."""
    code = (
        "import importlib, sys\n"
        f"for name in {LIGHT_MODULES!r}: importlib.import_module(name)\n"
        f"bad = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "assert not bad, f'imported by the core: {bad}'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env=_env(), cwd=ROOT)


def test_ruff_is_clean() -> None:
    """`ruff check .` (the style of pyproject.toml's [tool.ruff]) finds nothing: part of the house check."""
    import shutil

    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(exe).exists():
        pytest.skip("ruff is not installed (pip install 'logogeo[dev]'); style not checked")
    proc = subprocess.run([exe, "check", "."], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, f"ruff check . failed:\n{proc.stdout}\n{proc.stderr}"
