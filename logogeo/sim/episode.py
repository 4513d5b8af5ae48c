"""Episodes: start/goal sampling in free space and the expert trajectory at the frame rate (numpy/scipy).

Two kinds:

- ``"goal"``: start and goal in the same free component, geodesic distance in ``distance`` (4-10 m by
  default); the expert path is the planned path (:func:`logogeo.sim.planning.plan_path`); the initial
  heading is the path's.
- ``"loop"``: a path that comes back to its start through two waypoints and then drives its first
  leg once more (start -> w1 -> w2 -> start -> w1, each leg 2-5 m geodesic). The second pass over
  the first leg sees the same places from the same direction: the revisits that pose-graph loop
  closure needs (arriving back at the start from w2 alone faces another way). Turns on the spot
  join the legs where the heading jumps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from logogeo.lie.matrix import xytheta_act_inverse
from logogeo.sim.config import Limits, RobotSpec
from logogeo.sim.grid import OccupancyGrid
from logogeo.sim.noise import relative_increments
from logogeo.sim.planning import geodesic_from, plan_path, time_parameterize
from logogeo.sim.scene import Scene

__all__ = ["Episode", "EpisodeError", "navigation_grid", "sample_episode"]


class EpisodeError(RuntimeError):
    """No valid episode could be sampled (scene too small or too cluttered)."""


@dataclass
class Episode:
    """An expert episode in a scene (world coordinates, metres, radians, seconds).

    Attributes:
        kind: ``"goal"`` or ``"loop"``.
        start: ``(3,)`` start chassis pose ``(x, y, theta)``.
        goal: ``(2,)`` goal position (the start position for a loop).
        waypoints: ``(L, 2)`` the legs' end points (``[goal]`` for a goal episode).
        path: ``(M, 2)`` the smoothed expert path.
        geodesic: shortest 8-connected grid distance from start to goal (summed over the legs of a loop),
            metres: the quantity the ``distance`` range is sampled on.
        timestamps: ``(K,)`` frame times from 0.
        poses: ``(K, 3)`` chassis poses at the frames.
        v, w: ``(K-1,)`` forward speed and turning rate of each step.
    """

    kind: str
    start: np.ndarray
    goal: np.ndarray
    waypoints: np.ndarray
    path: np.ndarray
    geodesic: float
    timestamps: np.ndarray
    poses: np.ndarray
    v: np.ndarray
    w: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def increments(self) -> np.ndarray:
        """``(K-1, 3)`` true per-step motions ``(dx, dy, dtheta)`` in the current chassis frame (the actions)."""
        return relative_increments(self.poses)

    def to_start_frame(self, xy: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` in the start chassis frame."""
        return xytheta_act_inverse(np.asarray(self.start, float), np.asarray(xy, float))


def navigation_grid(scene: Scene, robot: RobotSpec = RobotSpec(), margin: float = 0.05,
                    resolution: float = 0.05) -> OccupancyGrid:
    """The scene's footprint grid in the robot's height band, inflated by ``robot.radius + margin``.

    The margin (default one cell) covers the raster's half-cell error; a free cell of this grid is a
    collision-free position for the robot's centre.
    """
    return scene.grid(resolution, (0.02, robot.height)).inflate(robot.radius + margin)


def _pick(rng: np.random.Generator, grid: OccupancyGrid, mask: np.ndarray) -> np.ndarray | None:
    cells = np.argwhere(mask)
    if len(cells) == 0:
        return None
    iy, ix = cells[int(rng.integers(len(cells)))]
    return grid.cell_to_world(np.array([ix, iy]))


def sample_episode(
    scene: Scene | OccupancyGrid,
    rng: np.random.Generator,
    *,
    kind: str = "goal",
    robot: RobotSpec = RobotSpec(),
    limits: Limits = Limits(),
    distance: tuple[float, float] = (4.0, 10.0),
    min_clearance: float = 0.1,
    tries: int = 40,
) -> Episode:
    """Sample an expert episode.

    Args:
        scene: a scene (its :func:`navigation_grid` is used) or an inflated grid.
        rng: random generator.
        kind: ``"goal"`` or ``"loop"``.
        robot, limits: robot size and motion limits.
        distance: geodesic start-goal distance range (``"goal"``), metres.
        min_clearance: extra clearance (metres, beyond the inflation) required at start, goal and waypoints.
        tries: attempts before :class:`EpisodeError`.
    """
    if kind not in ("goal", "loop"):
        raise ValueError(f"kind must be 'goal' or 'loop', got {kind!r}")
    grid = scene if isinstance(scene, OccupancyGrid) else navigation_grid(scene, robot)
    ok = grid.free & (grid.clearance >= min_clearance + grid.resolution * 0.5)
    for _ in range(tries):
        start = _pick(rng, grid, ok)
        if start is None:
            break
        D = geodesic_from(grid, start)
        if kind == "goal":
            goal = _pick(rng, grid, ok & (D >= distance[0]) & (D <= distance[1]))
            if goal is None:
                continue
            legs = [goal]
            shortest = float(D[tuple(grid.world_to_cell(goal)[::-1])])
        else:
            w1 = _pick(rng, grid, ok & (D >= 2.0) & (D <= 5.0))
            if w1 is None:
                continue
            D1 = geodesic_from(grid, w1)
            ny, nx = grid.shape
            xs = grid.origin[0] + (np.arange(nx) + 0.5) * grid.resolution
            ys = grid.origin[1] + (np.arange(ny) + 0.5) * grid.resolution
            d12 = np.hypot(xs[None, :] - w1[0], ys[:, None] - w1[1])
            w2 = _pick(rng, grid, ok & (D1 >= 2.0) & (D1 <= 5.0) & (D >= 1.5) & (D <= 5.0) & (d12 >= 1.5))
            if w2 is None:
                continue
            legs = [w1, w2, start, w1]
            c1, c2 = tuple(grid.world_to_cell(w1)[::-1]), tuple(grid.world_to_cell(w2)[::-1])
            shortest = float(2.0 * D[c1] + D1[c2] + D[c2])
        pts: list[np.ndarray] = []
        prev = start
        failed = False
        for target in legs:
            p = plan_path(grid, prev, target)
            if p is None or len(p.xy) < 2:
                failed = True
                break
            pts.append(p.xy if not pts else p.xy[1:])
            prev = target
        if failed:
            continue
        path = np.concatenate(pts)
        if not grid.is_free(path).all():
            continue
        tp = time_parameterize(path, limits)
        goal_xy = start if kind == "loop" else legs[0]
        return Episode(kind, tp.poses[0].copy(), np.asarray(goal_xy, float), np.array(legs), path, shortest, tp.t,
                       tp.poses, tp.v, tp.w)
    raise EpisodeError(f"no valid {kind!r} episode after {tries} tries")
