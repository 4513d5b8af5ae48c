"""``localizers.create("implicit")``: the learned geometry model behind the
:class:`~localizers.base.Localizer` protocol.

Two pose heads (``ImplicitConfig.pose_head``). The default, ``"solver"`` (chosen on the val split, see
:class:`ImplicitConfig`), is described below the regression head's steps. With ``pose_head="regression"`` (the
paper's head) each :meth:`ImplicitLocalizer.update`:

1. resamples the frame to the model's input size (:func:`~localizers.implicit.preprocess.resize_rgbd`)
   and appends it to the frame history (the first windows repeat the first frame);
2. runs the window of the last ``N`` frames through the model;
3. chains the chassis increment ``T_k_{k-1}`` (the previous frame's chassis pose in the current
   chassis, from the chassis head; from the camera head when the checkpoint was trained
   ``--no-odometry``) into the planar trajectory ``T_world_base_k = T_world_base_{k-1} @ inverse(T_k_{k-1})``
   (:mod:`localizers.implicit.odometry`, the chain ``logoplanner`` runs too);
4. reads the mount off the last frame's predicted camera pose (height and pitch, a running mean
   over the run: no calibration is used), and returns
   ``T_world_cam = T_world_base @ T_base_cam``, the planar chassis pose, the goal in the current
   chassis frame and the model's features (``Estimate.info``).

With ``pose_head="solver"`` steps 2-4 are replaced by the solver head (:mod:`localizers.implicit.solver_head`,
:mod:`localizers.implicit.solver_localizer`): each frame's pose from the keyframe's by learned-weight
correspondences and a closed-form solve, the mount fitted to the floor of the first frames (confirmed by three
agreeing fits); the backbone is neither loaded nor run.

World frame: the start chassis frame (x forward, y left, z up, the ground z = 0), as for every
localizer with a mount. The mount passed to :meth:`reset` is ignored unless ``use_given_mount``.

``Estimate.info`` holds ``goal_current`` (the model's goal head, when a goal was set with
:meth:`set_goal`), ``goal_current_geometric`` (the goal moved with the chained pose),
``pose_features`` ``(N, C)``, ``point_features`` ``(N, P, C)``, ``goal_features`` ``(C,)`` (numpy),
``T_L_cam`` ``(N, 4, 4)`` and ``increment`` ``(dx, dy, dtheta)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from localizers.base import ConfigError, Estimate, LocalizerConfig, Status, depth_consistency, make_config
from localizers.implicit.odometry import FrameWindow, PlanarOdometry, previous_chassis
from localizers.implicit.paths import DEFAULT_CHECKPOINT, DEFAULT_SOLVER
from localizers.implicit.solver_localizer import NOMINAL_MOUNT, SolverHeadMixin
from logogeo.lie import SE2
from logogeo.lie.matrix import planar_matrix, rigid_inverse

__all__ = ["ImplicitConfig", "ImplicitLocalizer", "ModelOutputError", "POSE_HEADS", "NOMINAL_MOUNT"]

POSE_HEADS = ("regression", "solver")
"""The values of ``ImplicitConfig.pose_head``."""


class ModelOutputError(RuntimeError):
    """The model returned non-finite poses on the first frame it ran on: its weights are broken.

    Raised by :meth:`ImplicitLocalizer.update` (the one error it raises for a frame), so that a
    broken checkpoint stops the run instead of making every frame LOST."""


@dataclass
class ImplicitConfig(LocalizerConfig):
    """Options of the implicit localizer.

    Attributes:
        checkpoint: path of a ``.safetensors`` checkpoint; empty = the one shipped in the package.
        pose_head: where each frame's chassis increment comes from: ``"regression"`` (the model's chassis
            head over the frame window) or ``"solver"`` (:mod:`localizers.implicit.solver_head`: dense optical
            flow between the previous and the current frame lifted by depth, learned per-correspondence
            weights and a closed-form weighted planar Procrustes refined by a few Gauss-Newton steps). With
            ``"solver"`` the backbone is not run (nor loaded): the mount comes from the first frame's floor
            (``CameraMount.estimate_from_depth``, as the classical trackers do; a frame without a floor is LOST
            until one has it) unless ``use_given_mount``, and ``Estimate.info`` has no model features nor goal
            head. ``"solver"``: chosen on the val split (1000 held-out frame pairs of the training data: 3.13 mm,
            0.057 degrees and 9.1 % per step against the regression head's 6.77 mm, 0.228 degrees and 19.6 % on
            backbone v4; the v5 backbone shipped since gives 1.66 mm, 0.061 degrees, 4.8 %, docs/implicit.md),
            and cheaper per frame, which keeps it the default. ``checkpoint`` is the regression head's backbone: giving
            one without ``pose_head="regression"`` is a :class:`ConfigError`.
        solver_weights: the solver head's weights (``.safetensors``); empty = the shipped
            ``localizers/implicit/solver.safetensors``. Used with ``pose_head="solver"`` only.
        solver_iterations: Gauss-Newton steps after the solver's Procrustes start; -1 = the number the weights
            were trained with (recorded in the file: 3 for the shipped ones). A run-time variant for studies
            (docs/implicit.md, "The three mounts on val"); the default is the weights' own.
        threads: torch CPU threads (0 = leave torch's setting; 1 is fastest on a busy 2-core machine).
        device: where the backbone runs (``pose_head="regression"``; the solver head runs on the CPU, and a
            CUDA device with it is a :class:`ConfigError`): ``"auto"`` (the first CUDA device when torch sees
            one, else the CPU), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``. The frames are resampled on the CPU, the
            window goes to the device, the estimate and ``Estimate.info`` come back as CPU numpy
            arrays. A CUDA device torch does not see is a :class:`ConfigError` (when the localizer
            is made) naming the option and the available devices. ``"auto"``.
        use_given_mount: use the mount given to :meth:`reset` instead of the predicted one.
        features: copy the model's features into ``Estimate.info`` (off saves a little time).
        max_step_translation, max_step_rotation: an increment beyond these is LOST (constant velocity).
        min_depth_consistency: the model has no confidence head, so each increment is checked
            against the depth it was predicted from: the previous frame's depth (at the model's
            input size) is moved by the predicted camera motion (the chained chassis increment seen
            through the predicted mount) into the current frame
            (:func:`~localizers.base.depth_consistency`); an increment under which fewer than this
            fraction of its valid pixels land on a current depth within
            ``depth_consistency_tolerance`` is LOST (a frame from another place). 0 = no check.
            0.3: normal frames measured 0.64-1.0 (lowest 0.636 on 7-Scenes 0-499, 0.85 on the
            embedded home/commercial), the 7-Scenes jump from frame 14 to frame 400 0.088.
        depth_consistency_tolerance: metres, see above. 0.1.
        keyframe_translation, keyframe_rotation: (``pose_head="solver"``) each frame is solved against the
            keyframe, which moves on to the frame that is at least this far from it (metres, radians; either
            threshold): fewer increments are chained. 0 and 0: every good frame is the next one's reference.
            0.08 m and 0.05 rad, chosen on the val split (``python -m localizers.implicit.solver_val``: chassis
            drift 2.39 %/m and 0.433 deg/m against 2.65 and 0.527 frame to frame; 0.1 m / 0.087 rad and beyond
            lose the track, the flow at 80x60 failing over the wider gaps; docs/implicit.md).
        planar, planar_with_estimated_mount: (from :class:`~localizers.base.LocalizerConfig`) this
            localizer chains planar chassis increments, so its poses are planar by construction, with
            the mount it estimates from the model as much as with a given one: both are True and
            setting either to False is a :class:`ConfigError`.
        estimate_mount: (from :class:`~localizers.base.LocalizerConfig`) the mount is always estimated
            unless ``use_given_mount``: read off the model's camera head (``pose_head="regression"``) or
            fitted to the first frame's floor (``pose_head="solver"``). True (the default) is what it does; False
            cannot be honoured and is a :class:`ConfigError`.
    """

    checkpoint: str = ""
    pose_head: str = "solver"
    solver_weights: str = ""
    solver_iterations: int = -1
    threads: int = 1
    device: str = "auto"
    use_given_mount: bool = False
    features: bool = True
    planar_with_estimated_mount: bool = True
    min_depth_consistency: float = 0.3
    depth_consistency_tolerance: float = 0.1
    keyframe_translation: float = 0.08
    keyframe_rotation: float = 0.05

    def validate(self) -> None:
        super().validate()
        if not (self.keyframe_translation >= 0 and self.keyframe_rotation >= 0):
            raise ConfigError(f"keyframe_translation and keyframe_rotation must be >= 0, got "
                              f"{self.keyframe_translation}, {self.keyframe_rotation}")
        if not 0.0 <= self.min_depth_consistency <= 1.0:
            raise ConfigError(f"min_depth_consistency must be in [0, 1], got {self.min_depth_consistency}")
        if not self.depth_consistency_tolerance > 0:
            raise ConfigError(f"depth_consistency_tolerance must be > 0, got {self.depth_consistency_tolerance}")
        if self.threads < 0:
            raise ConfigError(f"threads must be >= 0, got {self.threads}")
        if self.solver_iterations < -1:
            raise ConfigError(f"solver_iterations must be >= 0, or -1 for the weights' own, "
                              f"got {self.solver_iterations}")
        if self.pose_head not in POSE_HEADS:
            raise ConfigError(f"implicit: pose_head must be one of {POSE_HEADS}, got {self.pose_head!r}")
        if self.checkpoint and self.pose_head != "regression":
            raise ConfigError(f"implicit: checkpoint={self.checkpoint!r} is a backbone, which only "
                              f"pose_head='regression' runs; pose_head={self.pose_head!r} would ignore it (pass "
                              "pose_head='regression' to run the backbone)")
        from logogeo.device import check_device

        check_device(self.device, "implicit")
        if self.pose_head == "solver" and self.device not in ("auto", "cpu"):
            raise ConfigError(f"implicit: device={self.device!r} applies to pose_head='regression' (the backbone); "
                              "pose_head='solver' runs on the CPU (numpy and OpenCV)")
        if not self.estimate_mount:
            raise ConfigError("implicit: estimate_mount=False cannot be honoured: the mount is always estimated "
                              "(from the model or the floor; use_given_mount=True uses the mount given to reset)")
        for key in ("planar", "planar_with_estimated_mount"):
            if not getattr(self, key):
                raise ConfigError(f"implicit: {key}=False cannot be honoured: the localizer chains the "
                                  "model's planar chassis increments, so its poses are always planar "
                                  "(with the estimated mount as with a given one)")


class ImplicitLocalizer(SolverHeadMixin):
    """The learned (LoGoPlanner-style) localizer; see the module docstring."""

    name = "implicit"
    Config = ImplicitConfig
    platforms = ("ground-robot",)  # trained on a ground robot's camera: eval.drift warns on other sequences

    @classmethod
    def weights_file(cls, config: dict[str, Any]) -> Path:
        """The checkpoint that ``config`` loads (read without importing torch): the solver head's weights
        with ``pose_head="solver"``."""
        if config.get("pose_head", ImplicitConfig.pose_head) == "solver":
            return Path(config.get("solver_weights") or DEFAULT_SOLVER)
        return Path(config.get("checkpoint") or DEFAULT_CHECKPOINT)

    def __init__(self, config: ImplicitConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        self.config: ImplicitConfig = make_config(ImplicitConfig, config, overrides, owner=self.name)  # type: ignore[assignment]
        self.camera = None
        self.mount = None
        self._goal_start: np.ndarray | None = None
        if self.config.pose_head == "solver":  # no backbone: numpy and OpenCV per frame
            from localizers.implicit.solver_head import SolverHead

            its = self.config.solver_iterations
            self.solver = SolverHead(self.config.solver_weights or None, self.config.threads,
                                     iterations=None if its < 0 else its)
            self.model, self.meta = None, self.solver.meta
            self._size = (self.solver.width, self.solver.height)
            self.trajectory = self._solver_trajectory  # a smoother of its warm-up (eval.drift measures it)
            return
        try:
            import torch
        except ImportError:
            raise ConfigError("implicit: pose_head='regression' runs the backbone, which needs torch (pip install "
                              "'logogeo[torch]'); the default pose_head='solver' needs only numpy and OpenCV") from None

        from localizers.implicit.checkpoint import load_model
        from logogeo.device import resolve_device

        if self.config.threads > 0:
            torch.set_num_threads(self.config.threads)
        self.device = resolve_device(self.config.device, self.name)
        self.model, self.meta = load_model(self.config.checkpoint or None, device=str(self.device))
        if self.model.config.window < 2:
            ck = self.config.checkpoint or DEFAULT_CHECKPOINT
            raise ConfigError(f"implicit: checkpoint {ck} is a "
                              "single-frame backbone (window 1, a `logogeo ablate backbone` row): it gives no "
                              "odometry, so it cannot localize")
        self.odometry_head = bool(self.meta.get("heads", {}).get("odometry", True))
        self._size = (self.model.config.width, self.model.config.height)

    # -- protocol -------------------------------------------------------------------------
    def reset(self, camera: Any, mount: Any = None) -> None:
        """Start a run; ``mount`` is ignored unless ``use_given_mount`` (no calibration is needed)."""
        if self.model is None:
            self._reset_solver(camera, mount)
            return
        import torch

        from localizers.implicit.preprocess import ray_grid

        cfg = self.model.config
        self.camera = camera
        self.given_mount = mount
        self._small = camera.resized(cfg.width, cfg.height)
        self._rays = torch.from_numpy(ray_grid(self._small)).to(self.device)
        self._window = FrameWindow(cfg.window)
        self._odometry = PlanarOdometry(self.config.max_step_translation, self.config.max_step_rotation)
        self._poses: list[np.ndarray] = []  # chassis pose of every good frame in the history
        self._mount_sum = np.zeros(2)
        self._mount_n = 0
        self._lost = False
        self._outputs_checked = False  # the first model run checks that the outputs are finite
        self.mount = mount if (self.config.use_given_mount and mount is not None) else None

    def set_goal(self, goal_start: Any) -> None:
        """The navigation goal ``(x, y)`` in the start chassis frame (None clears it)."""
        self._goal_start = None if goal_start is None else np.asarray(goal_start, float).reshape(2)

    def update(self, frame: Any) -> Estimate:
        """Localize one frame (never raises on bad frame data: a LOST status instead)."""
        t0 = time.perf_counter()
        if self.camera is None:
            raise RuntimeError("ImplicitLocalizer.update() called before reset(camera, mount)")
        if self.model is None:
            return self._update_solver(frame, t0)
        import torch

        info: dict[str, Any] = {}
        pushed = False
        try:
            rgb, depth = self._prepare(frame)
            first = len(self._window) == 0
            r, d = self._window.push(rgb, depth)
            pushed = not first
            goal_in = None
            if self._goal_start is not None and self._poses:
                # the goal in the chassis frame of the window's first frame (from the chained poses)
                k0 = max(0, len(self._poses) - (self.model.config.window - 1))
                p0 = self._poses[k0] if not first else self._odometry.pose
                goal_in = self._odometry.goal_in(self._goal_start, p0)
            dev = self.device
            with torch.inference_mode():
                out = self.model(r.to(dev), d.to(dev), self._rays,
                                 None if goal_in is None else torch.tensor(goal_in[None], dtype=torch.float32).to(dev),
                                 points=False)  # poses and features only: the point maps are not read here
            if not self._outputs_checked:
                self._check_outputs(out)
            T_L_cam = out["T_L_cam"][0].double().cpu().numpy()
            if first:
                inc = np.zeros(3)
            else:
                previous = previous_chassis(out, self.odometry_head)[0].double().cpu().numpy()
                inc = self._odometry.increment(previous)
                if not self._odometry.plausible(inc):
                    raise ValueError(f"implausible increment {inc}")
                if self.config.min_depth_consistency > 0:
                    self._check_consistency(previous, T_L_cam[-1], self._window.frames[-2][1],
                                            self._window.frames[-1][1], info)
            self._odometry.advance(inc)
            self._update_mount(T_L_cam[-1])
            if goal_in is not None:
                info["goal_current"] = out["goal"][0].double().cpu().numpy()
            if self.config.features:
                info["pose_features"] = out["pose_features"][0].cpu().numpy()
                info["point_features"] = out["point_features"][0].cpu().numpy()
                info["goal_features"] = out["goal_features"][0].cpu().numpy()
            info["T_L_cam"] = T_L_cam
            info["increment"] = inc
            status = self._tracked()
        except ModelOutputError:
            raise
        except Exception as exc:  # a bad frame never stops the run: constant velocity
            if pushed:  # a rejected frame is not the reference of the next one
                self._window.pop()
            status = self._lose(exc, info)
        return self._finish(frame, status, t0, info)

    def _tracked(self) -> Status:
        """The status of a frame that gave an increment: RECOVERED after LOST frames, else TRACKING."""
        status = Status.RECOVERED if self._lost else Status.TRACKING
        self._lost = False
        return status

    def _lose(self, exc: Exception, info: dict[str, Any]) -> Status:
        """A frame without an increment: LOST, the pose moves on at constant velocity."""
        info["reason"] = f"{type(exc).__name__}: {exc}"
        self._odometry.coast()
        self._lost = True
        return Status.LOST

    def _finish(self, frame: Any, status: Status, t0: float, info: dict[str, Any]) -> Estimate:
        """Record the frame's chained pose and make its :class:`Estimate`."""
        self._poses.append(self._odometry.pose.copy())
        if self._goal_start is not None:
            info["goal_current_geometric"] = self._odometry.goal_in(self._goal_start)
        est = self._estimate(frame, status, time.perf_counter() - t0, info)
        if self.model is None:  # the solver head keeps its camera poses for trajectory()
            self._cameras.append(est.T_world_cam)
        return est

    # -- helpers --------------------------------------------------------------------------
    def _check_outputs(self, out: dict[str, Any]) -> None:
        """Raise :class:`ModelOutputError` when the pose outputs of the first model run are not finite."""
        import torch

        bad = [k for k in ("T_L_cam", "chassis") if not bool(torch.isfinite(out[k]).all())]
        if bad:
            raise ModelOutputError(
                f"implicit: the model of checkpoint {self.config.checkpoint or DEFAULT_CHECKPOINT} returned non-finite "
                f"{' and '.join(bad)} on the first frame: its weights are broken (retrain it or use another "
                "checkpoint)")
        self._outputs_checked = True

    def _check_consistency(self, previous: np.ndarray, T_base_cam: np.ndarray, d_prev: np.ndarray,
                           d_cur: np.ndarray, info: dict[str, Any]) -> None:
        """Raise ValueError when the predicted motion (``previous``: ``T_k_{k-1}``) does not move the previous
        frame's depth ``d_prev`` onto the current one ``d_cur`` (see ``ImplicitConfig.min_depth_consistency``)."""
        T_cur_prev = rigid_inverse(T_base_cam) @ planar_matrix(previous) @ T_base_cam
        c = depth_consistency(self._small, d_prev, d_cur, T_cur_prev, self.config.depth_consistency_tolerance)
        info["depth_consistency"] = c
        if not c >= self.config.min_depth_consistency:
            raise ValueError(f"depth consistency {c:.2f} < min_depth_consistency {self.config.min_depth_consistency}: "
                             "the predicted motion does not explain the frame")

    def _prepare(self, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        from localizers.implicit.preprocess import resize_rgbd

        depth = np.asarray(getattr(frame, "depth", None), dtype=np.float32)
        rgb = np.asarray(getattr(frame, "rgb", None))
        if depth.ndim != 2 or rgb.shape[:2] != depth.shape or depth.shape != (self.camera.height, self.camera.width):
            raise ValueError(f"frame images {rgb.shape}/{depth.shape} do not match the camera")
        good = np.isfinite(depth) & (depth > 0)
        if good.mean() < max(self.config.min_valid_fraction, 1e-9):
            raise ValueError(f"only {int(good.sum())} valid depth pixels")
        return resize_rgbd(rgb, depth, *self._size)

    def _update_mount(self, T_base_cam: np.ndarray) -> None:
        if self.config.use_given_mount and self.given_mount is not None:
            return
        from logogeo.mount import CameraMount

        h = float(T_base_cam[2, 3])
        pitch = float(np.arcsin(np.clip(-T_base_cam[2, 2], -1.0, 1.0)))  # z_c = (cos p, 0, -sin p)
        if not (math.isfinite(h) and math.isfinite(pitch)):
            return
        self._mount_sum += (h, pitch)
        self._mount_n += 1
        h, pitch = self._mount_sum / self._mount_n
        if h <= 0.0:  # a camera at or below the ground is no mount: keep the previous estimate
            return
        self.mount = CameraMount(height=float(h), pitch=float(np.clip(pitch, -1.5, 1.5)))

    def _estimate(self, frame: Any, status: Status, seconds: float, info: dict[str, Any]) -> Estimate:
        from logogeo.lie import SE3

        planar = SE2.from_xytheta(*self._odometry.pose)  # T_world_base (x, y, yaw)
        T_world_base = SE3.from_planar(planar)
        mount = self.mount
        if mount is None:  # before the solver head's mount is confirmed: its last floor fit, if any
            mount = self._provisional_mount()
        return Estimate(
            T_world_cam=mount.camera_from_base(T_world_base),
            status=status,
            seconds=float(seconds),
            T_world_base=T_world_base,
            planar=planar,
            mount=mount,
            mount_estimated=not (self.config.use_given_mount and self.given_mount is not None),
            index=int(getattr(frame, "index", -1)),
            timestamp=float(getattr(frame, "timestamp", math.nan)),
            info=info,
        )

    def __repr__(self) -> str:
        return f"ImplicitLocalizer({self.config!r})"
