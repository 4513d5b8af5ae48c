"""Where the implicit localizer's shipped files are (no torch here).

:data:`DEFAULT_CHECKPOINT` (and :data:`DEFAULT_SOLVER`) is read by :mod:`localizers.implicit.localizer`
(without importing torch) and
by :mod:`localizers.implicit.checkpoint`, and is importable from both, where it was first defined.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_CHECKPOINT", "DEFAULT_SOLVER"]

DEFAULT_CHECKPOINT = Path(__file__).with_name("default.safetensors")
"""The checkpoint shipped inside the package (see docs/implicit.md for how it was trained)."""

DEFAULT_SOLVER = Path(__file__).with_name("solver.safetensors")
"""The solver head's correspondence weights shipped inside the package (``pose_head="solver"``; trained with
``python -m localizers.implicit.solver_train``, the command is in the file's metadata)."""
