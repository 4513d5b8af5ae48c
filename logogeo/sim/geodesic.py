"""Any-angle shortest paths for the navigation benchmark's SPL, and its success region.

**Success region** (:func:`goal_visible`, :class:`SuccessRegion`): the points within ``radius`` of
the goal from which the straight segment to the goal crosses no occupied cell of the *true*,
uninflated footprint grid (``Scene.grid``, the primitives in the robot's height band). Uninflated
because the rule asks "is the goal in plain sight, not behind a wall", not "could the robot drive
there in a straight line": the robot's own position is always collision-free (the world refuses a
colliding move), and an inflated test would reject positions next to a door jamb from which the goal
is in sight one turn away. A goal behind a thin wall is not in sight from the wrong side.

**Shortest path** (:func:`shortest_to_region`): the length of the shortest collision-free path of the
robot's centre from the start into the success region, any angle. The free space is that of the
world's collision check (:meth:`logogeo.sim.World.collides`: the robot cylinder of radius
``RobotSpec.radius`` = 0.25 m against the primitives' footprints, no margin), built on a fine grid
(``h`` = 2.5 cm) from the exact distance of each cell centre to the footprints (:class:`FreeSpace`).
It is a *relaxation*: a cell is free when it may contain a collision-free centre (distance of its
centre >= radius - h/sqrt(2)), so the free squares' union contains the true free space, and the
shortest path in that union is a lower bound of the true one, short of it by O(h) at each corner it
wraps. The shortest path in a union of squares is polygonal with bends at convex obstacle corners
(grid vertices with exactly one blocked cell of four), so A* on the visibility graph of those corners
(edges found lazily, pruned to lines tangent at both ends, line of sight by sphere tracing on the
blocked cells' distance field) from the start, with a terminal edge from each corner to its nearest
visible point of the success region (sampled: the disc's circle every h, the region's inner edge at
cell centres), is exact on it up to the sampling (below h/2). ``tests/test_nav_metrics.py`` checks
it against analytic lengths and that no feasible path is shorter (tolerance: the benchmark grid's
resolution / 2 = 2.5 cm).

numpy and scipy only (no MuJoCo).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from logogeo.sim.grid import OccupancyGrid

__all__ = ["FreeSpace", "SuccessRegion", "goal_visible", "segments_free", "footprint_distance",
           "shortest_to_region", "scene_free_space", "sight_grid"]

_EPS = 1e-7


def segments_free(grid: OccupancyGrid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether each straight segment ``a[i] -> b[i]`` (``(n, 2)`` or ``(2,)``, world xy) crosses free cells of
    ``grid`` only (sampled every ``resolution / 4``, both ends included)."""
    a, b = np.atleast_2d(np.asarray(a, float)), np.atleast_2d(np.asarray(b, float))
    a, b = np.broadcast_arrays(a, b)
    L = np.linalg.norm(b - a, axis=-1)
    m = max(int(np.ceil(L.max(initial=0.0) / (0.25 * grid.resolution))), 1)
    t = np.linspace(0.0, 1.0, m + 1)
    P = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    return grid.is_free(P).all(axis=1)


