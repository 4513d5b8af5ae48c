"""Expert paths on an occupancy grid: shortest path, greedy shortcut, cubic spline, time parameterisation.

The pipeline mirrors the LoGoPlanner data generation:

1. :func:`shortest_path`: Dijkstra (``scipy.sparse.csgraph``) on the 8-connected free cells of an
   *inflated* grid (the robot is a point there). Edge costs are lengths, raised near obstacles (by a
   clearance penalty) so that the path keeps to the middle of narrow passages. Diagonal moves need both
   orthogonal neighbours free (no corner cutting).
2. :func:`shortcut`: greedy shortcut; a segment may replace a stretch of the path when it crosses
   free cells only and keeps at least the clearance the stretch had (up to ``comfort`` metres).
3. :func:`smooth`: cubic spline (chord-length parameter) through the shortcut vertices, densified;
   checked against the inflated grid, denser knots (down to the polyline itself) where it is not free.
4. :func:`time_parameterize`: speeds under ``v_max``, the turning limit ``min(w_max, turn_per_frame *
   rate)`` and ``a_max`` (forward/backward passes), then chassis poses sampled at the frame rate; sharp
   corners and cusps become turns on the spot.

Everything here is numpy/scipy (no MuJoCo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicSpline
from scipy.sparse.csgraph import dijkstra

from logogeo.lie.matrix import wrap_angle, xytheta_act_inverse, xytheta_integrate
from logogeo.sim.config import Limits
from logogeo.sim.grid import OccupancyGrid
from logogeo.sim.lattice import GridLattice, clearance_factor, trace_path

__all__ = [
    "PlannedPath",
    "TimedPath",
    "grid_graph",
    "geodesic_from",
    "shortest_path",
    "shortcut",
    "smooth",
    "plan_path",
    "time_parameterize",
    "unicycle",
]

@dataclass
class PlannedPath:
    """A planned path in world metres.

    Attributes:
        grid_path: ``(N, 2)`` cell centres of the shortest grid path.
        waypoints: ``(K, 2)`` vertices after the greedy shortcut.
        xy: ``(M, 2)`` the smoothed path, about every ``ds`` metres.
        geodesic: length of the grid path, metres.
    """

    grid_path: np.ndarray
    waypoints: np.ndarray
    xy: np.ndarray
    geodesic: float

    @property
    def length(self) -> float:
        """Length of the smoothed path, metres."""
        return float(np.linalg.norm(np.diff(self.xy, axis=0), axis=1).sum())


@dataclass
class TimedPath:
    """Chassis poses at the frame rate along a path.

    Attributes:
        t: ``(K,)`` timestamps from 0, seconds.
        poses: ``(K, 3)`` chassis poses ``(x, y, theta)`` in the world.
        v, w: ``(K-1,)`` forward speed and turning rate of each step, m/s and rad/s.
    """

    t: np.ndarray
    poses: np.ndarray
    v: np.ndarray
    w: np.ndarray


def unicycle(pose: np.ndarray, v: float, w: float, dt: float) -> np.ndarray:
    """Exact unicycle integration of ``(v, w)`` over ``dt`` from ``(x, y, theta)``: the SE(2) exponential
    step :func:`logogeo.lie.matrix.xytheta_integrate`."""
    return xytheta_integrate(pose, v, w, dt)


# ============================================================================ graph search
def grid_graph(grid: OccupancyGrid, *, clearance_pref: float = 0.5, clearance_weight: float = 3.0) -> sparse.csr_matrix:
    """The directed 8-connected graph of ``grid``'s free cells (node ``iy * nx + ix``), cached on the grid.

    Edge cost: length times ``1 + clearance_weight * p^2`` with ``p = max(0, 1 - c / clearance_pref)``
    and ``c`` the clearance (metres) of the cell entered; ``clearance_weight=0`` gives plain lengths
    (:class:`logogeo.sim.lattice.GridLattice` and :func:`~logogeo.sim.lattice.clearance_factor`).
    """
    key = f"graph_{clearance_pref}_{clearance_weight}"
    if key in grid._cache:
        return grid._cache[key]
    if "lattice" not in grid._cache:
        grid._cache["lattice"] = GridLattice(grid.shape, grid.resolution)
    if clearance_weight > 0:
        factor = clearance_factor(grid.clearance, clearance_pref, clearance_weight)
    else:
        factor = np.ones(grid.shape)
    G = grid._cache["lattice"].pruned(grid.free, factor)
    grid._cache[key] = G
    return G


def _node(grid: OccupancyGrid, xy: np.ndarray) -> int:
    ij = grid.world_to_cell(np.asarray(xy, float)[:2])
    if not grid.in_bounds(ij):
        raise ValueError(f"point {xy} lies outside the grid")
    return int(ij[1] * grid.shape[1] + ij[0])


def geodesic_from(grid: OccupancyGrid, start_xy: np.ndarray) -> np.ndarray:
    """Geodesic (8-connected grid path) distance in metres from ``start_xy`` to every cell, ``(ny, nx)``; inf where
    unreachable."""
    G = grid_graph(grid, clearance_weight=0.0)
    d = dijkstra(G, directed=True, indices=_node(grid, start_xy))
    return d.reshape(grid.shape)


def shortest_path(grid: OccupancyGrid, start_xy: np.ndarray, goal_xy: np.ndarray,
                  clearance_weight: float = 3.0) -> np.ndarray | None:
    """Cell centres ``(N, 2)`` of the cheapest 8-connected path from the start cell to the goal cell, or None."""
    s, g = _node(grid, start_xy), _node(grid, goal_xy)
    if grid.occupied.flat[s] or grid.occupied.flat[g]:
        return None
    G = grid_graph(grid, clearance_weight=clearance_weight)
    e = float(np.linalg.norm(np.asarray(goal_xy, float)[:2] - np.asarray(start_xy, float)[:2]))
    for limit in (2.0 * e + 1.0, 4.0 * e + 2.0, np.inf):  # Dijkstra stops at the cost limit: grow it
        _, pred = dijkstra(G, directed=True, indices=s, return_predecessors=True, limit=limit)
        if g == s or pred[g] >= 0:
            break
    else:
        return None
    nodes = trace_path(pred, s, g)
    nx = grid.shape[1]
    return grid.cell_to_world(np.stack([nodes % nx, nodes // nx], axis=-1))


# ============================================================================ shortcut and spline
def _samples(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    n = max(int(math.ceil(np.linalg.norm(b - a) / step)), 1)
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    return a + t * (b - a)


def shortcut(grid: OccupancyGrid, path: np.ndarray, comfort: float = 0.15) -> np.ndarray:
    """Greedy shortcut of a grid path ``(N, 2)``: the vertices ``(K, 2)`` of a shorter polyline.

    From the current vertex, the path is followed as long as the straight segment to the next point
    crosses free cells whose clearance is at least ``min(comfort, clearance along the skipped stretch)``.
    """
    path = np.asarray(path, float)
    n = len(path)
    if n <= 2:
        return path.copy()
    clr = grid.clearance_at(path)
    step = 0.5 * grid.resolution
    out = [path[0]]
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n:
            need = min(comfort, float(clr[i:j + 2].min())) - 1e-9
            pts = _samples(path[i], path[j + 1], step)
            if (grid.clearance_at(pts) < need).any() or not grid.is_free(pts).all():
                break
            j += 1
        out.append(path[j])
        i = j
    return np.array(out)


def _densify(vertices: np.ndarray, spacing: float) -> np.ndarray:
    pts = [vertices[0]]
    for a, b in zip(vertices[:-1], vertices[1:]):
        n = max(int(math.ceil(np.linalg.norm(b - a) / spacing)), 1)
        for k in range(1, n + 1):
            pts.append(a + (b - a) * k / n)
    return np.array(pts)


def _resample(xy: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return xy[:1].copy()
    n = max(int(math.ceil(s[-1] / ds)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], axis=-1)


def _well_behaved(xy: np.ndarray, poly_len: float, max_turn: float = math.radians(15.0)) -> bool:
    """No loops or cusps (heading change per sample below ``max_turn``), no long detours (<= 3 % longer)."""
    d = np.diff(xy, axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(wrap_angle(np.diff(th)))
    length = float(np.linalg.norm(d, axis=1).sum())
    return bool((turn.max(initial=0.0) < max_turn) and length <= 1.03 * poly_len + 1e-6)


def smooth(grid: OccupancyGrid, vertices: np.ndarray, ds: float = 0.02,
           spacings: tuple[float, ...] = (1.0, 0.5, 0.25, 0.12)) -> np.ndarray:
    """A cubic-spline path ``(M, 2)`` (about every ``ds`` metres) through ``vertices``, free on ``grid``.

    Knots are the vertices densified every ``spacing`` metres; the first spacing whose spline lies on
    free cells and is well behaved (no loop or cusp: heading change below 15 degrees per sample; at most
    3 % longer than the polyline) wins; if none does, the polyline itself is returned (its corners become
    turns on the spot in :func:`time_parameterize`).
    """
    vertices = np.asarray(vertices, float)
    if len(vertices) < 2:
        return vertices.copy()
    poly_len = float(np.linalg.norm(np.diff(vertices, axis=0), axis=1).sum())
    for spacing in spacings:
        knots = _densify(vertices, spacing)
        seg = np.linalg.norm(np.diff(knots, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        knots = knots[keep]
        if len(knots) < 3:
            break
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))])
        cs = CubicSpline(s, knots, axis=0, bc_type="natural")
        q = np.linspace(0.0, s[-1], max(int(math.ceil(s[-1] / (0.5 * ds))), 2) + 1)
        xy = _resample(cs(q), ds)
        xy[0], xy[-1] = vertices[0], vertices[-1]
        if grid.is_free(xy).all() and _well_behaved(xy, poly_len):
            return xy
    return _resample(vertices, ds)


def plan_path(grid: OccupancyGrid, start_xy: np.ndarray, goal_xy: np.ndarray, *, ds: float = 0.02,
              comfort: float = 0.15, clearance_weight: float = 3.0) -> PlannedPath | None:
    """Plan from ``start_xy`` to ``goal_xy`` on an inflated grid: shortest path, shortcut, spline; None if unreachable.

    ``grid`` must already be inflated by the robot radius (plus a margin): see :meth:`OccupancyGrid.inflate`.
    """
    raw = shortest_path(grid, start_xy, goal_xy, clearance_weight)
    if raw is None:
        return None
    geo = float(np.linalg.norm(np.diff(raw, axis=0), axis=1).sum())
    if len(raw) == 1:
        return PlannedPath(raw, raw.copy(), raw.copy(), 0.0)
    wps = shortcut(grid, raw, comfort)
    xy = smooth(grid, wps, ds)
    return PlannedPath(raw, wps, xy, geo)


# ============================================================================ timing
def time_parameterize(xy: np.ndarray, limits: Limits = Limits(), *, heading0: float | None = None,
                      heading_end: float | None = None, safety: float = 0.97,
                      split_turn: float = math.radians(10.0)) -> TimedPath:
    """Chassis poses at ``limits.rate`` Hz along the polyline ``xy (M, 2)`` under the unicycle limits.

    The heading follows the path tangent (the start heading is the first tangent unless ``heading0`` is
    given, in which case the robot first turns on the spot). Step ``i`` of the polyline (length
    ``ds_i``, heading change ``dth_i``) takes ``max(ds_i / v_i, |dth_i| / w_lim)`` seconds, where the
    speeds ``v_i`` respect ``v_max``, ``w_lim * ds_i / |dth_i|`` and the acceleration limit (from rest to
    rest). ``w_lim = safety * min(w_max, turn_per_frame * rate)``. A step that turns by more than
    ``split_turn`` is split into a turn on the spot and a straight move. Poses are interpolated at the
    frame times.
    """
    xy = np.asarray(xy, float)
    d = np.diff(xy, axis=0)
    seg = np.linalg.norm(d, axis=1)
    keep = seg > 1e-9
    if not keep.any():
        th = 0.0 if heading0 is None else heading0
        return TimedPath(np.zeros(1), np.array([[xy[0, 0], xy[0, 1], th]]), np.zeros(0), np.zeros(0))
    xy = np.concatenate([xy[:1], xy[1:][keep]])
    d = np.diff(xy, axis=0)
    seg = np.linalg.norm(d, axis=1)
    th_seg = np.arctan2(d[:, 1], d[:, 0])
    # node headings: node k (k >= 1) carries the heading of segment k-1; node 0 that of segment 0
    th_nodes = np.concatenate([[th_seg[0]], th_seg])
    pts = xy
    ds = np.concatenate([[0.0], seg])  # the step into node k moves ds[k]
    if heading0 is not None:
        pts = np.concatenate([xy[:1], pts])
        th_nodes = np.concatenate([[heading0], th_nodes])
        ds = np.concatenate([[0.0], ds])
    if heading_end is not None:
        pts = np.concatenate([pts, pts[-1:]])
        th_nodes = np.concatenate([th_nodes, [heading_end]])
        ds = np.concatenate([ds, [0.0]])
    th_nodes = np.unwrap(th_nodes)
    # a sharp corner or a cusp: turn on the spot first, then move straight (never sideways or backwards)
    sharp = np.flatnonzero((np.abs(np.diff(th_nodes)) > split_turn) & (ds[1:] > 0)) + 1
    if len(sharp):
        pts = np.insert(pts, sharp, pts[sharp - 1], axis=0)
        th_nodes = np.insert(th_nodes, sharp, th_nodes[sharp])
        ds = np.insert(ds, sharp, 0.0)
    dth = np.abs(np.diff(th_nodes))
    step_ds = ds[1:]
    w_lim = safety * limits.w_eff
    v_lim = safety * limits.v_max
    with np.errstate(divide="ignore", invalid="ignore"):
        vcap = np.where(dth > 1e-12, w_lim * step_ds / dth, np.inf)
    vcap = np.minimum(vcap, v_lim)
    # speeds at the nodes: rest at both ends, acceleration limit both ways
    n = len(pts)
    v = np.empty(n)
    v[0] = 0.0
    a = limits.a_max * safety
    for k in range(1, n):
        v[k] = min(vcap[k - 1], math.sqrt(v[k - 1] ** 2 + 2 * a * step_ds[k - 1]))
    v[-1] = 0.0
    for k in range(n - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2 * a * step_ds[k]))
    # mean speed of each step; a step from rest to rest takes a triangular profile (mean sqrt(a ds) / 2)
    vm = np.maximum(0.5 * (v[1:] + v[:-1]), np.maximum(0.5 * np.sqrt(a * step_ds), 1e-6))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_move = np.where(step_ds > 0, step_ds / vm, 0.0)
    t_step = np.maximum(np.maximum(t_move, step_ds / v_lim), dth / w_lim)
    t_nodes = np.concatenate([[0.0], np.cumsum(t_step)])
    T = t_nodes[-1]
    dt = 1.0 / limits.rate
    K = int(math.ceil(T / dt - 1e-9)) + 1
    t = np.arange(K) * dt
    t[-1] = min(t[-1], T) if K > 1 else 0.0
    tq = np.minimum(t, T)
    poses = np.stack([np.interp(tq, t_nodes, pts[:, 0]), np.interp(tq, t_nodes, pts[:, 1]),
                      np.interp(tq, t_nodes, th_nodes)], axis=-1)
    t = np.arange(K) * dt
    vf = xytheta_act_inverse(poses[:-1], poses[1:, :2])[:, 0] / dt  # forward part of each step
    wv = np.diff(poses[:, 2]) / dt
    poses[:, 2] = wrap_angle(poses[:, 2])
    return TimedPath(t, poses, vf, wv)
