"""The value types of a generated scene: primitives, textures, materials, the generator options, the families.

:mod:`logogeo.sim.scene` assembles them into a :class:`~logogeo.sim.scene.Scene` and re-exports them. Every
number is rounded by :func:`rounded` (0.1 mm / 1e-4 rad) before it is used, so the occupancy grid and the MJCF
see the same geometry. numpy-free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from logogeo.lie.matrix import wrap_angle

__all__ = ["FAMILIES", "LAYOUTS", "Primitive", "Texture", "Material", "SceneOptions", "DECIMALS", "rounded"]

FAMILIES = ("home", "commercial")
LAYOUTS = {"home": ("apartment",), "commercial": ("office", "supermarket", "hospital", "library")}

DECIMALS = 4
"""Decimals kept for every number of a scene (0.1 mm, 1e-4 rad)."""


def rounded(x: float) -> float:
    """``x`` rounded to :data:`DECIMALS` decimals, ``-0.0`` turned into ``0.0``."""
    return round(float(x), DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0


@dataclass(frozen=True)
class Primitive:
    """A static box or cylinder of the scene.

    Attributes:
        kind: ``"box"`` or ``"cylinder"``.
        pos: centre ``(x, y, z)`` in metres.
        size: MuJoCo half-sizes: box ``(hx, hy, hz)`` (stored with ``hx >= hy``), cylinder ``(radius, half_height)``.
        yaw: rotation about world z, radians.
        material: index into :attr:`Scene.materials`.
        role: ``"wall"``, ``"lintel"``, ``"furniture"`` or ``"pillar"``.
    """

    kind: str
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    yaw: float = 0.0
    material: int = 0
    role: str = "furniture"

    def __post_init__(self) -> None:
        size = tuple(rounded(s) for s in self.size)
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
        object.__setattr__(self, "pos", tuple(rounded(p) for p in self.pos))
        object.__setattr__(self, "yaw", rounded(yaw))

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


@dataclass(frozen=True)
class Texture:
    """A MuJoCo builtin 2D texture (``builtin`` in checker, gradient, flat) with optional random marks."""

    builtin: str
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    mark: str = "random"
    random: float = 0.05
    markrgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: int = 64


@dataclass(frozen=True)
class Material:
    """One geom's material: a texture, a tint and the texture repeat over the geom."""

    texture: int
    rgba: tuple[float, float, float, float]
    texrepeat: tuple[float, float]


@dataclass(frozen=True)
class SceneOptions:
    """Options of the scene generators.

    Attributes:
        low_texture: flat, unmarked, pale textures (a hard case for photometric odometry).
        layout: commercial layout (``office``, ``supermarket``, ``hospital``, ``library``); None draws one.
        clutter: scales the number of furniture pieces (1 = default).
    """

    low_texture: bool = False
    layout: str | None = None
    clutter: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (for a sequence's sidecar)."""
        return {"low_texture": self.low_texture, "layout": self.layout, "clutter": self.clutter}
