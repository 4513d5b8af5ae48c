"""``dijkstra``: the simple classical row. Depth of the last K frames -> local occupancy grid -> one Dijkstra
distance field from the robot -> target cell picked on it -> path traced back and smoothed.

This is the planner that was registered as ``astar`` until the Nav2-style planner (:mod:`planners.astar`:
a persistent costmap, A*, recovery behaviours) took that name; its behaviour is unchanged. It is not an
A* search: there is no heuristic and no single goal node. One Dijkstra run from the robot's cell gives
the cost to every reachable cell of the local grid, and the target is chosen afterwards from that field
(step 4). It keeps no map beyond its last ``history`` frames and has no recovery behaviour besides
turning in place.

The pipeline, top to bottom (one call of :meth:`DijkstraPlanner.plan`):

1. **Obstacle points.** The frame's depth (every ``pixel_stride``-th pixel, up to ``max_range``) is
   unprojected; a point is an obstacle when its height above the ground, measured in the chassis
   frame through the mount (``T_base_cam``), lies in the robot's height band ``(z_min, z_max)``. The
   obstacle points are placed in the localizer's world frame with the estimate's ``T_world_cam`` and
   kept for the last ``history`` frames (thinned to one point per half cell per frame).
2. **Local grid.** All kept points are brought into the *current* chassis frame through the current
   estimate (``inverse(T_world_base)``) and rasterised into a square grid centred on the robot
   (``2 * half_size`` metres, ``resolution`` cells). The poses come from the localizer, so drift
   blurs and doubles the map: the effect under study. Unknown space is free, but costs
   ``unknown_cost`` times more than space a recent frame looked across (per image column, from the
   camera to its nearest obstacle or furthest ground point).
3. **Inflation.** Cells closer than ``robot_radius + inflation_margin`` to an obstacle cell are
   blocked; a soft cost ``1 + clearance_weight * max(0, 1 - c / clearance_pref)^2`` (``c`` the
   clearance beyond the inflation) keeps the path off the walls. Blocked cells within
   ``escape_radius`` of the robot stay passable at a high cost, so a robot that a blurred map has
   walled in can still get out.
4. **Distance field and target.** Dijkstra (``scipy.sparse.csgraph``, no early stop, no heuristic)
   from the robot's cell over the whole 8-connected grid (no corner cutting;
   :class:`logogeo.sim.lattice.GridLattice`) gives the cost ``D`` of every reachable cell. The target
   is then read off that field: the goal's cell when the goal is inside the grid and reachable; a
   blocked or walled-off goal inside the grid gives the reached free cell minimising
   ``|cell - goal| + 0.2 D``; a goal beyond the grid (unknown, hence free space) gives the reached cell
   of the grid's 2-cell border minimising ``D + unknown_cost * |cell - goal|``, and the straight tail
   from it to the goal is appended. The path is the predecessor chain from the target back to the
   robot.
5. **Smoothing.** Greedy shortcut and cubic spline (:func:`logogeo.sim.planning.shortcut` /
   :func:`~logogeo.sim.planning.smooth`), resampled every ``waypoint_spacing`` metres; headings are the
   path tangents.
6. **Commitment.** The previous plan (kept in the world frame) is followed on while it is still
   passable on the new grid and at most ``commit_margin`` metres longer than the new path: without
   it the robot flip-flops between the two ways round an obstacle whose far end it cannot see.
7. **Fallback.** When nothing but the robot's cell is reachable the plan turns in place towards the
   goal side (status ``no_path``).

Everything is numpy/scipy; no localizer is imported (the estimate's poses are all the planner needs).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra

from logogeo.config import check_min
from logogeo.lie.matrix import rigid_inverse, transform_points, transform_points_xy
from logogeo.sim.lattice import GridLattice, clearance_factor, trace_path
from planners.base import BasePlanner, ConfigError, Plan, PlannerConfig, PlanStatus

if TYPE_CHECKING:  # pragma: no cover
    from localizers.base import Estimate
    from logogeo.io import RGBDFrame
    from logogeo.sim.grid import OccupancyGrid

__all__ = ["DijkstraConfig", "DijkstraPlanner", "LocalMap"]

@dataclass
class DijkstraConfig(PlannerConfig):
    """Options of the ``dijkstra`` planner (defaults suit the embedded world's 0.25 m robot).

    Attributes:
        history: number of most recent frames whose depth is fused into the local grid. 40 (4 s at 10 Hz).
        resolution: grid cell size, metres. 0.05.
        half_size: the local grid covers ``[-half_size, half_size]^2`` metres around the robot. 5.0.
        z_min, z_max: height band of obstacle points above the ground, metres (the robot's height). 0.05, 1.4.
        max_range: depth beyond this is ignored, metres. 6.0.
        pixel_stride: use every n-th depth pixel in both directions. 2.
        min_hits: points a cell needs (summed over the history) to count as occupied. 2.
        robot_radius: robot radius, metres. 0.25.
        inflation_margin: extra inflation beyond the radius (raster error, tracking error), metres. 0.1.
        clearance_pref: clearance (beyond the inflation) below which a cell costs extra, metres. 0.35.
        clearance_weight: weight of that extra cost (0: plain lengths). 3.0.
        escape_radius: inflated cells within this distance of the robot stay passable (cost x ``escape_cost``). 0.35.
        escape_cost: cost factor of those cells. 20.0.
        comfort: clearance the greedy shortcut keeps where it can, metres. 0.15.
        waypoint_spacing: spacing of the output waypoints, metres. 0.1.
        turn_step: heading step of the turn-in-place fallback waypoints, radians. 0.3.
        commit_margin: the previous plan is kept while it stays passable and is at most this much longer
            than the new one, metres (hysteresis against flip-flopping; 0: always replan). 0.5.
        unknown_cost: cost factor of cells no recent frame looked across (unknown space is free, but a
            path through seen free space is preferred). 2.0.
        commit_deviation: the previous plan is dropped when the robot is further than this from it, metres. 0.3.
    """

    history: int = 40
    resolution: float = 0.05
    half_size: float = 5.0
    z_min: float = 0.05
    z_max: float = 1.4
    max_range: float = 6.0
    pixel_stride: int = 2
    min_hits: int = 2
    robot_radius: float = 0.25
    inflation_margin: float = 0.1
    clearance_pref: float = 0.35
    clearance_weight: float = 3.0
    escape_radius: float = 0.35
    escape_cost: float = 20.0
    comfort: float = 0.15
    waypoint_spacing: float = 0.1
    turn_step: float = 0.3
    commit_margin: float = 0.5
    unknown_cost: float = 2.0
    commit_deviation: float = 0.3

    def validate(self) -> None:
        super().validate()
        check_min(self, 1, "history", "pixel_stride", "min_hits")
        check_min(self, 0, "resolution", "max_range", "waypoint_spacing", "clearance_pref", strict=True)
        check_min(self, 0, "robot_radius", "inflation_margin")
        if self.half_size <= 2 * self.resolution:
            raise ConfigError(f"half_size must be larger than two cells (2 * resolution = {2 * self.resolution}), "
                              f"got {self.half_size}")
        if not self.z_min < self.z_max:
            raise ConfigError(f"z_min ({self.z_min}) must be below z_max ({self.z_max})")


class LocalMap:
    """The fused evidence of the last ``history`` frames, in the localizer's world frame.

    Per frame it keeps the obstacle points (height band) and *seen* points: samples along every
    image column's ground-plane bearing from the camera up to the nearest obstacle of that column
    (or the furthest ground point seen), i.e. the free space the frame looked across.

    Args:
        config: the planner config (height band, range, stride, history, resolution).
    """

    def __init__(self, config: DijkstraConfig) -> None:
        self.config = config
        self.frames: deque[np.ndarray] = deque(maxlen=config.history)
        self.seen: deque[np.ndarray] = deque(maxlen=config.history)

    def clear(self) -> None:
        """Forget every frame."""
        self.frames.clear()
        self.seen.clear()

    @staticmethod
    def _thin(p: np.ndarray, cell: float) -> np.ndarray:
        if len(p) == 0:
            return p
        keys = np.floor(p[:, :2] / cell).astype(np.int64)
        _, first = np.unique(keys[:, 0] * 1_000_003 + keys[:, 1], return_index=True)
        return p[first]

    def add(self, depth: np.ndarray, rays: np.ndarray, T_base_cam: np.ndarray, T_world_cam: np.ndarray) -> int:
        """Add one frame; returns the number of obstacle points kept.

        Args:
            depth: ``(H, W)`` float32 metres, 0 invalid.
            rays: ``(H, W, 3)`` the camera's rays (z = 1).
            T_base_cam: 4x4 mount (heights are measured in the chassis frame through it).
            T_world_cam: 4x4 the estimated camera pose (places the points in the world).
        """
        c = self.config
        s = c.pixel_stride
        d = np.asarray(depth, dtype=np.float32)[::s, ::s]
        r = rays[::s, ::s]
        ok = np.isfinite(d) & (d > 0) & (d < c.max_range)
        p_base = transform_points(T_base_cam, r * d[..., None])  # (h, w, 3)
        z = p_base[..., 2]
        obst = ok & (z > c.z_min) & (z < c.z_max)
        ground = ok & (np.abs(z) <= c.z_min)
        T_world_base = T_world_cam @ rigid_inverse(T_base_cam)
        p_world = transform_points(T_world_base, p_base[obst])
        p_world = self._thin(p_world, 0.5 * c.resolution)
        self.frames.append(p_world.astype(np.float64))
        # seen free space: per column, from the camera to the nearest obstacle (or the furthest ground point)
        cam = T_base_cam[:2, 3]
        rng = np.hypot(p_base[..., 0] - cam[0], p_base[..., 1] - cam[1])
        r_obs = np.where(obst, rng, np.inf).min(axis=0)
        r_gnd = np.where(ground, rng, 0.0).max(axis=0)
        reach = np.where(np.isfinite(r_obs), r_obs, r_gnd)
        dirs = r[r.shape[0] // 2] @ T_base_cam[:3, :3].T  # (w, 3) column bearings in the chassis frame
        bearing = np.arctan2(dirs[:, 1], dirs[:, 0])
        step = max(2.0 * c.resolution, 0.1)
        t = np.arange(step, c.max_range, step)
        keep = t[None, :] < reach[:, None] - c.resolution
        pts = np.stack([cam[0] + np.cos(bearing)[:, None] * t[None, :], cam[1] + np.sin(bearing)[:, None] * t[None, :]],
                       axis=-1)[keep]
        pw = transform_points(T_world_base, np.concatenate([pts, np.zeros((len(pts), 1))], axis=1))
        self.seen.append(self._thin(pw, step))
        return len(p_world)

    def points(self) -> np.ndarray:
        """``(M, 3)`` all kept obstacle points (world frame)."""
        if not self.frames:
            return np.zeros((0, 3))
        return np.concatenate(list(self.frames))

    def _counts(self, P: np.ndarray, T_base_world: np.ndarray) -> np.ndarray:
        c = self.config
        n = int(round(2 * c.half_size / c.resolution))
        if len(P) == 0:
            return np.zeros((n, n), dtype=np.int64)
        xy = transform_points_xy(T_base_world, P)
        ij = np.floor((xy + c.half_size) / c.resolution).astype(np.int64)
        ij = ij[(ij >= 0).all(axis=1) & (ij < n).all(axis=1)]
        return np.bincount(ij[:, 1] * n + ij[:, 0], minlength=n * n).reshape(n, n)

    def rasterize(self, T_base_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle hit counts ``(n, n)`` and the seen mask ``(n, n)`` in the robot-centred grid."""
        counts = self._counts(self.points(), T_base_world)
        seen_pts = np.concatenate(list(self.seen)) if self.seen else np.zeros((0, 3))
        seen = self._counts(seen_pts, T_base_world) > 0
        k = max(int(round(max(2.0 * self.config.resolution, 0.1) / self.config.resolution)), 1)
        seen = ndimage.binary_dilation(seen, iterations=k) | (counts > 0)
        return counts, seen


class DijkstraPlanner(BasePlanner):
    """The simple classical planner registered as ``dijkstra``: fused local occupancy grid (last
    ``history`` frames), a Dijkstra distance field from the robot's cell, the target cell picked from it,
    the path traced back and smoothed (see the module docstring)."""

    name = "dijkstra"
    Config = DijkstraConfig

    def __init__(self, config: DijkstraConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        c: DijkstraConfig = self.config  # type: ignore[assignment]
        self.n = int(round(2 * c.half_size / c.resolution))
        self._lattice = GridLattice(self.n, c.resolution)
        self.map = LocalMap(c)
        self.last_grid: OccupancyGrid | None = None
        self.last_seen = np.zeros((self.n, self.n), dtype=bool)
        self._prev_world: np.ndarray | None = None

    def _reset(self) -> None:
        self.map.clear()
        self.last_grid = None
        self._prev_world: np.ndarray | None = None  # the last plan's path, (M, 2) in the world frame

    # -- map -----------------------------------------------------------------------------
    def _poses(self, estimate: Estimate) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(T_base_cam, T_world_cam, T_world_base)`` as 4x4 matrices, or None without a mount."""
        mount = self.mount if self.mount is not None else estimate.mount
        if mount is None:
            return None
        T_wc = np.asarray(estimate.T_world_cam.as_matrix(), dtype=np.float64)
        if estimate.T_world_base is not None:
            T_wb = np.asarray(estimate.T_world_base.as_matrix(), dtype=np.float64)
        else:
            T_wb = T_wc @ mount.matrix_cam_base
        return mount.matrix_base_cam, T_wc, T_wb

    def _observe(self, frame: RGBDFrame, estimate: Estimate) -> None:
        poses = self._poses(estimate)
        if poses is None or frame.depth is None:
            return
        self.map.add(frame.depth, frame.camera.rays, poses[0], poses[1])

    def local_grid(self, T_world_base: np.ndarray) -> tuple[np.ndarray, OccupancyGrid]:
        """The raw obstacle grid ``(n, n)`` (bool) in the current chassis frame, and its inflated
        :class:`~logogeo.sim.grid.OccupancyGrid` (origin ``(-half_size, -half_size)``)."""
        from logogeo.sim.grid import OccupancyGrid

        c: DijkstraConfig = self.config  # type: ignore[assignment]
        counts, seen = self.map.rasterize(rigid_inverse(T_world_base))
        occ = counts >= c.min_hits
        self.last_seen = seen
        grid = OccupancyGrid(occ, np.array([-c.half_size, -c.half_size]), c.resolution)
        return occ, grid

    # -- planning -------------------------------------------------------------------------
    def _plan(self, frame: RGBDFrame, estimate: Estimate, goal: np.ndarray) -> Plan:
        from logogeo.sim.grid import OccupancyGrid
        from logogeo.sim.planning import shortcut, smooth

        c: DijkstraConfig = self.config  # type: ignore[assignment]
        poses = self._poses(estimate)
        if poses is None:
            return Plan(np.zeros((1, 3)), status=PlanStatus.NO_POSE, info={"reason": "no mount"})
        self._observe(frame, estimate)
        n, res, h = self.n, c.resolution, c.half_size
        occ, raw = self.local_grid(poses[2])
        # clearance (metres) from every cell centre to the nearest obstacle cell centre
        clear = ndimage.distance_transform_edt(~occ) * res if occ.any() else np.full((n, n), np.inf)
        inflate = c.robot_radius + c.inflation_margin
        free = clear > inflate + 1e-9
        centres = (np.arange(n) + 0.5) * res - h
        X, Y = np.meshgrid(centres, centres)  # X[iy, ix]
        near = np.hypot(X, Y) <= c.escape_radius
        passable = free | near
        factor = clearance_factor(np.maximum(clear - inflate, 0.0), c.clearance_pref, c.clearance_weight)
        factor = np.where(self.last_seen, factor, factor * c.unknown_cost)
        factor = np.where(free, factor, c.escape_cost)
        start = (n // 2) * n + n // 2  # the cell whose lower-left corner is the robot (origin)
        G = self._lattice.graph(passable, factor)
        D, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True)
        D = D.reshape(n, n)
        gx, gy = float(goal[0]), float(goal[1])
        to_goal = np.hypot(X - gx, Y - gy)
        reached = np.isfinite(D) & free
        goal_inside = abs(gx) < h - res and abs(gy) < h - res
        target = -1
        if goal_inside:
            g = int(math.floor((gy + h) / res)) * n + int(math.floor((gx + h) / res))
            if reached.flat[g]:
                target = g  # the goal cell itself
            elif reached.any():  # blocked or walled off: the closest approach, shorter paths preferred
                score = np.where(reached, to_goal + 0.2 * D, np.inf)
                target = int(np.argmin(score))
        else:  # the goal lies beyond the grid (unknown, hence free): best edge cell, then straight on
            edge = np.zeros((n, n), dtype=bool)
            edge[:2, :] = edge[-2:, :] = edge[:, :2] = edge[:, -2:] = True
            score = np.where(reached & edge, D + c.unknown_cost * to_goal, np.inf)
            if np.isfinite(score).any():
                target = int(np.argmin(score))
            elif reached.any():
                score = np.where(reached, to_goal + 0.2 * D, np.inf)
                target = int(np.argmin(score))
        info: dict[str, Any] = {"points": int(sum(len(f) for f in self.map.frames)),
                                "occupied_cells": int(occ.sum()), "reached_cells": int(reached.sum())}
        self.last_grid = OccupancyGrid(~passable, raw.origin, res)
        if target < 0 or target == start:
            return self._turn_in_place(goal, info)
        nodes = trace_path(pred, start, target)
        path = np.stack([centres[nodes % n], centres[nodes // n]], axis=-1)
        path[0] = (0.0, 0.0)
        smooth_grid = OccupancyGrid(~passable, raw.origin, res)
        vertices = shortcut(smooth_grid, path, c.comfort)
        xy = smooth(smooth_grid, vertices, ds=0.5 * c.waypoint_spacing)
        cost = float(D.flat[target])
        if not goal_inside:  # unknown (free) space beyond the grid: straight on to the goal
            tail = _line(xy[-1], np.array([gx, gy]), c.waypoint_spacing)
            xy = np.concatenate([xy, tail[1:]])
            cost += c.unknown_cost * float(to_goal.flat[target])
        elif to_goal.flat[target] <= 1.5 * res:
            xy[-1] = (gx, gy)
        xy = _resample(xy, c.waypoint_spacing)
        kept = self._keep_previous(xy, passable, np.array([gx, gy]), poses[2])
        info["kept_previous"] = kept is not None
        if kept is not None:
            xy = kept
        self._prev_world = transform_points_xy(poses[2], xy)
        wp = np.concatenate([xy, _headings(xy)[:, None]], axis=1)
        info["goal_inside"] = goal_inside
        info["target_to_goal_m"] = float(to_goal.flat[target])
        return Plan(wp, status=PlanStatus.OK, cost=cost, info=info)

    def _keep_previous(self, new_xy: np.ndarray, passable: np.ndarray, goal: np.ndarray,
                       T_world_base: np.ndarray) -> np.ndarray | None:
        """The previous plan's remainder (current frame) when it is still passable and not much longer than
        the new one (hysteresis against flip-flopping between two ways round an obstacle); else None."""
        c: DijkstraConfig = self.config  # type: ignore[assignment]
        prev = self._prev_world
        if prev is None or len(prev) < 2 or c.commit_margin <= 0:
            return None
        T = rigid_inverse(T_world_base)
        xy = transform_points_xy(T, prev)
        d = np.hypot(xy[:, 0], xy[:, 1])
        i = int(np.argmin(d))
        if d[i] > c.commit_deviation:
            return None
        rest = np.concatenate([np.zeros((1, 2)), xy[i + 1:]])
        if len(rest) < 2:
            return None
        n, res, h = self.n, c.resolution, c.half_size
        ij = np.floor((_resample(rest, 0.5 * res) + h) / res).astype(np.int64)
        inside = (ij >= 0).all(axis=1) & (ij < n).all(axis=1)
        if not passable[ij[inside, 1], ij[inside, 0]].all():
            return None
        seg = lambda a: float(np.linalg.norm(np.diff(a, axis=0), axis=1).sum())  # noqa: E731
        old_len = seg(rest) + float(np.hypot(*(rest[-1] - goal)))
        new_len = seg(new_xy) + float(np.hypot(*(new_xy[-1] - goal)))
        if old_len > new_len + c.commit_margin:
            return None
        return _resample(rest, c.waypoint_spacing)

    def _turn_in_place(self, goal: np.ndarray, info: dict[str, Any]) -> Plan:
        c: DijkstraConfig = self.config  # type: ignore[assignment]
        bearing = math.atan2(goal[1], goal[0])
        sign = 1.0 if bearing >= 0 else -1.0
        th = sign * c.turn_step * np.arange(6)
        wp = np.stack([np.zeros(6), np.zeros(6), th], axis=-1)
        info["reason"] = "no path: turning in place"
        return Plan(wp, status=PlanStatus.NO_PATH, info=info)


def _line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    k = max(int(math.ceil(float(np.linalg.norm(b - a)) / step)), 1)
    t = np.linspace(0.0, 1.0, k + 1)[:, None]
    return a + t * (b - a)


def _resample(xy: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return xy[:1].copy()
    q = np.linspace(0.0, s[-1], max(int(math.ceil(s[-1] / ds)), 1) + 1)
    return np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], axis=-1)


def _headings(xy: np.ndarray) -> np.ndarray:
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([th, th[-1:]])
