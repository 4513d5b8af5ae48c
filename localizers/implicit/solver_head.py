"""The solver head at inference: one frame pair in, the chassis increment out (numpy and OpenCV only).

:class:`SolverHead` loads the correspondence weights (``solver.safetensors``,
:func:`~localizers.implicit.solver.load_solver`); per frame, :meth:`SolverHead.inputs` turns a resampled frame
into the solver's inputs (grey image, depth, gradient) and :meth:`SolverHead.increment` solves the increment
``T_{k-1}_k`` (x, y, yaw) from the previous frame's inputs to the current ones
(:func:`~localizers.implicit.solver.solve`), raising ValueError for a pair it cannot solve (too few
correspondences, too few of them carrying the weight, a non-finite or diverged state) so that the localizer
makes the frame LOST; :meth:`SolverHead.chain` chains the increments over a list of frames. :class:`FloorMount`
is the mount from the floor of the first frames. :class:`~localizers.implicit.ImplicitLocalizer` runs both with
``pose_head="solver"``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from localizers.implicit.paths import DEFAULT_SOLVER
from localizers.implicit.solver import correspondences, flow_engine, frame_inputs, load_cv2, load_solver, solve
from logogeo.lie.matrix import rigid_inverse

__all__ = ["SolverHead", "FloorMount"]


class SolverHead:
    """The learned-weight correspondence solver of one run.

    Args:
        path: the weights file; empty or None = the shipped ``localizers/implicit/solver.safetensors``.
        threads: OpenCV threads (0 = leave OpenCV's setting).
        iterations: Gauss-Newton steps after the Procrustes start instead of the file's (None: the file's).
    """

    def __init__(self, path: str | Path | None = None, threads: int = 0, iterations: int | None = None) -> None:
        from dataclasses import replace

        self.path = Path(path) if path else DEFAULT_SOLVER
        self.weights, self.settings, self.meta = load_solver(self.path)
        if iterations is not None:
            self.settings = replace(self.settings, iterations=int(iterations))
        size = self.meta.get("size", [80, 60])
        self.width, self.height = int(size[0]), int(size[1])
        if threads > 0:
            load_cv2().setNumThreads(int(threads))
        self.engine = flow_engine(self.settings.preset, self.settings.finest_scale)

    @staticmethod
    def inputs(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The solver's inputs of one frame at the head's size (:func:`~localizers.implicit.solver.frame_inputs`)."""
        return frame_inputs(rgb, depth)

    def increment(self, previous: tuple[np.ndarray, ...], current: tuple[np.ndarray, ...], camera: Any,
                  T_base_cam: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """``(T_{k-1}_k as (x, y, yaw), diagnostics)`` from the previous frame's inputs to the current ones.

        ``camera`` is the :class:`~logogeo.camera.PinholeCamera` of the inputs, ``T_base_cam`` the mount (4x4).
        Raises ValueError when the pair cannot be solved."""
        s = self.settings
        if previous[1].shape != current[1].shape or current[1].shape != (camera.height, camera.width):
            raise ValueError(f"solver inputs {previous[1].shape}/{current[1].shape} do not match the camera "
                             f"{(camera.height, camera.width)}")
        corr = correspondences(previous, current, camera, T_base_cam, s, self.engine)
        if len(corr) < s.min_points:
            raise ValueError(f"only {len(corr)} correspondences (min_points {s.min_points})")
        batch = {"points0": corr.points0, "points1": corr.points1, "has1": corr.has1.astype(np.float64),
                 "target": corr.target, "static": corr.static, "mask": np.ones(len(corr))}
        states, w = solve(batch, rigid_inverse(T_base_cam), self.weights, s, float(camera.fx))
        x = states[-1]
        if not np.all(np.isfinite(x)) or not np.all(np.isfinite(w)):
            raise ValueError("the solve gave a non-finite increment")
        total = float(w.sum())
        n_eff = total**2 / max(float((w * w).sum()), 1e-300)  # the weights' scale does not matter to the solve
        if n_eff < s.min_points / 3:
            raise ValueError(f"{n_eff:.1f} effective correspondences < {s.min_points / 3:.1f}: no reliable match")
        if np.max(np.abs(x[3:])) > 0.1:  # a camera shake of more than 6 degrees: the solve diverged
            raise ValueError(f"the solve diverged (camera pitch/roll {np.degrees(x[3:])} deg)")
        info = {"correspondences": len(corr), "weight_sum": total, "effective_correspondences": n_eff,
                "shake_deg": np.degrees(x[3:]).copy()}
        return np.asarray(x[:3], dtype=np.float64).copy(), info

    def chain(self, frames: list[tuple[np.ndarray, ...]], camera: Any,
              T_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(T_0_i for every frame i as an (n + 1, 3) array, the last increment)`` (x, y, yaw) over the solver
        inputs ``frames[0..n]``: each frame is solved against the last one that was solved; a frame whose pair
        fails keeps the pose of that one (zeros when none could be solved)."""
        from logogeo.lie.matrix import xytheta_compose

        poses, last, ref = [np.zeros(3)], np.zeros(3), frames[0]
        for cur in frames[1:]:
            try:
                inc, _ = self.increment(ref, cur, camera, T_base_cam)
            except ValueError:
                poses.append(poses[-1])
                continue
            poses.append(xytheta_compose(poses[-1], inc))
            last, ref = inc, cur
        return np.asarray(poses), last


class FloorMount:
    """The mount from the floor of the first frames, confirmed by agreement.

    Each frame's depth gets a floor fit (``CameraMount.estimate_from_depth`` with the floor's normal within
    ``max_tilt`` of the camera's up, 40 degrees: the mounts of the training data pitch down by at most 33); the
    mount is the mean of the first ``agree`` consecutive fits whose heights and pitches lie within ``height_tol``
    (2 cm) and ``pitch_tol`` (1 degree) of each other. A single frame is not trusted: facing a wall, the first
    frames of a default sequence fit planes 0.3 m and 15 degrees off the floor, each of them far from the next.
    Nor is a thin strip: a fit holding less than ``min_fraction`` (15 %) of the lower image half's points is
    no floor. Facing a wall with a sliver of floor in a corner (home_s001_e00 of the default sequences), the
    plane along the walls' bottom edges holds 5-7 % of them and agrees with itself from frame to frame (0.29 m
    and 16 degrees off); every floor of the default sequences holds 41-100 %.
    """

    def __init__(self, camera: Any, agree: int = 3, height_tol: float = 0.02, pitch_tol: float = math.radians(1.0),
                 max_tilt: float = math.radians(40.0), min_fraction: float = 0.15) -> None:
        self.camera, self.agree = camera, int(agree)
        self.height_tol, self.pitch_tol, self.max_tilt = float(height_tol), float(pitch_tol), float(max_tilt)
        self.min_fraction = float(min_fraction)
        self.fits: list[Any] = []
        self.latest: Any = None  # the last frame's fit (None before one): a provisional mount

    def add(self, depth: np.ndarray) -> Any:
        """Fit this frame's floor; the confirmed :class:`~logogeo.mount.CameraMount`, or None (not yet)."""
        from logogeo.mount import CameraMount

        depth = np.asarray(depth, dtype=np.float32)
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0.0)).astype(np.float32)
        try:
            fit = CameraMount.estimate_from_depth(depth, self.camera, rng=np.random.default_rng(0),
                                                  max_tilt=self.max_tilt, min_inlier_fraction=self.min_fraction)
        except ValueError:
            fit = None
        self.fits = [*self.fits, fit][-self.agree:]
        self.latest = fit or self.latest
        if len(self.fits) < self.agree or any(f is None for f in self.fits):
            return None
        h = np.array([f.height for f in self.fits])
        p = np.array([f.pitch for f in self.fits])
        if np.ptp(h) > self.height_tol or np.ptp(p) > self.pitch_tol:
            return None
        return CameraMount(height=float(h.mean()), pitch=float(p.mean()))
