"""The implicit localizer's steps with the solver head (``pose_head="solver"``, the default).

:class:`SolverHeadMixin` holds the :class:`~localizers.implicit.localizer.ImplicitLocalizer` methods that run the
solver head (:mod:`localizers.implicit.solver_head`): the reset, the per-frame update (the floor mount's warm-up,
the keyframe solve, the checks), the warm-up's revision and the final trajectory. The shared per-frame steps
(``_prepare``, ``_check_consistency``, ``_tracked``, ``_lose``, ``_finish``, ``_estimate``) and the config are the
localizer's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from localizers.base import Estimate
from localizers.implicit.odometry import PlanarOdometry
from logogeo.lie import SE2
from logogeo.lie.matrix import xytheta_inverse

__all__ = ["SolverHeadMixin", "NOMINAL_MOUNT"]

NOMINAL_MOUNT = (0.5, 0.0)
"""(height m, pitch rad) that the solver head assumes before it has seen a floor: a prior, not a calibration
(the middle of the benchmark's height range, level)."""


class SolverHeadMixin:
    """The solver head's part of :class:`~localizers.implicit.localizer.ImplicitLocalizer` (see the module
    docstring); the attributes it uses (``config``, ``solver``, ``_size``, ``_odometry``, ...) are the localizer's."""

    config: Any
    solver: Any
    mount: Any
    _size: tuple[int, int]
    _poses: list[np.ndarray]

    def _reset_solver(self, camera: Any, mount: Any) -> None:
        from localizers.implicit.solver_head import FloorMount

        self.camera = camera
        self.given_mount = mount
        self._small = camera.resized(*self._size)
        self._odometry = PlanarOdometry(self.config.max_step_translation, self.config.max_step_rotation)
        self._poses = []
        self._lost = False
        self._key: tuple[np.ndarray, ...] | None = None  # the keyframe's solver inputs
        self._key_pose = np.zeros(3)  # and its chassis pose
        self._warmup: list[tuple[np.ndarray, ...]] = []  # the frames seen before the mount was confirmed
        self._warmup_at: list[int] = []  # their indices in self._poses
        self._cameras: list[Any] = []  # every frame's T_world_cam, the warm-up frames revised (trajectory())
        self._floor = FloorMount(camera)
        self.mount = mount if (self.config.use_given_mount and mount is not None) else None

    def _update_solver(self, frame: Any, t0: float) -> Estimate:
        """:meth:`update` with the solver head: this frame solved against the keyframe (:meth:`_solve_from_key`).

        Until the floor of the first frames confirms a mount (:class:`~localizers.implicit.solver_head.FloorMount`)
        the frames are LOST at provisional poses (:meth:`_provisional_step`); the frame that confirms it is placed
        by chaining the increments over those frames (so the motion made meanwhile is not lost), and they are
        re-placed on that chain in :meth:`trajectory` (:meth:`_revise_warmup`)."""
        info: dict[str, Any] = {}
        try:
            rgb, depth = self._prepare(frame)
            current = self.solver.inputs(rgb, depth)
            inc = np.zeros(3)
            if self.mount is None:
                self._warmup.append(current)
                self._warmup_at.append(len(self._poses))
                self.mount = self._floor.add(frame.depth)
                if self.mount is None:
                    self._provisional_step()
                    raise ValueError(f"no mount yet: the floor fits of the last {len(self._floor.fits)} frames "
                                     "do not agree (a provisional pose from the last fit)")
                chained, last = self.solver.chain(self._warmup, self._small, self.mount.matrix_base_cam)
                inc = chained[-1]
                info["warmup_frames"] = len(self._warmup)
                self._revise_warmup(chained)
                self._warmup, self._warmup_at = [], []
                self._odometry.pose = np.zeros(3)  # the chain replaces the provisional poses
                self._key, self._key_pose = current, inc.copy()
            elif self._key is not None:
                inc = last = self._solve_from_key(current, info)
            else:
                last = inc
                self._key, self._key_pose = current, self._odometry.pose + inc
            self._odometry.advance(inc)
            self._odometry.velocity = last
            info["increment"] = inc
            status = self._tracked()
        except Exception as exc:  # a bad frame never stops the run: constant velocity
            status = self._lose(exc, info)
        return self._finish(frame, status, t0, info)

    def _solve_from_key(self, current: tuple[np.ndarray, ...], info: dict[str, Any]) -> np.ndarray:
        """The increment from the last frame's pose to this one's (x, y, yaw), this one solved against the keyframe
        (``ImplicitConfig.keyframe_translation`` / ``keyframe_rotation``; the last good frame when both are 0);
        the frame becomes the keyframe once it is that far from it. ValueError for a pair that cannot be solved."""
        from logogeo.lie.matrix import xytheta_compose

        T_base_cam = self.mount.matrix_base_cam
        rel, solved = self.solver.increment(self._key, current, self._small, T_base_cam)
        info.update(solved)
        pose = xytheta_compose(self._key_pose, rel)
        inc = xytheta_compose(xytheta_inverse(self._odometry.pose), pose)
        if not self._odometry.plausible(inc):
            raise ValueError(f"implausible increment {inc}")
        if self.config.min_depth_consistency > 0:
            self._check_consistency(xytheta_inverse(rel), T_base_cam, self._key[1], current[1], info)
        if (math.hypot(rel[0], rel[1]) >= self.config.keyframe_translation
                or abs(rel[2]) >= self.config.keyframe_rotation):
            self._key, self._key_pose = current, pose
        return inc

    def _revise_warmup(self, chained: np.ndarray) -> None:
        """The frames that waited for the mount, placed by the confirmed mount's chain (``chained[j]``: warm-up frame
        ``j`` in the first one's chassis frame, the world) instead of their provisional poses: what
        :meth:`trajectory` returns for them (a frame between them without inputs, a bad one, takes the pose of the
        warm-up frame before it)."""
        from logogeo.lie import SE3

        for j, at in enumerate(self._warmup_at[:-1]):  # the last one is the current frame, not recorded yet
            cam = self.mount.camera_from_base(SE3.from_planar(SE2.from_xytheta(*chained[j])))
            for k in range(at, self._warmup_at[j + 1]):
                self._poses[k] = chained[j].copy()
                self._cameras[k] = cam

    def _solver_trajectory(self) -> Any:
        """Every frame's camera pose ``T_world_cam`` so far (an SE3 batch), the warm-up frames revised.

        With the solver head the localizer is a smoother of its warm-up only: the frames that waited for the floor
        to confirm the mount are returned online at provisional poses (the nominal mount's, see
        :meth:`_provisional_step`) and are re-placed here by the chain under the confirmed mount, as a pose graph's
        final trajectory revises earlier frames after a loop closure (``eval.drift`` measures this trajectory and
        keeps the online one's ATE beside it). Every other frame is its online pose."""
        from logogeo.lie import SE3

        return SE3.stack(self._cameras)

    def _provisional_step(self) -> None:
        """Before the mount is confirmed: the velocity that the LOST frame coasts on is the increment under the
        last floor fit, or under :data:`NOMINAL_MOUNT` before any floor was seen (zero when it cannot be solved),
        so the provisional poses follow the motion; the confirmed mount's chain over these frames replaces them.
        The planar increment does not depend on the mount's height (a shift along the yaw axis), only on its
        pitch: the nominal mount's error is the pitch's."""
        fit = self._provisional_mount()
        self._odometry.velocity = np.zeros(3)
        if len(self._warmup) < 2:
            return
        try:
            inc, _ = self.solver.increment(self._warmup[-2], self._warmup[-1], self._small, fit.matrix_base_cam)
        except ValueError:
            return
        if self._odometry.plausible(inc):
            self._odometry.velocity = inc

    def _provisional_mount(self) -> Any:
        """The mount of a pose before the solver head's mount is confirmed: its last floor fit, else
        :data:`NOMINAL_MOUNT` (also the regression head's before its first estimate, which has no floor fits)."""
        from logogeo.mount import CameraMount

        return getattr(getattr(self, "_floor", None), "latest", None) or CameraMount(*NOMINAL_MOUNT)