def goal_visible(sight: OccupancyGrid, xy: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Line of sight from points ``xy (..., 2)`` to ``goal (2,)`` in the uninflated footprint grid ``sight``."""
    xy = np.asarray(xy, float)
    flat = xy.reshape(-1, 2)
    return segments_free(sight, flat, np.asarray(goal, float)[None, :2]).reshape(xy.shape[:-1])


def sight_grid(scene: Any, robot: Any = None) -> OccupancyGrid:
    """The true (uninflated) footprint grid of a scene in the robot's height band, 5 cm (cached by the scene)."""
    from logogeo.sim.config import RobotSpec

    robot = robot if robot is not None else RobotSpec()
    return scene.grid(0.05, (0.02, robot.height))


# ============================================================================ free space
def footprint_distance(prims: Iterable[Any], xs: np.ndarray, ys: np.ndarray, z_band: tuple[float, float],
                       reach: float) -> np.ndarray:
    """Exact distance ``(len(ys), len(xs))`` from points ``(xs[j], ys[i])`` to the footprints of the primitives
    reaching into ``z_band`` (boxes: oriented rectangles, cylinders: discs), capped at ``reach``."""
    D = np.full((len(ys), len(xs)), float(reach))
    h = xs[1] - xs[0] if len(xs) > 1 else 1.0
    for p in prims:
        z0, z1 = p.pos[2] - p.size[-1], p.pos[2] + p.size[-1]
        if z1 < z_band[0] or z0 > z_band[1]:
            continue
        rr = p.footprint_radius() + reach + h
        i0, i1 = np.searchsorted(xs, p.pos[0] - rr), np.searchsorted(xs, p.pos[0] + rr)
        j0, j1 = np.searchsorted(ys, p.pos[1] - rr), np.searchsorted(ys, p.pos[1] + rr)
        if i0 >= i1 or j0 >= j1:
            continue
        dx, dy = xs[None, i0:i1] - p.pos[0], ys[j0:j1, None] - p.pos[1]
        if p.kind == "cylinder":
            d = np.maximum(np.hypot(dx, dy) - p.size[0], 0.0)
        else:
            c, s = math.cos(p.yaw), math.sin(p.yaw)
            u = np.maximum(np.abs(c * dx + s * dy) - p.size[0], 0.0)
            v = np.maximum(np.abs(-s * dx + c * dy) - p.size[1], 0.0)
            d = np.hypot(u, v)
        np.minimum(D[j0:j1, i0:i1], d, out=D[j0:j1, i0:i1])
    return D


@dataclass(eq=False)
class FreeSpace:
    """The relaxed free space of the robot's centre on a fine grid (see the module docstring).

    Attributes:
        free: ``(ny, nx)`` bool, cells that may contain a collision-free centre (outside: blocked).
        origin: world ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
        h: cell size, metres.
        radius: the robot radius the free space is for, metres.
    """

    free: np.ndarray
    origin: np.ndarray
    h: float
    radius: float

    @classmethod
    def from_distance(cls, dist: np.ndarray, origin: np.ndarray, h: float, radius: float) -> FreeSpace:
        """From an upper bound ``dist (ny, nx)`` of each cell centre's distance to the obstacles: a cell is free
        when ``dist >= radius - h / sqrt(2)`` (it may hold a point at ``radius`` or more)."""
        return cls(np.asarray(dist) >= radius - h * math.sqrt(0.5) - 1e-12, np.asarray(origin, float), float(h),
                   float(radius))

    @classmethod
    def from_grid(cls, footprint: OccupancyGrid, radius: float, upsample: int = 2) -> FreeSpace:
        """From an uninflated footprint grid (its occupied squares are the obstacles), ``upsample`` times finer."""
        occ = np.repeat(np.repeat(footprint.occupied, upsample, axis=0), upsample, axis=1)
        h = footprint.resolution / upsample
        d = ndimage.distance_transform_edt(np.pad(~occ, 1, constant_values=False))[1:-1, 1:-1] * h
        return cls.from_distance(d, footprint.origin, h, radius)

    def __post_init__(self) -> None:
        self.free = np.ascontiguousarray(self.free, dtype=bool)
        self.free[0, :] = self.free[-1, :] = self.free[:, 0] = self.free[:, -1] = False  # the outside is blocked
        h = self.h
        d = ndimage.distance_transform_edt(np.pad(self.free, 1, constant_values=False))[1:-1, 1:-1] * h
        self.clear = np.maximum(d - h * math.sqrt(2.0), 0.0)  # lower bound of a point's distance to blocked squares
        ny, nx = self.free.shape
        b = ~self.free
        # grid vertex (i, j) at origin + (i, j) * h is surrounded by cells (j-1..j, i-1..i); interior vertices only
        q = np.stack([b[:-1, :-1], b[:-1, 1:], b[1:, :-1], b[1:, 1:]])  # (4, ny-1, nx-1): SW, SE, NW, NE
        one = q.sum(axis=0) == 1
        jj, ii = np.nonzero(one)
        k = np.argmax(q[:, jj, ii], axis=0)
        self.corner_quadrant = np.stack([np.where(k % 2 == 1, 1.0, -1.0), np.where(k >= 2, 1.0, -1.0)], axis=-1)
        self.corners = self.origin + np.stack([ii + 1, jj + 1], axis=-1) * h

    def _flat(self, P: np.ndarray) -> np.ndarray:
        """Flat cell indices of points ``(n, 2)`` (clamped into the grid, whose border cells are blocked)."""
        f = (P - self.origin) / self.h
        ny, nx = self.free.shape
        ix = np.clip(np.floor(f[:, 0]), 0, nx - 1).astype(np.int64)
        iy = np.clip(np.floor(f[:, 1]), 0, ny - 1).astype(np.int64)
        return iy * nx + ix

    def contains(self, P: np.ndarray) -> np.ndarray:
        """Whether points ``(..., 2)`` lie in the closed union of the free squares."""
        P = np.asarray(P, float)
        flat = P.reshape(-1, 2)
        out = self.free.ravel()[self._flat(flat)]
        miss = np.flatnonzero(~out)
        if len(miss):  # on a cell's edge or corner: a free neighbour holds it too
            Q = flat[miss]
            for e in ((_EPS, _EPS), (_EPS, -_EPS), (-_EPS, _EPS), (-_EPS, -_EPS)):
                out[miss] |= self.free.ravel()[self._flat(Q + np.array(e))]
        return out.reshape(P.shape[:-1])

    def visible(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Whether the segments ``A[i] -> B[i]`` (``(n, 2)``) lie in the free union: sphere tracing on :attr:`clear`,
        checked every ``h / 4`` where the clearance is smaller (a corner clipped by less is missed: shorter)."""
        A, B = np.broadcast_arrays(np.atleast_2d(np.asarray(A, float)), np.atleast_2d(np.asarray(B, float)))
        d = B - A
        L = np.linalg.norm(d, axis=-1)
        u = d / np.maximum(L, 1e-12)[:, None]
        ok = self.contains(B)
        t = np.zeros(len(A))
        step = 0.25 * self.h
        clear = self.clear.ravel()
        idx = np.flatnonzero(ok & (L > 0))
        while len(idx):
            P = A[idx] + t[idx, None] * u[idx]
            c = clear[self._flat(P)]
            near = np.flatnonzero(c <= step)
            if len(near):
                bad = near[~self.contains(P[near])]
                if len(bad):
                    ok[idx[bad]] = False
                    c[bad] = np.inf
            t[idx] += np.maximum(c, step)
            idx = idx[t[idx] < L[idx]]
        return ok


def scene_free_space(scene: Any, robot: Any = None, h: float = 0.025) -> FreeSpace:
    """The relaxed free space of a scene for the robot's radius (exact footprint distances), cached by the scene."""
    from logogeo.sim.config import RobotSpec

    robot = robot if robot is not None else RobotSpec()
    key = (float(robot.radius), float(robot.height), float(h))
    cache = scene.__dict__.setdefault("_free_spaces", {})
    if key not in cache:
        xmin, ymin, xmax, ymax = scene.bounds
        pad = 0.3
        nx, ny = int(math.ceil((xmax - xmin + 2 * pad) / h)), int(math.ceil((ymax - ymin + 2 * pad) / h))
        origin = np.array([xmin - pad, ymin - pad])
        xs, ys = origin[0] + (np.arange(nx) + 0.5) * h, origin[1] + (np.arange(ny) + 0.5) * h
        D = footprint_distance(scene.primitives, xs, ys, (0.02, robot.height), robot.radius + 2 * h)
        cache[key] = FreeSpace.from_distance(D, origin, h, robot.radius)
    return cache[key]


# ============================================================================ success region
@dataclass(eq=False)
class SuccessRegion:
    """The success region of a goal (within ``radius``, in sight in ``sight``) and its boundary samples.

    Attributes:
        goal: ``(2,)`` world xy.
        radius: success radius, metres.
        boundary: ``(m, 2)`` points of the region's boundary reachable by the robot (in ``free``): the circle
            every ``free.h`` and the region's inner edge (shadows of walls) at fine cell centres.
    """

    goal: np.ndarray
    radius: float
    boundary: np.ndarray
    sight: OccupancyGrid

    def contains(self, xy: np.ndarray) -> bool:
        """The success rule at a point: within the radius of the goal and the goal in sight."""
        xy = np.asarray(xy, float)[:2]
        return math.hypot(*(xy - self.goal)) <= self.radius and bool(goal_visible(self.sight, xy, self.goal))

    @classmethod
    def build(cls, goal: np.ndarray, radius: float, sight: OccupancyGrid, free: FreeSpace) -> SuccessRegion:
        g = np.asarray(goal, float)[:2]
        h = free.h
        n = max(int(math.ceil(2 * math.pi * radius / h)), 8)
        a = np.arange(n) * 2 * math.pi / n
        circle = g + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
        k = int(math.ceil(radius / h)) + 1
        off = (np.arange(-k, k + 1) + 0.5) * h
        X, Y = np.meshgrid(g[0] + off, g[1] + off)
        P = np.stack([X, Y], axis=-1)
        inside = np.hypot(X - g[0], Y - g[1]) <= radius
        inner = np.zeros_like(inside)
        inner[inside] = goal_visible(sight, P[inside], g)
        edge = inner & ~ndimage.binary_erosion(inner, border_value=0)  # cells of the region next to one outside it
        pts = np.concatenate([circle, P[edge & (np.hypot(X - g[0], Y - g[1]) < radius - h)]])
        keep = goal_visible(sight, pts, g) & free.contains(pts)
        return cls(g, float(radius), pts[keep], sight)


def _nearest_visible(free: FreeSpace, v: np.ndarray, pts: np.ndarray, limit: float) -> tuple[float, int]:
    """Distance from ``v`` to the nearest point of ``pts`` in sight within the free union (inf, -1 if none)."""
    d = np.hypot(*(pts - v).T)
    order = np.argsort(d)
    order = order[d[order] < limit]
    if not len(order):
        return math.inf, -1
    vis = free.visible(np.broadcast_to(v, (len(order), 2)), pts[order])
    if not vis.any():
        return math.inf, -1
    j = order[int(np.argmax(vis))]
    return float(d[j]), int(j)


def shortest_to_region(free: FreeSpace, start: np.ndarray, region: SuccessRegion,
                       return_path: bool = False) -> float | tuple[float, np.ndarray]:
    """Length (metres) of the shortest any-angle path in ``free`` from ``start`` into ``region`` (inf when
    unreachable); with ``return_path`` also its vertices ``(k, 2)`` (see the module docstring)."""
    s = np.asarray(start, float)[:2]
    g, R = region.goal, region.radius
    if region.contains(s):
        return (0.0, s[None].copy()) if return_path else 0.0
    V = np.concatenate([s[None], free.corners])
    Q = np.concatenate([np.zeros((1, 2)), free.corner_quadrant])
    hv = np.maximum(np.hypot(*(V - g).T) - R, 0.0)
    gcost = np.full(len(V), math.inf)
    gcost[0] = 0.0
    parent = np.full(len(V), -1)
    closed = np.zeros(len(V), dtype=bool)
    heap: list[tuple[float, int, int]] = [(float(hv[0]), 0, 0)]  # (f, kind 0 = node / 1 = terminal, node)
    best, best_end, best_node = math.inf, None, -1
    while heap:
        f, kind, i = heapq.heappop(heap)
        if f >= best:
            break
        if kind == 1:  # a terminal candidate: its exact cost
            dt, j = _nearest_visible(free, V[i], region.boundary, best - gcost[i])
            if gcost[i] + dt < best:
                best, best_end, best_node = gcost[i] + dt, region.boundary[j], i
            continue
        if closed[i]:
            continue
        closed[i] = True
        heapq.heappush(heap, (float(gcost[i] + hv[i]), 1, i))
        d = V - V[i]
        dist = np.hypot(d[:, 0], d[:, 1])
        new = gcost[i] + dist
        cand = ~closed & (new < gcost) & (new + hv < best)
        cand &= (Q[:, 0] * d[:, 0]) * (Q[:, 1] * d[:, 1]) <= 1e-12  # tangent at the far corner
        if i > 0:
            cand &= (Q[i, 0] * d[:, 0]) * (Q[i, 1] * d[:, 1]) <= 1e-12  # and at this one
        idx = np.flatnonzero(cand)
        if not len(idx):
            continue
        vis = free.visible(np.broadcast_to(V[i], (len(idx), 2)), V[idx])
        for j in idx[vis]:
            gcost[j] = new[j]
            parent[j] = i
            heapq.heappush(heap, (float(new[j] + hv[j]), 0, int(j)))
    if not return_path:
        return best
    if best_end is None:
        return best, np.zeros((0, 2))
    chain = [best_node]
    while parent[chain[-1]] >= 0:
        chain.append(int(parent[chain[-1]]))
    return best, np.concatenate([V[chain[::-1]], np.asarray(best_end)[None]])
