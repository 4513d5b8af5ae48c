"""Pure pursuit: unicycle commands ``(v, w)`` that follow a plan's first waypoints.

The plan's waypoints are SE2 poses in the current chassis frame (robot at the origin facing +x).
The controller picks the *carrot*, the first waypoint at least ``lookahead`` metres along the path
(or the last one), and steers on the arc through it: curvature ``kappa = 2 y / d^2``. The speed is
the largest under ``v_max`` that keeps ``|w| = |v kappa|`` within the turning limit, slowed down
near the end of the plan (``v <= slow_gain * remaining``) and, by ``cos(bearing)``, on sharp bearings
(the turning rate is kept, so the robot turns onto the path faster than the arc would). When the carrot's
bearing exceeds ``turn_in_place`` radians the robot turns at full rate; it creeps forward at
``creep`` m/s meanwhile (a tight arc: turning purely on the spot for 3 s counts as stuck, and the
turning rate is limited to about 30 degrees per second) only when the plan itself goes ahead,
i.e. the waypoint ``creep_check`` metres along it lies at least half that distance in front of the
robot; otherwise it turns on the spot, which is always safe for a cylindrical robot. A plan whose waypoints all
sit at the origin (a turn in place) turns towards the last waypoint's heading; a plan with a
single waypoint at the origin (goal reached, nothing to do) stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from logogeo.lie.matrix import wrap_angle

__all__ = ["PurePursuitConfig", "PurePursuit"]


@dataclass(frozen=True)
class PurePursuitConfig:
    """Pure-pursuit gains and limits.

    Attributes:
        lookahead: carrot distance along the plan, metres (shorter cuts fewer corners). 0.35.
        v_max: top speed, m/s (the world's limit). 0.5.
        w_max: turning-rate limit, rad/s (keep it at the world's ``Limits.w_eff``: photometric
            odometry breaks beyond a few degrees per frame). 0.5.
        turn_in_place: carrot bearing beyond which the robot turns at full rate, radians. 1.2.
        creep: forward speed while turning at full rate, m/s (0: on the spot). 0.06.
        creep_check: distance along the plan that must lie ahead for creeping, metres. 0.3.
        slow_gain: speed cap per metre of plan left (stops smoothly at the plan's end), 1/s. 0.8.
        min_speed: the slowest forward speed while the plan goes on, m/s. 0.05.
    """

    lookahead: float = 0.35
    v_max: float = 0.5
    w_max: float = 0.5
    turn_in_place: float = 1.2
    creep: float = 0.06
    creep_check: float = 0.3
    slow_gain: float = 0.8
    min_speed: float = 0.05


class PurePursuit:
    """Follows a plan's first waypoints with a unicycle command (see the module docstring)."""

    def __init__(self, config: PurePursuitConfig = PurePursuitConfig()) -> None:
        self.config = config

    def command(self, waypoints: np.ndarray) -> tuple[float, float]:
        """``(v, w)`` in m/s and rad/s for ``(N, 3)`` waypoints in the current chassis frame."""
        c = self.config
        wp = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        xy = wp[:, :2]
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        remaining = float(seg.sum()) + float(np.hypot(*xy[0]))
        if remaining < 1e-3:  # no translation: turn in place towards the last heading, or stop
            dth = wrap_angle(float(wp[-1, 2]))
            if abs(dth) < 1e-3:
                return 0.0, 0.0
            return 0.0, float(math.copysign(c.w_max, dth))
        s = np.concatenate([[0.0], np.cumsum(seg)])
        k = int(np.searchsorted(s, c.lookahead))
        carrot = xy[min(k, len(xy) - 1)]
        d = float(np.hypot(*carrot))
        if d < 1e-6:
            return 0.0, 0.0
        bearing = math.atan2(carrot[1], carrot[0])
        if abs(bearing) > c.turn_in_place:
            ahead = xy[min(int(np.searchsorted(s, c.creep_check)), len(xy) - 1)]
            v = min(c.creep, c.slow_gain * remaining) if ahead[0] >= 0.5 * c.creep_check else 0.0
            return float(v), float(math.copysign(c.w_max, bearing))
        kappa = 2.0 * carrot[1] / (d * d)
        v = min(c.v_max, max(c.slow_gain * remaining, c.min_speed))
        w = float(np.clip(v * kappa, -c.w_max, c.w_max))
        if abs(kappa) > 1e-9:
            v = min(v, c.w_max / abs(kappa))
        v *= max(math.cos(bearing), 0.3)  # slow down (not the turn) while the heading is off
        return float(v), w
