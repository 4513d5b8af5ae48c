"""The ``astar`` planner's layers, in the spirit of Nav2's costmap_2d and NavFn/Smac: the obstacle layer
(:class:`Costmap`, a persistent log-odds grid with ray-traced clearing), the inflation layer (:func:`inflate`)
and the A* search (:func:`astar`, octile heuristic :func:`octile`).

``config`` arguments are the planner's :class:`planners.astar.AStarConfig` (this module reads its obstacle-layer
and inflation fields; docs/planners.md, "The classical planners").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra

from logogeo.lie.matrix import xytheta_act
from logogeo.sim.lattice import GridLattice, trace_path

__all__ = ["Costmap", "astar", "inflate", "octile"]


# ---------------------------------------------------------------------------------- obstacle layer
class Costmap:
    """The persistent log-odds occupancy of the obstacle layer, ``n x n`` cells centred on the start: cell
    ``[iy, ix]`` covers ``origin + ([ix, iy] + [0, 1)) * resolution`` in the start chassis frame."""

    def __init__(self, config: Any) -> None:
        self.config = c = config
        self.n = int(math.ceil(c.map_size / c.resolution))
        self.origin = np.full(2, -0.5 * self.n * c.resolution)
        self.reset()

    def reset(self) -> None:  # forget everything
        n = self.n
        self.logodds, self.known = np.zeros((n, n), np.float32), np.zeros((n, n), bool)
        self.last_mark = np.full((n, n), -(2**40), np.int64)  # the step each cell was last marked
        self._scratch, self.step = np.zeros(n * n, bool), 0

    def cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer cells ``(..., 2)`` as ``(ix, iy)`` of start-frame points (may be out of the map)."""
        return np.floor((np.asarray(xy, float) - self.origin) / self.config.resolution).astype(np.int64)

    def _flat(self, xy: np.ndarray) -> np.ndarray:
        ij = self.cell(xy)
        ij = ij[((ij >= 0) & (ij < self.n)).all(axis=-1)]
        return ij[:, 1] * self.n + ij[:, 0]

    @property
    def occupied(self) -> np.ndarray:  # (n, n) bool: the obstacle cells
        return self.logodds >= self.config.occupied_logodds

    def update(self, points: np.ndarray, camera: np.ndarray, pose: np.ndarray) -> tuple[int, int]:
        """Fuse one frame: ``points`` ``(M, 3)`` valid depth points and ``camera`` ``(3,)`` in the chassis frame,
        ``pose`` the chassis's planar pose ``(x, y, theta)`` in the start frame. Returns (marked, cleared) cells."""
        c = self.config
        self.step += 1
        z, reach = points[:, 2], np.hypot(*(points[:, :2] - camera[:2]).T)
        marked = np.unique(self._flat(xytheta_act(pose, points[(z > c.z_min) & (z < c.z_max)
                                                               & (reach <= c.mark_range), :2])))
        # clearing: the part of each ray at most clear_height above the floor, short of an obstacle point's cell
        ends = points[((z < c.clear_height) | (camera[2] < c.clear_height)) & (reach <= c.raytrace_range)]
        key = np.floor(ends[:, :2] / c.resolution).astype(np.int64) @ np.array([1, 1 << 20])
        ends = ends[np.unique(key, return_index=True)[1]]  # one ray per endpoint cell
        with np.errstate(divide="ignore", invalid="ignore"):
            s0 = np.where(camera[2] > c.clear_height, (camera[2] - c.clear_height) / (camera[2] - ends[:, 2]), 0.0)
        length = np.maximum(np.hypot(*(ends[:, :2] - camera[:2]).T), 1e-9)
        s1 = np.where((ends[:, 2] > c.z_min) & (ends[:, 2] < c.z_max), 1.0 - c.resolution / length, 1.0)
        ok = np.isfinite(s0) & (s1 > s0)
        ends, s0, s1, length, cleared = ends[ok], s0[ok], s1[ok], length[ok], np.zeros(0, np.int64)
        if len(ends):
            k = np.ceil((s1 - s0) * length / (0.7 * c.resolution)).astype(np.int64) + 1  # samples per ray
            t = np.arange(int(k.max()))[None, :] / np.maximum(k - 1, 1)[:, None]
            s = (s0[:, None] + (s1 - s0)[:, None] * t)[t <= 1.0]
            rays = np.repeat(np.arange(len(ends)), (t <= 1.0).sum(axis=1))
            cleared = self._flat(xytheta_act(pose, camera[:2] + s[:, None] * (ends[rays, :2] - camera[:2])))
        L, K, mask = self.logodds.reshape(-1), self.known.reshape(-1), self._scratch
        mask[cleared] = True
        mask[marked] = False  # marking wins within a frame
        cleared = cleared[mask[cleared]]
        mask[cleared] = False
        L[cleared] -= c.miss_logodds  # (a repeated index is updated once: one update per cell and frame)
        L[marked] += c.hit_logodds
        np.clip(L, c.logodds_min, c.logodds_max, out=L)
        K[cleared] = K[marked] = True
        self.last_mark.reshape(-1)[marked] = self.step
        return len(marked), len(cleared)

    def clear(self, xy: np.ndarray, radius: float, what: str) -> int:
        """Clear the cells whose centres lie within ``radius`` of start-frame ``xy``: ``"stale"`` obstacle cells
        (not marked for ``stale_steps``) and ``"all"`` cells back to unknown; ``"footprint"`` (the cells under the
        robot) to at most free. Returns how many changed."""
        res, r = self.config.resolution, int(math.ceil(radius / self.config.resolution)) + 1
        ix, iy = self.cell(xy)
        gy, gx = np.mgrid[iy - r:iy + r + 1, ix - r:ix + r + 1]
        centre = self.origin[:, None, None] + (np.stack([gx, gy]) + 0.5) * res - np.reshape(xy, (2, 1, 1))
        sel = (np.hypot(*centre) <= radius) & (gx >= 0) & (gx < self.n) & (gy >= 0) & (gy < self.n)
        cy, cx = gy[sel], gx[sel]
        if what == "footprint":
            self.logodds[cy, cx], self.known[cy, cx] = np.minimum(self.logodds[cy, cx], 0.0), True
            return len(cy)
        stale = (self.logodds[cy, cx] > 0) & (self.step - self.last_mark[cy, cx] >= self.config.stale_steps)
        hit = stale if what == "stale" else self.known[cy, cx]
        self.logodds[cy[hit], cx[hit]], self.known[cy[hit], cx[hit]] = 0.0, what == "stale"
        return int(hit.sum())


