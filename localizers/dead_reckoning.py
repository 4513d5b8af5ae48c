"""Dead reckoning: integrated wheel odometry, a floor for every other localizer to beat.

The odometry is the frame's own measurement, :attr:`RGBDFrame.odometry <logogeo.io.RGBDFrame>`: the
base's cumulative wheel-odometry pose ``(x, y, theta)`` (or an :class:`~logogeo.lie.SE2`), as the
simulator's world writes it in the closed loop and the project's reader fills it from a sequence's
recorded increments (sidecar ``odometry``). Dead reckoning adds no noise of its own and never looks
at the ground truth: the noise is the wheel-noise model of :func:`logogeo.sim.noise.noisy_odometry`
that produced the reading (one model for the recorded sequences and the closed loop).

The estimated chassis pose of frame ``k`` is the odometry's motion since the first good frame,
``xytheta_between(odometry_first, odometry_k)``, so a dropped or LOST frame in between loses
nothing. The odometry is planar: it needs a mount (given, or estimated from the first frame's floor)
to place the camera; a frame without odometry (hand-held data, TUM, 7-Scenes) or a run without a
mount is LOST (constant-velocity prediction), and the drift study then reports no figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from localizers.base import LocalizerConfig, RegistrationFailed, TrackingLocalizer
from logogeo.lie.matrix import planar_matrix, rigid_inverse, xytheta_between

__all__ = ["DeadReckoningConfig", "DeadReckoningLocalizer"]


@dataclass
class DeadReckoningConfig(LocalizerConfig):
    """Dead reckoning has only the shared options (see :class:`~localizers.base.LocalizerConfig`).

    Its noise is the wheel odometry's (:class:`logogeo.sim.NoiseSpec` of the world or the generator),
    not an option here. ``max_step_translation`` / ``max_step_rotation`` default to effectively
    unlimited and ``planar`` to False: wheel odometry is planar already and never rejected as a jump.
    """

    max_step_translation: float = 1e9
    max_step_rotation: float = 1e9
    planar: bool = False


def _odometry_pose(frame: Any) -> np.ndarray:
    odo = getattr(frame, "odometry", None)
    if odo is None:
        raise RegistrationFailed("frame has no wheel odometry (frame.odometry is None)")
    if hasattr(odo, "xytheta"):
        odo = odo.xytheta
    a = np.asarray(odo, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise RegistrationFailed(f"frame.odometry must be a finite (x, y, theta), got {odo!r}")
    return a


class DeadReckoningLocalizer(TrackingLocalizer):
    """Integrates the frames' wheel odometry (see the module docstring)."""

    name = "dead-reckoning"
    Config = DeadReckoningConfig
    needs_depth = False
    needs_odometry = True

    def _reset(self) -> None:
        self._first: np.ndarray | None = None  # odometry pose of the first good frame

    def _check(self, frame: Any) -> np.ndarray:
        if self.mount is None:
            raise RegistrationFailed("wheel odometry is planar: dead reckoning needs a mount (given or estimated)")
        return _odometry_pose(frame)

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        self._first = self._check(frame)

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        T_start_base = planar_matrix(xytheta_between(self._first, self._check(frame)))
        return rigid_inverse(self.T_world_odom) @ T_start_base @ self.T_base_cam
