"""``drifted``: the oracle plus a seeded random-walk drift of a chosen strength per metre travelled.

A controlled localizer for the drift sweep (``logogeo navigate --drift-sweep 0,1,2,5,10``): the
pose error grows with the distance travelled, at a strength given in percent, and nothing else
about the localizer changes. Strength 0 is the oracle.

Model (an odometry-like random walk, so heading errors turn into position errors further on):
with a mount, the estimated chassis pose integrates the *true* planar increments, each followed by
a noise increment in the chassis frame,

    E_k = E_{k-1} (+) inverse(B_{k-1}) B_k (+) (n_x, n_y, n_theta),
    n_x, n_y ~ N(0, (sigma_t sqrt(d))^2),  n_theta ~ N(0, (sigma_r sqrt(d))^2),

where ``B_k`` is the true chassis pose, ``d`` the true distance of the step (metres),
``sigma_t = strength_pct / 100 / sqrt(2)`` (so the RMS position error over one metre of travel is
``strength_pct`` percent of it: the RPE-per-metre figure of :func:`logogeo.metrics.drift`) and
``sigma_r = radians(rot_deg_per_pct * strength_pct)`` per square-root metre. The camera pose is
``E_k`` lifted onto the ground plane times the mount: the estimate stays on the ground, yaw-free.
Without a mount the same walk acts on the 6-DoF camera pose (translation noise on all three axes,
rotation noise about all three).

The walk is deterministic for a given ``seed``; :meth:`reset` restarts it. A frame without ground
truth is LOST (as for the oracle). Like the oracle it is a privileged localizer: experiments tell
it the true pose with ``set_truth`` (:func:`localizers.base.feed`), never through the frame.

Registered in :mod:`localizers.base` as ``"drifted"``
(done on import of this module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from localizers.base import ConfigError
from localizers.oracle import OracleConfig, OracleLocalizer
from logogeo.config import check_min
from logogeo.lie import SO3
from logogeo.lie.matrix import flatten, planar_matrix, rigid_inverse

__all__ = ["DriftedConfig", "DriftedLocalizer"]


@dataclass
class DriftedConfig(OracleConfig):
    """Strength of the drift.

    Attributes:
        strength_pct: translation random walk, RMS error in percent of one metre travelled. 1.0.
        rot_deg_per_pct: heading random walk, degrees per square-root metre for each percent of
            strength (10 % -> 2 deg/sqrt(m) with the default). 0.2.
        seed: seed of the walk. 0.
    """

    strength_pct: float = 1.0
    rot_deg_per_pct: float = 0.2
    seed: int = 0

    def validate(self) -> None:
        super().validate()
        if not (self.strength_pct >= 0 and math.isfinite(self.strength_pct)):
            raise ConfigError(f"strength_pct must be a finite number >= 0, got {self.strength_pct}")
        check_min(self, 0, "rot_deg_per_pct")


class DriftedLocalizer(OracleLocalizer):
    """Ground truth with a random-walk drift of ``strength_pct`` percent per metre (see the module docstring)."""

    name = "drifted"
    Config = DriftedConfig

    def _reset(self) -> None:
        super()._reset()
        self._rng = np.random.default_rng(self.config.seed)
        self._prev_true: np.ndarray | None = None  # last true chassis (or odom-camera) pose, 4x4
        self._est = np.eye(4)  # drifted counterpart
        self.travelled = 0.0

    def _true(self, frame: Any) -> np.ndarray:
        """The true chassis pose in the world (with a mount) or the true ``T_odom_cam`` (without)."""
        T_odom_cam = super()._track(frame, None, np.eye(4))
        if self.mount is None:
            return T_odom_cam
        return flatten(self.T_world_odom @ T_odom_cam @ self.T_cam_base)

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        super()._start(frame, depth)
        self._prev_true = self._true(frame)
        self._est = self._prev_true.copy()

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        cur = self._true(frame)
        prev = self._prev_true if self._prev_true is not None else cur
        rel = rigid_inverse(prev) @ cur
        self._prev_true = cur
        d = float(np.linalg.norm(rel[:3, 3]))
        self.travelled += d
        c = self.config
        s_t = c.strength_pct / 100.0 / math.sqrt(2.0) * math.sqrt(d)
        s_r = math.radians(c.rot_deg_per_pct * c.strength_pct) * math.sqrt(d)
        if self.mount is not None:
            n = self._rng.standard_normal(3)
            self._est = self._est @ rel @ planar_matrix(s_t * n[0], s_t * n[1], s_r * n[2])
            return rigid_inverse(self.T_world_odom) @ self._est @ self.T_base_cam
        n = self._rng.standard_normal(6)
        noise = np.eye(4)
        noise[:3, :3] = SO3.from_rotvec(s_r * n[3:]).as_matrix()
        noise[:3, 3] = s_t * n[:3]
        self._est = self._est @ rel @ noise
        return self._est

    def _info(self) -> dict[str, Any]:
        return {"travelled_m": self.travelled}

