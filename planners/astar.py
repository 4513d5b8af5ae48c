"""``astar``: the classical reference, in the spirit of Nav2 / move_base, as named parts of one config.

One :meth:`AStarPlanner.plan`, top to bottom (docs/planners.md, "The classical planners", has the details):
(1) obstacle layer (:class:`Costmap`): a persistent log-odds grid in the start chassis frame; the depth,
lifted through the camera and the mount and placed with the estimate's planar pose, marks the cells of points
in the height band, and each ray clears the cells it passes at most ``clear_height`` above the floor;
(2) inflation layer (:func:`inflate`): lethal within the inscribed radius, then costmap_2d's exponential
decay; (3) global planner (:func:`astar`): A* (8-connected, octile heuristic) from the robot to the goal on a
window of the costmap, every step, the previous path kept while passable and not much costlier; (4) the path,
shortcut and splined, as SE2 waypoints in the current chassis frame (the closed loop's pure pursuit follows
them); (5) recoveries (Nav2's behaviour server) when there is no path or no progress: ``clear`` (stale cells),
``spin``, ``back_up``, ``clear_all``, then planning resumes; after ``max_recoveries`` it gives up (a stop); an
``initial_spin`` looks around before the first plan; (6) ``reached`` (stop) within ``goal_tolerance``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import ndimage

from logogeo.config import check_min
from logogeo.lie.matrix import transform_points, wrap_angle, xytheta_act, xytheta_act_inverse
from logogeo.sim.grid import OccupancyGrid
from logogeo.sim.lattice import GridLattice
from logogeo.sim.planning import shortcut, smooth
from planners.base import BasePlanner, ConfigError, Plan, PlannerConfig, PlanStatus
from planners.costmap import Costmap, astar, inflate, octile
from planners.dijkstra import _headings, _resample

if TYPE_CHECKING:  # pragma: no cover
    from localizers.base import Estimate
    from logogeo.io import RGBDFrame

__all__ = ["AStarConfig", "AStarPlanner", "Costmap", "RECOVERIES", "astar", "inflate", "octile"]

RECOVERIES = ("clear", "spin", "back_up", "clear_all")  # the recovery behaviours by name, in their default order


@dataclass
class AStarConfig(PlannerConfig):
    """Options of the ``astar`` planner (defaults suit the embedded world's 0.25 m robot at 10 Hz).

    Obstacle layer: ``resolution`` cell size, m (0.05); ``map_size`` side of the square map centred on the start,
    m (30); ``z_min``, ``z_max`` obstacle height band, m (0.05, 1.4); ``mark_range`` marking range from the
    camera, m (4.5); ``raytrace_range`` rays to further points clear nothing, m (5); ``pixel_stride`` every n-th
    depth pixel (2); ``clear_height`` rays clear where at most this high, m (0.3); ``hit_logodds``,
    ``miss_logodds`` log-odds per marking / clearing frame (0.6, 0.3); ``occupied_logodds`` obstacle threshold
    (1); ``logodds_min``, ``logodds_max`` clamp (-2, 3); ``stale_steps`` an obstacle cell not marked for this many
    steps is stale (50). Inflation layer: ``robot_radius`` m (0.25); ``safety_margin`` added to it for the
    inscribed (lethal) radius, m (0.05); ``inflation_radius`` m (0.8); ``cost_scaling`` 1/m (6); ``cost_weight``
    extra factor at the inscribed radius (4); ``unknown_cost`` factor on unknown cells (1.5); ``escape_radius``
    m (0.3) and ``escape_cost`` factor (20) of lethal cells around the robot.

    Planner and path: ``window_size`` side of the square search window (a goal beyond it is approached along the
    straight line), m (10); ``replan_steps`` A* every this many steps (5: 2 Hz at 10 Hz; Nav2 replans at 1 Hz),
    and at once when the followed path is blocked, left or stalled (1: every step);
    ``plan_tolerance`` a blocked goal is replaced by the nearest passable cell within
    this, m (0.6); ``commit_margin`` the previous path is kept while at most this much costlier, m (0.5; 0:
    never); ``comfort`` clearance the shortcut keeps where it can, m (0.15); ``smooth_length`` the path's first
    metres that are shortcut and splined, m (2); ``waypoint_spacing`` m (0.1). Recoveries: ``recoveries``
    behaviour names, cycled in this order (:data:`RECOVERIES`); ``max_recoveries`` recoveries without progress
    before giving up (8); stalled: moved less than ``stall_distance`` m (0.04) and turned less than
    ``stall_turn`` rad (0.25) over ``stall_steps`` steps (12); no progress: moved less than ``progress_distance``
    m (0.3) over ``progress_steps`` steps (80); ``spin_angle`` rad (3), ``initial_spin`` the look-around before the
    first plan, the long way round to the first path's bearing, rad (5; 0: none): a spin ends there or once it
    turned ``spin_min`` rad (2) with the path within 1 rad ahead (pure pursuit then drives on an arc);
    ``backup_distance`` m (0.5); ``clear_radius`` m (1.5); ``behavior_steps`` a spin or back-up ends after at
    most this many steps (110).
    """

    resolution: float = 0.05
    map_size: float = 30.0
    z_min: float = 0.05
    z_max: float = 1.4
    mark_range: float = 4.5
    raytrace_range: float = 5.0
    pixel_stride: int = 2
    clear_height: float = 0.3
    hit_logodds: float = 0.6
    miss_logodds: float = 0.3
    occupied_logodds: float = 1.0
    logodds_min: float = -2.0
    logodds_max: float = 3.0
    stale_steps: int = 50
    robot_radius: float = 0.25
    safety_margin: float = 0.05
    inflation_radius: float = 0.8
    cost_scaling: float = 6.0
    cost_weight: float = 4.0
    unknown_cost: float = 1.5
    escape_radius: float = 0.3
    escape_cost: float = 20.0
    window_size: float = 10.0
    replan_steps: int = 5
    plan_tolerance: float = 0.6
    commit_margin: float = 0.5
    comfort: float = 0.15
    smooth_length: float = 2.0
    waypoint_spacing: float = 0.1
    recoveries: tuple[str, ...] = RECOVERIES
    max_recoveries: int = 8
    stall_steps: int = 12
    stall_distance: float = 0.04
    stall_turn: float = 0.25
    progress_steps: int = 80
    progress_distance: float = 0.3
    spin_angle: float = 3.0
    spin_min: float = 2.0
    initial_spin: float = 5.0
    backup_distance: float = 0.5
    clear_radius: float = 1.5
    behavior_steps: int = 110

    def validate(self) -> None:
        super().validate()
        check_min(self, 1, "pixel_stride", "replan_steps", "stall_steps", "progress_steps", "behavior_steps",
                  "stale_steps", "unknown_cost", "escape_cost")
        check_min(self, 0, "max_recoveries", "safety_margin", "commit_margin", "comfort", "escape_radius",
                  "plan_tolerance", "smooth_length", "cost_weight", "clear_radius", "initial_spin", "spin_min",
                  "stall_distance", "stall_turn")
        check_min(self, 0, "resolution", "mark_range", "raytrace_range", "waypoint_spacing", "hit_logodds",
                  "miss_logodds", "robot_radius", "cost_scaling", "spin_angle", "backup_distance", "progress_distance",
                  strict=True)
        inscribed = self.robot_radius + self.safety_margin
        for ok, rule in ((self.z_min < self.z_max, f"z_min ({self.z_min}) must be below z_max ({self.z_max})"),
                         (self.logodds_min < 0 < self.occupied_logodds <= self.logodds_max,
                          "need logodds_min < 0 < occupied_logodds <= logodds_max, got "
                          f"{self.logodds_min}, {self.occupied_logodds}, {self.logodds_max}"),
                         (self.inflation_radius >= inscribed, f"inflation_radius ({self.inflation_radius}) must be "
                          f"at least the inscribed radius robot_radius + safety_margin ({inscribed})"),
                         (8 * self.resolution <= self.window_size <= self.map_size, "need 8 * resolution <= "
                          f"window_size <= map_size, got {self.window_size} (map_size {self.map_size})"),
                         (set(self.recoveries) <= set(RECOVERIES), f"unknown recoveries in {list(self.recoveries)}; "
                          f"valid: {', '.join(RECOVERIES)}")):
            if not ok:
                raise ConfigError(rule)


# ---------------------------------------------------------------------------------- the planner
class AStarPlanner(BasePlanner):
    """Nav2-style classical planner: persistent fused costmap with ray-traced clearing and inflation, A* replanned
    every step, recovery behaviours (spin, back up, clear the costmap). See the module docstring."""

    name = "astar"
    Config = AStarConfig
    config: AStarConfig

    def __init__(self, config: AStarConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        self.map = Costmap(self.config)
        self._lattice: GridLattice | None = None
        self._reset()

    def _reset(self) -> None:
        self.map.reset()
        self.mode, self.recoveries, self._next = "navigate", 0, 0  # mode: navigate, spin, back_up or gave_up
        self._hist: deque[np.ndarray] = deque(maxlen=self.config.progress_steps + 1)  # recent poses
        self._path: np.ndarray | None = None  # the followed path, (M, 2) start frame
        self._rec_cost: float | None = None  # the planned cost at the first recovery since the last progress
        self._last_cost, self._mode_steps, self._turned, self._angle = math.inf, 0, 0.0, 0.0
        self._target, self.window = np.zeros(2), {}
        self._since_plan, self._goal_inside = 0, False  # steps since the last A*; whether its goal was inside

    def _observe(self, frame: RGBDFrame, estimate: Estimate) -> np.ndarray | None:
        """Fuse the frame into the costmap; returns the planar pose ``(x, y, theta)`` (start frame) or None."""
        mount = self.mount if self.mount is not None else estimate.mount
        if mount is None or estimate.planar is None:
            return None
        pose = np.asarray(estimate.planar.xytheta, np.float64).reshape(3)
        if frame.depth is not None:
            pts, ok = frame.camera.unproject(np.asarray(frame.depth, np.float32))
            s, T = self.config.pixel_stride, np.asarray(mount.matrix_base_cam, np.float64)
            pts = pts[::s, ::s][ok[::s, ::s]].astype(np.float64)
            self.map.update(transform_points(T, pts), T[:3, 3], pose)
        self.map.clear(pose[:2], 0.8 * self.config.robot_radius, "footprint")
        return pose

    def _plan(self, frame: RGBDFrame, estimate: Estimate, goal: np.ndarray) -> Plan:
        c = self.config
        pose = self._observe(frame, estimate)
        if pose is None:
            return Plan(np.zeros((1, 3)), status=PlanStatus.NO_POSE, info={"reason": "no mount"})
        prev, self._mode_steps = (self._hist[-1] if self._hist else pose), self._mode_steps + 1
        self._hist.append(pose)
        info: dict[str, Any] = {"mode": self.mode, "recoveries": self.recoveries}
        if self.steps == 1 and c.initial_spin > 0:  # look around first, the long way round to the path's bearing
            path = self._global_plan(pose)[0]
            self._start("spin", -math.copysign(1.0, self._ahead(self.goal_start[None] if path is None else path,
                                                                 pose)), c.initial_spin)
        if self.mode == "gave_up":
            return self._stop(info, "gave up")
        if self.mode == "spin":  # until turned the angle, or turned spin_min with the path within 1 rad ahead
            self._turned += abs(float(wrap_angle(pose[2] - prev[2])))
            if self._turned < self._angle - 0.05 and self._mode_steps <= c.behavior_steps:
                path = self._global_plan(pose)[0] if self._turned >= c.spin_min else None
                if path is None or abs(self._ahead(path, pose)) > 1.0:
                    return self._behaviour(pose, info)
        elif self.mode == "back_up" and self._mode_steps <= c.behavior_steps:
            if float(np.hypot(*(self._target - pose[:2]))) > 0.1:
                return self._behaviour(pose, info)
        if self.mode != "navigate":  # a behaviour ended: the progress checks start afresh
            self.mode, self._hist = "navigate", deque([pose], maxlen=c.progress_steps + 1)
        kept = self._between_plans(pose)
        if kept is not None:  # the path itself is the committed one (what _follow's commitment would keep)
            info.update(replanned=False, kept_previous=c.commit_margin > 0)
            return self._emit(*kept, pose, info)
        for _ in range(len(c.recoveries) + 1):
            path, cost = self._global_plan(pose)
            if path is not None and not self._stalled():
                r = self._rec_cost  # progress (a cost drop) sets the recoveries back to 0; after a path-less one, the
                if r is not None and (math.isinf(r) or cost < r - c.progress_distance):  # first cost is the reference
                    self.recoveries, self._rec_cost = (self.recoveries, cost) if math.isinf(r) else (0, None)
                self._last_cost = cost
                return self._follow(path, pose, cost, info)
            if self.recoveries >= c.max_recoveries or not c.recoveries:
                self.mode = "gave_up"
                return self._stop(info, "gave up")
            name = c.recoveries[self._next % len(c.recoveries)]
            self._next, self.recoveries = self._next + 1, self.recoveries + 1
            if self._rec_cost is None:
                self._rec_cost = cost if path is not None else self._last_cost
            self._hist = deque([pose], maxlen=c.progress_steps + 1)
            info.setdefault("recovery", []).append(name)
            if name == "spin":  # towards the goal's side
                b = self._ahead(self.goal_start[None], pose)
                return self._start("spin", math.copysign(1.0, b), c.spin_angle, pose, info)
            if name == "back_up":
                target = self._backup_target(pose)
                if target is not None:
                    return self._start("back_up", target, 0.0, pose, info)
            else:
                self.map.clear(pose[:2], c.clear_radius, "stale" if name == "clear" else "all")
                self._path = None
        return self._stop(info, "no path")

    @staticmethod
    def _ahead(path: np.ndarray, pose: np.ndarray) -> float:
        """Bearing (rad, from the robot's heading) of the start-frame path's point 0.5 m on (its end if shorter)."""
        xy = np.asarray(xytheta_act_inverse(pose, path), float)
        i = min(int(np.searchsorted(np.cumsum(np.hypot(*np.diff(xy, axis=0).T)), 0.5)) + 1, len(xy) - 1)
        return math.atan2(xy[i, 1], xy[i, 0])

    def _start(self, mode: str, target: Any, angle: float, pose: Any = None, info: Any = None) -> Plan | None:
        """Start ``spin`` (``target``: direction +-1, ``angle``: rad) or ``back_up`` (``target``: start-frame xy)."""
        self.mode, self._target, self._angle = mode, target, angle
        self._path, self._mode_steps, self._turned = None, 0, 0.0
        return None if pose is None else self._behaviour(pose, info or {})

    def _behaviour(self, pose: np.ndarray, info: dict[str, Any]) -> Plan:
        """The running behaviour's plan: a turn in place (spin) or the straight way to the target (back_up)."""
        if self.mode == "spin":
            left = math.copysign(min(max(self._angle - self._turned, 0.3), 1.5), self._target)
            return Plan(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, left]]), status=PlanStatus.NO_PATH, info=info)
        rel = np.asarray(xytheta_act_inverse(pose, self._target), float)
        xy = np.linspace(np.zeros(2), rel, max(int(np.hypot(*rel) / self.config.waypoint_spacing), 1) + 1)
        return Plan(np.concatenate([xy, _headings(xy)[:, None]], axis=1), status=PlanStatus.NO_PATH, info=info)

    @staticmethod
    def _stop(info: dict[str, Any], reason: str) -> Plan:  # a single waypoint at the origin: stand still
        return Plan(np.zeros((1, 3)), status=PlanStatus.NO_PATH, info={**info, "reason": reason})

    def _stalled(self) -> bool:
        """Stalled (barely moved or turned over ``stall_steps``) or no progress (over ``progress_steps``)."""
        c, h = self.config, self._hist
        if len(h) > c.stall_steps:
            a, b = h[-1 - c.stall_steps], h[-1]
            if math.hypot(*(b[:2] - a[:2])) < c.stall_distance and abs(float(wrap_angle(b[2] - a[2]))) < c.stall_turn:
                return True
        P = np.asarray(h)
        return len(h) > c.progress_steps and bool(np.hypot(*(P[:, :2] - P[0, :2]).T).max() < c.progress_distance)

    def _inflated_window(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The search window around the robot and the goal, inflated (``self.window``: origin, passable, factor,
        distance): returns ``(passable, factor, cell centres (2, k) along x and y, k)``; the robot's lethal cells
        within ``escape_radius`` are passable at ``escape_cost``."""
        c, m = self.config, self.map
        res, k = c.resolution, min(int(round(c.window_size / c.resolution)), m.n)
        robot, goal, half = pose[:2], self.goal_start, 0.5 * k * c.resolution
        keep = min(1.0, half - 2 * res)  # the window holds the robot at least this far inside
        i0 = np.clip(m.cell(np.clip(0.5 * (robot + goal), robot - half + keep, robot + half - keep) - half), 0, m.n - k)
        win = (slice(i0[1], i0[1] + k), slice(i0[0], i0[0] + k))
        passable, factor, dist = inflate(m.occupied[win], m.known[win], c)
        origin = m.origin + res * i0
        ctr = origin[:, None] + (np.arange(k)[None, :] + 0.5) * res  # (2, k) cell centres along x, y
        escape = ~passable & (np.hypot(ctr[0][None, :] - robot[0], ctr[1][:, None] - robot[1])
                              <= max(c.escape_radius, res))
        passable, factor = passable | escape, np.where(escape, c.escape_cost, factor)
        self.window = dict(origin=origin, passable=passable, factor=factor, distance=dist, goal_inside=False)
        return passable, factor, ctr, k

    def _global_plan(self, pose: np.ndarray) -> tuple[np.ndarray | None, float]:
        """A* on the inflated window: the path ``(M, 2)`` (start frame) and its cost (m), or ``(None, inf)``."""
        c = self.config
        self._since_plan = 0
        passable, factor, ctr, k = self._inflated_window(pose)
        res, robot, goal, origin = c.resolution, pose[:2], self.goal_start, self.window["origin"]
        # the goal, or where the straight line to it leaves the window, or the passable cell nearest to it
        d, lo, hi = goal - robot, origin + 2 * res, origin + (k - 2) * res
        with np.errstate(divide="ignore", invalid="ignore"):
            t = float(np.nanmin(np.where(d > 0, (hi - robot) / d, np.where(d < 0, (lo - robot) / d, np.inf))))
        g = np.clip(((robot + min(max(t, 0.0), 1.0) * d - origin) / res).astype(int), 0, k - 1)
        if not passable[g[1], g[0]]:
            dd, (jy, jx) = ndimage.distance_transform_edt(~passable, return_indices=True)
            if dd[g[1], g[0]] * res <= c.plan_tolerance:
                g = np.array([jx[g[1], g[0]], jy[g[1], g[0]]])
        s = np.clip(((robot - origin) / res).astype(int), 0, k - 1)
        if self._lattice is None or self._lattice.shape != (k, k):
            self._lattice = GridLattice(k, res)
        self.window["goal_inside"] = self._goal_inside = t >= 1
        prev = self._rest(pose)
        bound, ok = self._cost(prev) if prev is not None else (None, False)
        nodes, cost, self.window["settled"] = astar(self._lattice, passable, factor, int(s[1] * k + s[0]),
                                                    int(g[1] * k + g[0]), bound if ok else None)
        if nodes is None:
            return None, math.inf
        xy = np.stack([ctr[0][nodes % k], ctr[1][nodes // k]], axis=-1)
        xy[0] = robot
        if t >= 1.0 and np.hypot(*(xy[-1] - goal)) <= 1.5 * res:
            xy[-1] = goal
        # shortcut and spline the first smooth_length metres (what the controller follows) on their neighbourhood
        # (the robot's escape cells count as free there); the rest stays the A* cells
        n = int(np.searchsorted(np.cumsum(np.hypot(*np.diff(xy, axis=0).T)), c.smooth_length)) + 1
        head, tail = xy[:n + 1], xy[n + 1:]
        a = np.clip(np.floor((head.min(axis=0) - origin) / res).astype(int) - 10, 0, k)
        b = np.clip(np.ceil((head.max(axis=0) - origin) / res).astype(int) + 10, 0, k)
        grid = OccupancyGrid(~passable[a[1]:b[1], a[0]:b[0]], origin + a * res, res)
        return np.concatenate([smooth(grid, shortcut(grid, head, c.comfort), ds=0.5 * c.waypoint_spacing), tail]), cost

    def _rest(self, pose: np.ndarray) -> np.ndarray | None:
        """The previous path from the robot on (start frame), or None when there is none or the robot left it."""
        prev = self._path
        if prev is None or len(prev) < 2:
            return None
        i = int(np.argmin(np.hypot(*(prev - pose[:2]).T)))
        rest = np.concatenate([pose[None, :2], prev[i + 1:]])
        return rest if np.hypot(*(prev[i] - pose[:2])) <= 0.3 and len(rest) > 1 else None

    def _between_plans(self, pose: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The followed path from the robot on (start frame) and its cost, kept without a new A*, or None to plan
        now: kept for ``replan_steps - 1`` steps after a plan while the robot is on it, making progress, and the
        path is passable on the freshly inflated window (Nav2's replanning rate with a path-validity check)."""
        self._since_plan += 1
        if self.config.replan_steps <= 1 or self._since_plan >= self.config.replan_steps or self._stalled():
            return None
        rest = self._rest(pose)
        if rest is None:
            return None
        self._inflated_window(pose)
        self.window.update(goal_inside=self._goal_inside, settled=0)
        cost, ok = self._cost(rest)
        return (rest, cost) if ok else None

    def _follow(self, path: np.ndarray, pose: np.ndarray, cost: float, info: dict[str, Any]) -> Plan:
        """Commit (the previous path while passable and not much costlier); the waypoints in the current frame."""
        rest, info["kept_previous"] = self._rest(pose), False
        if rest is not None and self.config.commit_margin > 0:
            old, ok = self._cost(rest)
            if ok and old <= self._cost(path)[0] + self.config.commit_margin:
                path, info["kept_previous"] = rest, True
        return self._emit(path, cost, pose, info)

    def _emit(self, path: np.ndarray, cost: float, pose: np.ndarray, info: dict[str, Any]) -> Plan:
        """Follow ``path`` (start frame, resampled and kept for the next step): the waypoints in the current frame."""
        self._path = path = _resample(path, self.config.waypoint_spacing)
        xy = np.asarray(xytheta_act_inverse(pose, path), float)
        info.update(cost=cost, settled=self.window["settled"], goal_inside=self.window["goal_inside"])
        return Plan(np.concatenate([xy, _headings(xy)[:, None]], axis=1), status=PlanStatus.OK, cost=cost, info=info)

    def _cost(self, xy: np.ndarray) -> tuple[float, bool]:
        """Cost (metres) of a start-frame polyline on the window's factors, and whether it is passable."""
        w, res = self.window, self.config.resolution
        pts = _resample(xy, 0.5 * res)
        ij = np.floor((pts - w["origin"]) / res).astype(int)
        ins = ((ij >= 0) & (ij < w["passable"].shape[0])).all(axis=1)
        f = np.full(len(pts), self.config.unknown_cost)
        f[ins] = w["factor"][ij[ins, 1], ij[ins, 0]]
        ok = bool(w["passable"][ij[ins, 1], ij[ins, 0]].all())
        return float((np.hypot(*np.diff(pts, axis=0).T) * f[1:]).sum()), ok

    def _backup_target(self, pose: np.ndarray) -> np.ndarray | None:
        """Back-up target (start frame): of 24 headings, the point ``backup_distance`` away whose straight way
        keeps the most clearance from known obstacles (at least ``robot_radius``), behind the robot preferred."""
        c, w = self.config, self.window
        if not w:
            return None
        phi = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        t = np.linspace(0.0, 1.0, max(int(c.backup_distance / (0.5 * c.resolution)), 2))
        rel = c.backup_distance * np.stack([np.cos(phi)[:, None] * t, np.sin(phi)[:, None] * t], axis=-1)
        ij = np.floor((np.asarray(xytheta_act(pose, rel)) - w["origin"]) / c.resolution).astype(int)
        ij = np.clip(ij, 0, w["distance"].shape[0] - 1)
        clear = w["distance"][ij[..., 1], ij[..., 0]][:, 2:].min(axis=1)
        best = int(np.argmax(np.where(clear > c.robot_radius, np.minimum(clear, c.inflation_radius)
                                      + 0.05 * (1.0 - np.cos(phi)), -np.inf)))
        return np.asarray(xytheta_act(pose, rel[best, -1]), float) if clear[best] > c.robot_radius else None
