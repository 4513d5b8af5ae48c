"""Seeded procedural scenes: home (rooms, doors, clutter) and commercial (halls, aisles, desks).

A :class:`Scene` is a list of :class:`Primitive` boxes and cylinders, a floor, a ceiling, a texture
palette and one material per geom. Its MJCF text is a pure function of ``(family, seed, options)``:
the same arguments give byte-identical MJCF (every number is rounded to 0.1 mm / 1e-4 rad before it
is used, so the occupancy grid and the MJCF see the same geometry). This module needs numpy only;
:mod:`logogeo.sim.world` compiles the MJCF with MuJoCo.

The module is the scene's front: the :class:`Scene` type and :func:`make_scene`, with the value types
re-exported from :mod:`logogeo.sim.scene_types`. The generators are :mod:`logogeo.sim.families` (on the
state of :mod:`logogeo.sim.scene_builder`), the MJCF writer is :mod:`logogeo.sim.mjcf`; imports flow from
here down to them, never back.

Families (after the LoGoPlanner data pipeline):

- ``home``: an apartment of 8-13 m by 6-10 m split into rooms (binary space partition) by walls with
  door gaps (0.85-1.05 m) and lintels, furniture (beds, sofas, tables, chairs, wardrobes, shelves,
  round tables, plants, boxes) against walls and free-standing, random sizes and yaws: narrow passages.
- ``commercial``: a hall of 16-28 m by 12-20 m laid out as an office (desk clusters, meeting room),
  a supermarket (shelf aisles with cross aisles, checkouts), a hospital (corridor with wards and beds)
  or a library (bookshelf rows, reading tables); pillars.

Texturing: every surface carries a MuJoCo builtin 2D texture (checker, gradient or flat) with random
marks; each geom has its own material with ``texuniform="false"`` and ``texrepeat`` set from its
face size (boxes are stored with their long horizontal side along the local x axis so that the two
big faces tile evenly). ``low_texture=True`` gives flat, unmarked, pale textures: a hard case for
photometric odometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from logogeo.sim.families import build
from logogeo.sim.grid import OccupancyGrid
from logogeo.sim.mjcf import scene_mjcf
from logogeo.sim.scene_types import FAMILIES, LAYOUTS, Material, Primitive, SceneOptions, Texture

__all__ = [
    "FAMILIES",
    "LAYOUTS",
    "Primitive",
    "Texture",
    "Material",
    "SceneOptions",
    "Scene",
    "make_scene",
]


@dataclass(eq=False)
class Scene:
    """A generated scene: geometry, textures and the MJCF text.

    Attributes:
        family: ``"home"`` or ``"commercial"``.
        seed: the generator seed.
        options: the generator options.
        layout: the drawn layout (``apartment``, ``office``...).
        bounds: ``(xmin, ymin, xmax, ymax)`` of the walled area, metres.
        height: ceiling height, metres.
        primitives: static boxes and cylinders (walls, furniture, pillars).
        textures, materials: the palette; ``materials[-2]`` is the floor's, ``materials[-1]`` the ceiling's.
        lights: ``(pos (3,), dir (3,))`` of directional lights.
    """

    family: str
    seed: int
    options: SceneOptions
    layout: str
    bounds: tuple[float, float, float, float]
    height: float
    primitives: list[Primitive]
    textures: list[Texture]
    materials: list[Material]
    lights: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = field(default_factory=list)

    @cached_property
    def mjcf(self) -> str:
        """The scene's MJCF (environment only; :class:`logogeo.sim.World` adds the robot)."""
        return scene_mjcf(self)

    def grid(self, resolution: float = 0.05, z_band: tuple[float, float] = (0.02, 1.4)) -> OccupancyGrid:
        """The footprint occupancy grid of the primitives reaching into the height band ``z_band``.

        The default band (2 cm to 1.4 m) is the height of the default robot cylinder
        (:class:`logogeo.sim.RobotSpec`); lintels above doors do not block the way.
        """
        key = (resolution, z_band)
        cache = self.__dict__.setdefault("_grids", {})
        if key not in cache:
            xmin, ymin, xmax, ymax = self.bounds
            pad = 0.3
            cache[key] = OccupancyGrid.from_primitives(
                self.primitives, (xmin - pad, ymin - pad, xmax + pad, ymax + pad), resolution, z_band
            )
        return cache[key]

    def describe(self) -> dict[str, Any]:
        """JSON-friendly description: enough to regenerate the scene with :func:`make_scene`."""
        return {
            "family": self.family,
            "seed": self.seed,
            "layout": self.layout,
            "options": self.options.to_dict(),
            "bounds": list(self.bounds),
            "height": self.height,
            "n_geoms": len(self.primitives),
        }


def make_scene(family: str = "home", seed: int = 0, *, low_texture: bool = False, layout: str | None = None,
               clutter: float = 1.0) -> Scene:
    """Generate a scene of a family from a seed (same arguments -> byte-identical :attr:`Scene.mjcf`).

    Args:
        family: ``"home"`` or ``"commercial"``.
        seed: generator seed (any non-negative int).
        low_texture: flat unmarked textures (hard case for photometric odometry).
        layout: commercial layout (``office``, ``supermarket``, ``hospital``, ``library``); None draws one.
        clutter: scales the amount of furniture.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; expected one of {FAMILIES}")
    opts = SceneOptions(low_texture=bool(low_texture), layout=layout, clutter=float(clutter))
    return Scene(family, int(seed), opts, **build(family, seed, opts))
