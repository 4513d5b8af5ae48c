"""Occupancy grids rasterised from the footprints of a scene's primitives.

Cells are square (``resolution`` metres, 5 cm by default) and indexed ``occupied[iy, ix]``: row ``iy``
runs along world y, column ``ix`` along world x, and cell ``(0, 0)`` has its lower-left corner at
``origin``. Cell centres are at ``origin + (i + 0.5) * resolution``. Everything outside the grid
counts as occupied.

This module needs numpy and scipy only (no MuJoCo): the footprints come from the same primitive list
(:class:`logogeo.sim.scene.Primitive`) that the MJCF is written from, so grid and world agree.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.sim.scene_types import Primitive

__all__ = ["OccupancyGrid", "footprint_mask"]


def footprint_mask(
    prim: Primitive, xs: np.ndarray, ys: np.ndarray, pad: float = 0.0
) -> np.ndarray:
    """Boolean mask ``(len(ys), len(xs))`` of the points ``(xs[j], ys[i])`` inside ``prim``'s footprint.

    The footprint is the primitive's projection on the ground plane (an oriented rectangle for a box,
    a disc for a cylinder), grown by ``pad`` metres on every side.
    """
    dx = xs[None, :] - prim.pos[0]
    dy = ys[:, None] - prim.pos[1]
    if prim.kind == "cylinder":
        r = prim.size[0] + pad
        return dx * dx + dy * dy <= r * r
    c, s = np.cos(prim.yaw), np.sin(prim.yaw)
    u = c * dx + s * dy  # coordinates in the box frame
    v = -s * dx + c * dy
    return (np.abs(u) <= prim.size[0] + pad) & (np.abs(v) <= prim.size[1] + pad)


@dataclass(eq=False)
class OccupancyGrid:
    """A 2D occupancy grid on the ground plane.

    Attributes:
        occupied: ``(ny, nx)`` bool, ``occupied[iy, ix]``.
        origin: world ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
        resolution: cell size in metres.
        inflation: radius (metres) the grid was inflated by (0 for a raw footprint grid).
    """

    occupied: np.ndarray
    origin: np.ndarray
    resolution: float = 0.05
    inflation: float = 0.0
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.occupied = np.ascontiguousarray(self.occupied, dtype=bool)
        self.origin = np.asarray(self.origin, dtype=np.float64).reshape(2)

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_primitives(
        cls,
        prims: Iterable[Primitive],
        bounds: tuple[float, float, float, float],
        resolution: float = 0.05,
        z_band: tuple[float, float] = (0.02, 1.4),
    ) -> OccupancyGrid:
        """Rasterise the footprints of the primitives that reach into the height band ``z_band``.

        A cell is marked when its centre lies within half a cell diagonal of a footprint, so every
        cell that a footprint touches is occupied (a conservative raster).

        Args:
            prims: the scene's primitives (floor and ceiling are not among them).
            bounds: ``(xmin, ymin, xmax, ymax)`` of the grid in metres.
            resolution: cell size in metres.
            z_band: ``(zmin, zmax)``: only primitives whose vertical extent overlaps it count.
        """
        xmin, ymin, xmax, ymax = bounds
        nx = int(np.ceil((xmax - xmin) / resolution - 1e-9))
        ny = int(np.ceil((ymax - ymin) / resolution - 1e-9))
        occ = np.zeros((ny, nx), dtype=bool)
        xs = xmin + (np.arange(nx) + 0.5) * resolution
        ys = ymin + (np.arange(ny) + 0.5) * resolution
        pad = resolution * np.sqrt(0.5)
        for p in prims:
            z0, z1 = p.pos[2] - p.size[-1], p.pos[2] + p.size[-1]
            if z1 < z_band[0] or z0 > z_band[1]:
                continue
            rx, ry = p.footprint_radius() + pad, p.footprint_radius() + pad
            i0 = max(int((p.pos[0] - rx - xmin) / resolution), 0)
            i1 = min(int((p.pos[0] + rx - xmin) / resolution) + 2, nx)
            j0 = max(int((p.pos[1] - ry - ymin) / resolution), 0)
            j1 = min(int((p.pos[1] + ry - ymin) / resolution) + 2, ny)
            if i0 >= i1 or j0 >= j1:
                continue
            occ[j0:j1, i0:i1] |= footprint_mask(p, xs[i0:i1], ys[j0:j1], pad)
        return cls(occ, np.array([xmin, ymin]), resolution)

    # ----------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def free(self) -> np.ndarray:
        """``~occupied``."""
        return ~self.occupied

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` (matplotlib's ``imshow`` order)."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution)

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer cell indices ``(..., 2)`` as ``(ix, iy)`` of world points ``(..., 2)`` (may be out of range)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.floor((xy - self.origin) / self.resolution).astype(np.int64)

    def cell_to_world(self, ij: np.ndarray) -> np.ndarray:
        """World ``(x, y)`` of the centres of cells ``(..., 2)`` given as ``(ix, iy)``."""
        return self.origin + (np.asarray(ij, dtype=np.float64) + 0.5) * self.resolution

    def in_bounds(self, ij: np.ndarray) -> np.ndarray:
        """Whether cells ``(..., 2)`` ``(ix, iy)`` lie inside the grid."""
        ij = np.asarray(ij)
        ny, nx = self.shape
        return (ij[..., 0] >= 0) & (ij[..., 0] < nx) & (ij[..., 1] >= 0) & (ij[..., 1] < ny)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """Whether the cells under world points ``(..., 2)`` are free (out of the grid: not free)."""
        ij = self.world_to_cell(xy)
        ok = self.in_bounds(ij)
        out = np.zeros(ij.shape[:-1], dtype=bool)
        out[ok] = ~self.occupied[ij[..., 1][ok], ij[..., 0][ok]]
        return out

    def segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight segment from ``a`` to ``b`` (world xy) crosses free cells only."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(int(np.ceil(np.linalg.norm(b - a) / (0.5 * self.resolution))), 1)
        t = np.linspace(0.0, 1.0, n + 1)[:, None]
        return bool(self.is_free(a + t * (b - a)).all())

    @cached_property
    def clearance(self) -> np.ndarray:
        """``(ny, nx)`` distance in metres from each cell centre to the nearest occupied cell centre (0 on occupied)."""
        padded = np.pad(self.free, 1, constant_values=False)
        d = ndimage.distance_transform_edt(padded) * self.resolution
        return d[1:-1, 1:-1]

    def clearance_at(self, xy: np.ndarray) -> np.ndarray:
        """Clearance (metres) at world points ``(..., 2)``; 0 outside the grid."""
        ij = self.world_to_cell(xy)
        ok = self.in_bounds(ij)
        out = np.zeros(ij.shape[:-1])
        out[ok] = self.clearance[ij[..., 1][ok], ij[..., 0][ok]]
        return out

    def inflate(self, radius: float) -> OccupancyGrid:
        """A new grid where every cell whose centre lies within ``radius`` of an occupied cell centre is occupied.

        Inflating a footprint grid by the robot radius (plus a margin of about a cell diagonal, since the
        raster is only exact to a cell) turns the robot into a point: a free cell of the inflated grid is
        a collision-free position of the robot's centre.
        """
        occ = self.clearance <= radius + 1e-9
        return OccupancyGrid(occ, self.origin.copy(), self.resolution, self.inflation + radius)

    def components(self) -> tuple[np.ndarray, int]:
        """8-connected components of the free space: ``(labels (ny, nx) int, count)``; 0 on occupied cells."""
        labels, n = ndimage.label(self.free, structure=np.ones((3, 3), dtype=int))
        return labels, int(n)

    # ----------------------------------------------------------------- plotting
    def plot(
        self,
        ax: Any = None,
        *,
        inflated: OccupancyGrid | None = None,
        paths: Iterable[np.ndarray] = (),
        poses: np.ndarray | None = None,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        title: str | None = None,
        path_png: str | None = None,
    ) -> Any:
        """Draw the grid (occupied dark, inflated band grey) with optional paths, poses, start and goal.

        Args:
            ax: a matplotlib axes; a new figure is made when None.
            inflated: an inflated grid to shade in grey under this one.
            paths: polylines ``(N, 2)`` in world metres.
            poses: ``(K, 3)`` chassis poses (x, y, theta) drawn as small arrows.
            start, goal: world ``(x, y)`` (start may be ``(x, y, theta)``).
            title: axes title.
            path_png: when given, the figure is saved there (PNG) and closed.

        Returns:
            The axes.
        """
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        fig = None
        if ax is None:
            ny, nx = self.shape
            w = 6.0
            fig, ax = plt.subplots(figsize=(w, max(2.5, w * ny / max(nx, 1)) + 0.4), dpi=120)
        img = np.ones(self.shape + (3,))
        if inflated is not None:
            img[inflated.occupied] = 0.78
        img[self.occupied] = 0.15
        ax.imshow(img, origin="lower", extent=self.extent, interpolation="nearest")
        for k, p in enumerate(paths):
            p = np.asarray(p)
            ax.plot(p[:, 0], p[:, 1], "-", lw=1.6, color=("tab:blue", "tab:orange", "tab:green")[k % 3])
        if poses is not None and len(poses):
            step = max(len(poses) // 20, 1)
            q = np.asarray(poses)[::step]
            ax.quiver(q[:, 0], q[:, 1], np.cos(q[:, 2]), np.sin(q[:, 2]), color="tab:red", angles="xy",
                      scale_units="xy", scale=2.5, width=0.003, headwidth=4, zorder=3)
        if start is not None:
            ax.plot(start[0], start[1], "o", color="tab:green", ms=8, zorder=4, label="start")
        if goal is not None:
            ax.plot(goal[0], goal[1], "*", color="tab:red", ms=12, zorder=4, label="goal")
        if start is not None or goal is not None:
            ax.legend(loc="upper right", fontsize=7)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_aspect("equal")
        if title:
            import textwrap

            ax.set_title("\n".join(textwrap.wrap(title, 70)), fontsize=8)
        if path_png is not None:
            f = fig or ax.figure
            f.tight_layout()
            f.savefig(path_png)
            plt.close(f)
        return ax
