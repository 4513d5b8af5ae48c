"""Dead reckoning: integrated noisy wheel odometry, a floor for every other localizer to beat.

Where the odometry comes from
-----------------------------
- Recorded odometry is integrated as is (no extra noise): either a table handed over with
  :meth:`DeadReckoningLocalizer.set_odometry` after ``reset`` (the simulator's sidecar
  ``sequence.meta["odometry"]``, ``(N-1, 3)`` rows ``(dx, dy, dtheta)`` from frame ``i`` to
  ``i + 1`` in frame ``i``'s chassis frame; increments over a LOST gap are composed), or a
  per-frame ``frame.odometry`` attribute (the increment since the previous frame, an
  :class:`~logogeo.lie.SE2` or ``(dx, dy, dtheta)``). Both need a mount.
- Otherwise the increments are simulated from ground truth: the oracle's relative motion,
  corrupted by seeded noise. With a mount the increment is the planar chassis motion
  ``(dx, dy, dtheta)`` between consecutive ground-truth chassis poses; without a mount (a
  hand-held camera) it is the 6-DoF relative camera motion.

Noise model (a random walk, so the drift does not depend on the frame rate): for an increment
of length ``d`` metres and rotation ``|dtheta|`` radians,

- translation: ``d * (1 + scale_error)`` plus Gaussian noise with std
  ``trans_noise_per_m * sqrt(d)`` per axis (the std after 1 m of travel is ``trans_noise_per_m``);
- rotation: plus Gaussian noise with std ``rot_noise_per_rad * sqrt(|dtheta|) +
  rot_noise_per_m * sqrt(d)`` (per axis without a mount), and a systematic yaw drift of
  ``yaw_drift_per_m * d``.

Everything is deterministic for a given ``seed`` (reset restarts the random stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from localizers.base import LocalizerConfig, RegistrationFailed, TrackingLocalizer
from localizers.oracle import frame_pose
from logogeo.config import check_min
from logogeo.lie import SO3
from logogeo.lie.matrix import planar_matrix, planar_of, rigid_inverse, rotation_angle

__all__ = ["DeadReckoningConfig", "DeadReckoningLocalizer", "perturb_increment"]


@dataclass
class DeadReckoningConfig(LocalizerConfig):
    """Noise of the simulated wheel odometry (ignored when frames carry ``odometry``).

    Attributes:
        trans_noise_per_m: translation random walk, std in metres after 1 m of travel. 0.02.
        rot_noise_per_rad: rotation random walk, std in radians after 1 rad of turning. 0.02.
        rot_noise_per_m: rotation random walk from travel, std in radians after 1 m. 0.005.
        scale_error: systematic odometry scale error (0.01 = distances read 1 % long). 0.01.
        yaw_drift_per_m: systematic yaw drift in radians per metre travelled. 0.0.
        seed: seed of the noise generator. 0.
    """

    trans_noise_per_m: float = 0.02
    rot_noise_per_rad: float = 0.02
    rot_noise_per_m: float = 0.005
    scale_error: float = 0.01
    yaw_drift_per_m: float = 0.0
    seed: int = 0
    max_step_translation: float = 1e9
    max_step_rotation: float = 1e9
    planar: bool = False  # the odometry is planar already

    def validate(self) -> None:
        super().validate()
        check_min(self, 0, "trans_noise_per_m", "rot_noise_per_rad", "rot_noise_per_m")


def perturb_increment(T_rel: np.ndarray, cfg: DeadReckoningConfig, rng: np.random.Generator,
                      planar: bool) -> np.ndarray:
    """Corrupt one relative motion (4x4) with the noise model of :class:`DeadReckoningConfig`."""
    if planar:
        dx, dy, dth = (float(v) for v in planar_of(T_rel))
        d = math.hypot(dx, dy)
        s_t = cfg.trans_noise_per_m * math.sqrt(d)
        s_r = cfg.rot_noise_per_rad * math.sqrt(abs(dth)) + cfg.rot_noise_per_m * math.sqrt(d)
        n = rng.standard_normal(3)
        return planar_matrix(
            dx * (1 + cfg.scale_error) + s_t * n[0],
            dy * (1 + cfg.scale_error) + s_t * n[1],
            dth + cfg.yaw_drift_per_m * d + s_r * n[2],
        )
    t = T_rel[:3, 3]
    d = float(np.linalg.norm(t))
    ang = float(rotation_angle(T_rel))
    s_t = cfg.trans_noise_per_m * math.sqrt(d)
    s_r = cfg.rot_noise_per_rad * math.sqrt(ang) + cfg.rot_noise_per_m * math.sqrt(d)
    n = rng.standard_normal(6)
    out = np.eye(4)
    rotvec = s_r * n[3:] + np.array([0, cfg.yaw_drift_per_m * d, 0])
    out[:3, :3] = np.asarray(SO3.from_rotvec(rotvec).as_matrix()) @ T_rel[:3, :3]
    out[:3, 3] = t * (1 + cfg.scale_error) + s_t * n[:3]
    return out


def _odometry_increment(odo: Any) -> np.ndarray:
    if hasattr(odo, "xytheta"):
        odo = odo.xytheta
    a = np.asarray(odo, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise RegistrationFailed(f"frame.odometry must be a finite (dx, dy, dtheta), got {odo!r}")
    return planar_matrix(a)


class DeadReckoningLocalizer(TrackingLocalizer):
    """Integrates wheel odometry (recorded, or simulated from ground truth plus seeded noise)."""

    name = "dead-reckoning"
    Config = DeadReckoningConfig
    needs_depth = False

    def set_odometry(self, increments: Any) -> None:
        """Use recorded wheel odometry: ``(N-1, 3)`` rows ``(dx, dy, dtheta)``, row ``i`` being the
        chassis motion from frame index ``i`` to ``i + 1`` (call after :meth:`reset`)."""
        a = np.asarray(increments, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"odometry must have shape (N-1, 3), got {a.shape}")
        self._table = a

    def _reset(self) -> None:
        self._table: np.ndarray | None = None
        self._last_index: int | None = None
        self._rng = np.random.default_rng(self.config.seed)
        self._last_gt: np.ndarray | None = None  # last ground-truth chassis (or camera) pose
        self._pose: np.ndarray = np.eye(4)  # integrated chassis pose in the world (or T_odom_cam)

    # the integrated quantity: the chassis in the world with a mount, the camera in odom without
    def _gt(self, frame: Any) -> np.ndarray:
        M = frame_pose(frame, "no odometry and no ground truth on this frame")
        if self.mount is not None:
            M = M @ self.T_cam_base
        return M

    def _to_odom_cam(self) -> np.ndarray:
        if self.mount is None:
            return self._pose
        return rigid_inverse(self.T_world_odom) @ self._pose @ self.T_base_cam

    def _recorded(self, frame: Any) -> bool:
        if self.mount is None:
            return False
        return self._table is not None or getattr(frame, "odometry", None) is not None

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        self._pose = np.eye(4)
        self._last_index = int(getattr(frame, "index", 0))
        if not self._recorded(frame):
            self._last_gt = self._gt(frame)

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        odo = getattr(frame, "odometry", None)
        index = int(getattr(frame, "index", 0))
        if self._table is not None and self.mount is not None:
            lo, hi = self._last_index, index
            if lo is None or not 0 <= lo < hi <= len(self._table):
                raise RegistrationFailed(f"no recorded odometry from frame {lo} to frame {hi}")
            inc = np.eye(4)
            for row in self._table[lo:hi]:
                inc = inc @ _odometry_increment(row)
            self._last_index = index
        elif odo is not None and self.mount is not None:
            inc = _odometry_increment(odo)
        else:
            gt = self._gt(frame)
            if self._last_gt is None:
                self._last_gt = gt
            rel = rigid_inverse(self._last_gt) @ gt
            self._last_gt = gt
            inc = perturb_increment(rel, self.config, self._rng, planar=self.mount is not None)
        self._pose = self._pose @ inc
        return self._to_odom_cam()
