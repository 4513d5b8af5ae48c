"""The oracle: ground truth re-expressed in the localizer's world frame.

``T_world_cam_k = T_world_odom @ inverse(G_ref) @ G_k`` where ``G_k`` is the true camera pose of
frame k and ``G_ref`` the ground truth of the first good frame; so the oracle's world frame follows
the same rule as every localizer (start chassis frame with a mount, first camera frame without
one). A frame without ground truth is LOST (constant-velocity prediction). Depth is not needed
(``needs_depth = False``), except to estimate a missing mount.

The oracle is a :class:`~localizers.base.PrivilegedLocalizer`: experiments tell it ``G_k`` with
``set_truth`` (through :func:`localizers.base.feed`) and hand it the GT-free frame like everyone
else. Called directly without ``set_truth``, it reads ``frame.T_world_cam`` (a dataset's frames).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from localizers.base import LocalizerConfig, RegistrationFailed, TrackingLocalizer
from logogeo.lie.matrix import rigid_inverse

if TYPE_CHECKING:  # pragma: no cover
    from localizers.base import Estimate
    from logogeo.lie import SE3

__all__ = ["OracleConfig", "OracleLocalizer", "frame_pose"]


@dataclass
class OracleConfig(LocalizerConfig):
    """The oracle has only the shared options (see :class:`~localizers.base.LocalizerConfig`).

    ``max_step_translation`` / ``max_step_rotation`` default to effectively unlimited and
    ``planar`` to False here: ground truth is never rejected as a jump nor projected.
    """

    max_step_translation: float = 1e9
    max_step_rotation: float = 1e9
    planar: bool = False


def frame_pose(frame: Any, missing: str, truth: SE3 | None = None) -> np.ndarray:
    """The true ``T_world_cam`` (``truth``, else the frame's) as a 4x4 float64 matrix.

    Raises :class:`RegistrationFailed` with ``missing`` when there is none or it is not finite,
    ValueError when it is not a single pose.
    """
    T = truth if truth is not None else getattr(frame, "T_world_cam", None)
    if T is None:
        raise RegistrationFailed(missing)
    M = np.asarray(T.as_matrix(), dtype=np.float64)
    if M.shape != (4, 4):
        raise ValueError(f"expected a single 4x4 pose, got shape {M.shape}")
    if not np.isfinite(M).all():
        raise RegistrationFailed("ground-truth pose is not finite")
    return M


class OracleLocalizer(TrackingLocalizer):
    """Ground truth as a localizer: the upper bound every other localizer is compared against."""

    name = "oracle"
    Config = OracleConfig
    needs_depth = False
    privileged: ClassVar[bool] = True
    _truth: SE3 | None = None

    def set_truth(self, T_world_cam: SE3 | None) -> None:
        """The true camera pose of the frame the next :meth:`update` gets (see the module docstring)."""
        self._truth = T_world_cam

    def update(self, frame: Any) -> Estimate:
        try:
            return super().update(frame)
        finally:
            self._truth = None  # the truth of one frame is never used for the next

    def _ground_truth(self, frame: Any) -> np.ndarray:
        return frame_pose(frame, "frame has no ground-truth pose (T_world_cam is None)", self._truth)

    def _reset(self) -> None:
        self._inv_ref: np.ndarray | None = None

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        self._inv_ref = rigid_inverse(self._ground_truth(frame))

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        return self._inv_ref @ self._ground_truth(frame)
