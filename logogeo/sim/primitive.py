"""The scene's building block, :class:`Primitive` (a static box or cylinder), and the rounding that every number
of a scene goes through (:func:`_r`, to 0.1 mm / 1e-4 rad).

Below :mod:`logogeo.sim.grid`, which rasterises the primitives' footprints, and :mod:`logogeo.sim.scene`, which
lays them out and writes their MJCF; ``Primitive`` is also importable from :mod:`logogeo.sim.scene`, where it was
first defined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from logogeo.lie.matrix import wrap_angle

__all__ = ["Primitive"]

_Q = 4  # decimals kept for every number (0.1 mm, 1e-4 rad)


def _r(x: float) -> float:
    return round(float(x), _Q) + 0.0  # + 0.0 turns -0.0 into 0.0


@dataclass(frozen=True)
class Primitive:
    """A static box or cylinder of the scene.

    Attributes:
        kind: ``"box"`` or ``"cylinder"``.
        pos: centre ``(x, y, z)`` in metres.
        size: MuJoCo half-sizes: box ``(hx, hy, hz)`` (stored with ``hx >= hy``), cylinder ``(radius, half_height)``.
        yaw: rotation about world z, radians.
        material: index into :attr:`logogeo.sim.scene.Scene.materials`.
        role: ``"wall"``, ``"lintel"``, ``"furniture"`` or ``"pillar"``.
    """

    kind: str
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float = 0.0
    material: int = 0
    role: str = "furniture"

    def __post_init__(self) -> None:
        size = tuple(_r(s) for s in self.size)
        yaw = float(self.yaw)
        if self.kind == "box" and size[1] > size[0]:
            size = (size[1], size[0], size[2])
            yaw += math.pi / 2
        if self.kind == "cylinder":
            yaw = 0.0
        yaw = wrap_angle(yaw)
        if self.kind == "box":  # a box is symmetric under a half turn: keep yaw in (-pi/2, pi/2]
            if yaw <= -math.pi / 2 + 1e-9:
                yaw += math.pi
            elif yaw > math.pi / 2 + 1e-9:
                yaw -= math.pi
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "pos", tuple(_r(p) for p in self.pos))
        object.__setattr__(self, "yaw", _r(yaw))

    @property
    def z_range(self) -> tuple[float, float]:
        """Bottom and top height of the primitive."""
        return (self.pos[2] - self.size[-1], self.pos[2] + self.size[-1])

    def footprint_radius(self) -> float:
        """Radius of a disc around ``pos`` that contains the footprint."""
        if self.kind == "cylinder":
            return self.size[0]
        return math.hypot(self.size[0], self.size[1])

    def face_size(self) -> tuple[float, float]:
        """Width and height (metres) of the primitive's largest vertical face (for ``texrepeat``)."""
        if self.kind == "cylinder":
            return (2 * math.pi * self.size[0], 2 * self.size[1])
        return (2 * self.size[0], 2 * self.size[2])