# ---------------------------------------------------------------------------------- inflation layer
def inflate(occupied: np.ndarray, known: np.ndarray, config: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inflation layer of an obstacle window: ``(passable, factor, distance)``: metres from each cell centre to
    the nearest obstacle cell centre (inf: none); passable beyond ``robot_radius + safety_margin`` (inscribed);
    factor ``1 + cost_weight * exp(-cost_scaling * (distance - inscribed))`` within ``inflation_radius``, else 1,
    times ``unknown_cost`` where not ``known``."""
    c = config
    d = ndimage.distance_transform_edt(~occupied) * c.resolution if occupied.any() else np.full(occupied.shape, np.inf)
    inscribed = c.robot_radius + c.safety_margin
    with np.errstate(over="ignore", invalid="ignore"):
        bump = c.cost_weight * np.exp(-c.cost_scaling * np.maximum(d - inscribed, 0.0))
    factor = 1.0 + np.where(d <= c.inflation_radius, bump, 0.0)
    return d > inscribed + 1e-9, np.where(known, factor, factor * c.unknown_cost), d


# ---------------------------------------------------------------------------------- A*
def octile(shape: tuple[int, int], goal: int, resolution: float) -> np.ndarray:
    """Octile distance (metres) of every cell of an ``(ny, nx)`` grid to cell ``goal`` (flat index)."""
    gy, gx = divmod(int(goal), shape[1])
    dy, dx = np.abs(np.arange(shape[0]) - gy)[:, None], np.abs(np.arange(shape[1]) - gx)[None, :]
    return (resolution * (np.maximum(dx, dy) + (math.sqrt(2.0) - 1.0) * np.minimum(dx, dy))).reshape(-1)


def astar(lattice: GridLattice, passable: np.ndarray, factor: np.ndarray, start: int, goal: int,
          bound: float | None = None) -> tuple[np.ndarray | None, float, int]:
    """A* from cell ``start`` to cell ``goal`` (flat ``iy * nx + ix``) on the lattice's 8-connected grid (no
    corner cutting, cost ``length * factor[entered cell]``) with the octile heuristic times ``min(factor)``
    (admissible and consistent: a shortest path). A* with a consistent ``h`` settles the nodes Dijkstra settles
    on the reduced costs ``w(u, v) - h(u) + h(v) >= 0``, in the same order (a node's reduced distance is its
    ``f = g + h`` minus ``h(start)``), so this runs scipy's C Dijkstra on them with its ``limit`` as the f-bound:
    the slack ``f - h(start)`` starts at ``1.05 (bound - h(start)) + 0.1 m`` (``bound``: a path cost estimate,
    e.g. the previous path's) or ``0.1 m + h(start) / 20`` and grows 4x per round (4 rounds, then unbounded).
    Returns ``(cells from start to goal or None, path cost in metres, cells settled over all rounds)``."""
    f, p = np.asarray(factor, np.float64).reshape(-1), np.asarray(passable, bool).reshape(-1)
    if not (p[start] and p[goal]):
        return None, math.inf, 0
    h = octile(lattice.shape, goal, lattice.resolution) * float(f[p].min())
    G = lattice.graph(p, f)
    w = G.data
    G.data = np.maximum(w - h[lattice.src] + h[lattice.dst], 1e-9 * lattice.resolution)  # inf stays inf
    settled, slack = 0, 0.1 + 0.05 * float(h[start])
    if bound is not None and math.isfinite(bound):
        slack = max(bound - float(h[start]), 0.0) * 1.05 + 0.1
    for limit in (slack, 4 * slack, 16 * slack, 64 * slack, np.inf):
        D, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True, limit=limit)
        settled += int(np.isfinite(D).sum())
        if np.isfinite(D[goal]):
            nodes = trace_path(pred, start, goal)
            iy, ix = np.divmod(nodes, lattice.shape[1])
            step = lattice.resolution * np.hypot(np.diff(ix), np.diff(iy))
            return nodes, float((step * f[nodes[1:]]).sum()), settled
    return None, math.inf, settled
