"""logogeo: the typed geometry core for localization drift and planning studies.

Lie groups (:class:`SO2`, :class:`SE2`, :class:`SO3`, :class:`SE3`), the pinhole camera, the
yaw-free camera mount, trajectories and drift metrics, dataset readers, and (optionally, in
:mod:`logogeo.sim`) an embedded MuJoCo world. ``import logogeo`` imports numpy only; the names
below are resolved lazily on first use so that each submodule loads only when it is needed.

Conventions (see ``docs/conventions.md``): metres, radians, seconds; OpenCV camera frame
(x right, y down, z forward); chassis frame x forward, y left, z up; ``T_a_b`` maps
b-coordinates into frame a; tangent vectors are ordered (v, omega).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# The one version string: pyproject.toml reads it from here ([tool.setuptools.dynamic]).
__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    "SO2": "logogeo.lie",
    "SE2": "logogeo.lie",
    "SO3": "logogeo.lie",
    "SE3": "logogeo.lie",
    "PinholeCamera": "logogeo.camera",
    "CameraMount": "logogeo.mount",
    "Trajectory": "logogeo.trajectory",
    "RGBDFrame": "logogeo.io",
    "RGBDSequence": "logogeo.io",
    "read_sequence": "logogeo.io",
}

__all__ = [*_EXPORTS, "metrics", "io", "__version__"]

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.io import RGBDFrame, RGBDSequence, read_sequence
    from logogeo.lie import SE2, SE3, SO2, SO3
    from logogeo.mount import CameraMount
    from logogeo.trajectory import Trajectory


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    if name in ("metrics", "io", "lie", "camera", "mount", "trajectory", "alignment", "tum_file"):
        module = importlib.import_module(f"logogeo.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'logogeo' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
