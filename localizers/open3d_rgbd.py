"""Open3D RGB-D odometry, frame to frame (or frame to keyframe), with a constant-velocity guess.

Methods (``Open3DRGBDConfig.method``):

=================  ========  ===============================================================
name               API       what it minimises
=================  ========  ===============================================================
``hybrid``         tensor    photometric + depth (default: the most accurate measured on 7-Scenes)
``intensity``      tensor    photometric error (fastest; more drift on 7-Scenes)
``point-to-plane`` tensor    depth only (ICP on the projective association)
``legacy-color``   legacy    photometric (``RGBDOdometryJacobianFromColorTerm``)
``legacy-hybrid``  legacy    photometric + depth (``RGBDOdometryJacobianFromHybridTerm``)
=================  ========  ===============================================================

The tensor API is about 5x faster on CPU than the legacy one. Depth is passed as float32 metres
with ``depth_scale = 1`` and an explicit ``depth_max``; colour is converted to float32 in [0, 1].
The initial guess is the constant-velocity prediction, which the frame-to-frame photometric
methods need once the camera turns more than a few degrees per frame.

Open3D itself is imported by :mod:`localizers.open3d_common`, the helpers shared with
``localizers.open3d_model`` and the pose graph.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from localizers.base import (
    NO_FLOOR_PRIOR,
    ConfigError,
    LocalizerConfig,
    RegistrationFailed,
    TrackingLocalizer,
    depth_consistency,
)
from localizers.open3d_common import block_mean, check_device, load_open3d, open3d_setup, sample_depth
from localizers.rgbd_pyramid import build_pyramid
from localizers.stream_sync import StreamSync
from logogeo.config import check_min
from logogeo.lie.matrix import orthonormalize, rigid_inverse, rotation_angle

__all__ = ["Open3DRGBDConfig", "Open3DRGBDLocalizer", "METHODS"]

METHODS = ("intensity", "hybrid", "point-to-plane", "legacy-color", "legacy-hybrid")

_LEVEL_FIELDS = ("depth", "intensity", "vertex", "depth_dx", "depth_dy", "intensity_dx", "intensity_dy", "normal")

@dataclass
class Open3DRGBDConfig(LocalizerConfig):
    """Open3D RGB-D odometry options.

    Attributes:
        method: one of :data:`METHODS`. Default ``"hybrid"`` (tensor photometric + depth: the
            most accurate measured, on 7-Scenes and on the embedded world).
        depth_min: depths below this (metres) are ignored. 0.1.
        depth_max: depths beyond this (metres) are ignored (passed to Open3D). 3.0.
        iterations: Gauss-Newton iterations per pyramid level; the number of entries is the number
            of levels. Tensor methods: the first entry runs at the coarsest level, as in Open3D's
            ``RGBDOdometryMultiScale`` (whose loop :meth:`Open3DRGBDLocalizer._multi_scale` keeps);
            legacy methods: Open3D's ``iteration_number_per_pyramid_level``. (10, 5, 3).
        depth_outlier_trunc, depth_huber_delta, intensity_huber_delta: tensor loss parameters
            (Open3D defaults 0.07, 0.05, 0.1; intensity in [0, 1]).
        depth_diff_max: legacy correspondence depth gate in metres. 0.03.
        min_fitness: a registration with a lower fitness is failed (LOST): a frame from another
            place registered to the reference. The fitness is Open3D's for the tensor methods
            (correspondences per pixel of the registered image) and, for the legacy methods (whose
            Python API reports only success), :func:`~localizers.base.depth_consistency` of the
            result (valid pixels whose depth agrees within ``depth_diff_max`` after the motion).
            0.2: normal frames measured 0.35-0.97 (lowest 0.569 on 7-Scenes 0-499 at frame 383,
            0.346 on the embedded home loop, 0.49-0.69 on the other embedded sequences), the
            7-Scenes jump from frame 14 to frame 400 0.048-0.057 (the old 0.05 passed it).
        keyframe_translation, keyframe_rotation: register against a keyframe that is replaced
            once the camera moved more than this many metres / radians from it (or the fitness
            drops below ``keyframe_min_fitness``); 0 and 0 = plain frame to frame. 0.1, 0.1 (the
            hand-held defaults track frame to frame; the figures behind both choices are in
            docs/results.md and docs/handheld.md).
        keyframe_min_fitness: see above. 0.0.
        keyframe_refine: with keyframes, first register the frame to the previous frame (from the
            constant-velocity guess) and start the keyframe registration at that result instead of
            at the guess: two registrations per frame. False (measured in docs/handheld.md).
        sync_streams: never register a frame whose colour or depth repeats the previous frame's
            exactly (a recorder's duplicates of two unsynchronised streams,
            :mod:`localizers.stream_sync`): a repeated depth keeps the previous pose (the same
            depth sample's instant), a stale colour gets the constant-velocity prediction per depth
            sample; neither becomes a reference. False (measured in docs/handheld.md).
        downsample: register images shrunk by this integer factor (block-mean colour, depth
            sampled at block centres, intrinsics from ``camera.resized``): about n^2 times
            cheaper. 0 = automatic, ``max(1, width // 320)``: 2 at 640x480 (as accurate on
            7-Scenes and 2-3x cheaper), 1 at 160x120. 0.
        device: Open3D device for the tensor API. "CPU:0".
        threads: Open3D's CPU thread limit (``open3d.utility.set_max_threads``, process-wide, set
            by :meth:`reset`); 0 = Open3D's default (every core). 1: Open3D's parallel reductions
            (TBB) sum in a different order on every call with more than one thread; with one thread
            and the numpy pyramid (:mod:`localizers.rgbd_pyramid`) a run repeats bit for bit
            (docs/results.md, "Determinism").

    Hand-held platform defaults (:meth:`~localizers.base.LocalizerConfig.platform_defaults`):
    frame to frame (``keyframe_translation=0, keyframe_rotation=0``) and no floor prior
    (:data:`~localizers.base.NO_FLOOR_PRIOR`).
    """

    HAND_HELD: ClassVar[dict[str, Any]] = {**NO_FLOOR_PRIOR, "keyframe_translation": 0.0, "keyframe_rotation": 0.0}
    HAND_HELD_WHY: ClassVar[str] = ("no mount on a hand-held camera; frame to frame: the lowest worst-case ATE over "
                                    "every stretch of 7-Scenes measured (docs/handheld.md); keyframes are one "
                                    "option away and repeat more stably")

    method: str = "hybrid"
    depth_min: float = 0.1
    depth_max: float = 3.0
    iterations: tuple[int, ...] = (10, 5, 3)
    depth_outlier_trunc: float = 0.07
    depth_huber_delta: float = 0.05
    intensity_huber_delta: float = 0.1
    depth_diff_max: float = 0.03
    min_fitness: float = 0.2
    keyframe_translation: float = 0.1
    keyframe_rotation: float = 0.1
    keyframe_min_fitness: float = 0.0
    downsample: int = 0
    device: str = "CPU:0"
    threads: int = 1
    keyframe_refine: bool = False
    sync_streams: bool = False

    def validate(self) -> None:
        super().validate()
        if self.method not in METHODS:
            raise ConfigError(f"method must be one of {', '.join(METHODS)}; got {self.method!r}")
        if not 0 <= self.depth_min < self.depth_max:
            raise ConfigError(f"need 0 <= depth_min < depth_max, got {self.depth_min}, {self.depth_max}")
        if self.downsample < 0:
            raise ConfigError(f"downsample must be >= 0 (0 = automatic), got {self.downsample}")
        if not self.iterations or any(i < 1 for i in self.iterations):
            raise ConfigError(f"iterations must be a non-empty tuple of positive ints, got {self.iterations}")
        if not 0.0 <= self.min_fitness <= 1.0:
            raise ConfigError(f"min_fitness must be in [0, 1], got {self.min_fitness}")
        check_min(self, 0, "threads")
        if not re.fullmatch(r"(CPU|CUDA|SYCL):\d+", str(self.device).upper()):
            raise ConfigError(f"device must be Open3D's 'CPU:0' or 'CUDA:<n>', got {self.device!r}")


class Open3DRGBDLocalizer(TrackingLocalizer):
    """Open3D RGB-D odometry (tensor or legacy API) behind the Localizer protocol."""

    name = "open3d-rgbd"
    Config = Open3DRGBDConfig

    def _reset(self) -> None:
        cfg = self.config
        o3d, self._n, cam = open3d_setup(self.camera, cfg.threads, cfg.downsample)
        self._legacy = cfg.method.startswith("legacy")
        self._cam = cam
        K = cam.K
        if self._legacy:
            self._intrinsic = o3d.camera.PinholeCameraIntrinsic(
                cam.width, cam.height, K[0, 0], K[1, 1], K[0, 2], K[1, 2]
            )
            self._jacobian = (
                o3d.pipelines.odometry.RGBDOdometryJacobianFromColorTerm()
                if cfg.method == "legacy-color"
                else o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
            )
            self._option = o3d.pipelines.odometry.OdometryOption(
                iteration_number_per_pyramid_level=o3d.utility.IntVector(list(cfg.iterations)),
                depth_diff_max=cfg.depth_diff_max,
                depth_min=cfg.depth_min,
                depth_max=cfg.depth_max,
            )
        else:
            odo = o3d.t.pipelines.odometry
            self._device = check_device(o3d, cfg.device)
            self._criteria = [odo.OdometryConvergenceCriteria(int(i)) for i in cfg.iterations]
        self._ref: Any = None  # the reference RGB-D image (previous frame or keyframe)
        self._T_odom_ref = np.eye(4)
        self._prev: Any = None  # previous frame's image and pose (keyframe_refine)
        self._pending: Any = None  # (image, becomes the reference) of the frame being tracked
        self._last: dict[str, Any] = {}
        self._sync = StreamSync() if cfg.sync_streams else None
        # sync_streams: the last registered frame's depth-sample count and pose, the motion per sample
        self._reg_samples, self._T_odom_reg, self._sample_velocity = 0, np.eye(4), np.eye(4)

    def _image(self, frame: Any, depth: np.ndarray) -> tuple[Any, tuple[np.ndarray, ...]]:
        """The Open3D RGB-D image of a frame, with the numpy buffers it may share."""
        o3d = load_open3d()
        cfg = self.config
        d = depth
        rgb = np.asarray(frame.rgb)
        n = self._n
        if n > 1:
            H, W = self._cam.height, self._cam.width
            d = sample_depth(d, n, H, W)
            rgb = np.round(block_mean(rgb, n, H, W)).astype(np.uint8)
        if cfg.depth_min > 0:
            d = np.where(d >= cfg.depth_min, d, np.float32(0.0))
        d = np.ascontiguousarray(d, dtype=np.float32)
        rgb = np.ascontiguousarray(rgb)
        if self._legacy:
            img = o3d.geometry.RGBDImage.create_from_color_and_depth(
                o3d.geometry.Image(rgb), o3d.geometry.Image(d), depth_scale=1.0,
                depth_trunc=cfg.depth_max, convert_rgb_to_intensity=True,
            )
            return img, (rgb, d)
        color = np.ascontiguousarray(rgb, dtype=np.float32) * np.float32(1.0 / 255.0)
        return self.pyramid_image(color, d)

    def pyramid_image(self, color: np.ndarray, depth: np.ndarray) -> tuple[list[dict[str, Any]], tuple[Any, ...]]:
        """The registration image of float32 colour in [0, 1] and depth in metres at the registration
        size: its pyramid (:func:`~localizers.rgbd_pyramid.build_pyramid`) as Open3D tensors per
        level, with the numpy buffers they share."""
        o3d = load_open3d()
        cfg = self.config
        pyramid = build_pyramid(color, depth, self._cam.K, len(cfg.iterations), cfg.depth_max, cfg.depth_outlier_trunc,
                                normals=cfg.method == "point-to-plane")
        core = o3d.core
        levels = []
        for lv in pyramid:  # Open3D tensors that share the numpy buffers (kept alive in the pyramid)
            t = {f: core.Tensor.from_numpy(getattr(lv, f)) for f in _LEVEL_FIELDS if getattr(lv, f) is not None}
            if cfg.device.upper() != "CPU:0":
                t = {k: v.to(self._device) for k, v in t.items()}
            t["K"] = core.Tensor(lv.K, core.float64)
            levels.append(t)
        return levels, (color, depth, pyramid)

    def register(self, source: Any, target: Any, init_target_source: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Register RGB-D image ``source`` to ``target`` (each as :meth:`_image` returns it, the image
        and its buffers): returns ``(T_target_source, fitness, rmse)``.

        For the legacy API the fitness is the :func:`~localizers.base.depth_consistency` of the
        result (0.0 when Open3D reports a failure) and rmse is NaN.
        """
        o3d = load_open3d()
        init = np.ascontiguousarray(init_target_source, dtype=np.float64)
        if self._legacy:
            ok, T, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
                source[0], target[0], self._intrinsic, init, self._jacobian, self._option
            )
            T = np.asarray(T, dtype=np.float64)
            fitness = (depth_consistency(self._cam, source[1][1], target[1][1], T, self.config.depth_diff_max)
                       if ok and np.isfinite(T).all() else 0.0)
            return T, fitness, math.nan
        return self._multi_scale(source[0], target[0], init)

    def _multi_scale(self, source: list[dict[str, Any]], target: list[dict[str, Any]],
                     init: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Open3D's coarse-to-fine loop (``RGBDOdometryMultiScale``: its level order, its update
        ``T <- delta @ T`` and its early exit on relative fitness and rmse change) over the
        pyramids of :mod:`localizers.rgbd_pyramid`, one ``compute_odometry_result_*`` call per
        iteration (Open3D's kernel, which repeats bit for bit)."""
        o3d = load_open3d()
        odo = o3d.t.pipelines.odometry
        cfg = self.config
        T = o3d.core.Tensor(init)
        fitness, rmse = 1.0, 0.0  # Open3D's starting values (so the first iteration never exits)
        for s, t, crit in zip(source, target, self._criteria, strict=True):
            for _ in range(crit.max_iteration):
                if cfg.method == "hybrid":
                    r = odo.compute_odometry_result_hybrid(
                        s["depth"], t["depth"], s["intensity"], t["intensity"], t["depth_dx"], t["depth_dy"],
                        t["intensity_dx"], t["intensity_dy"], s["vertex"], s["K"], T, cfg.depth_outlier_trunc,
                        cfg.depth_huber_delta, cfg.intensity_huber_delta)
                elif cfg.method == "intensity":
                    r = odo.compute_odometry_result_intensity(
                        s["depth"], t["depth"], s["intensity"], t["intensity"], t["intensity_dx"],
                        t["intensity_dy"], s["vertex"], s["K"], T, cfg.depth_outlier_trunc, cfg.intensity_huber_delta)
                else:  # point-to-plane
                    r = odo.compute_odometry_result_point_to_plane(
                        s["vertex"], t["vertex"], t["normal"], s["K"], T, cfg.depth_outlier_trunc,
                        cfg.depth_huber_delta)
                T = r.transformation.matmul(T)
                f, e = float(r.fitness), float(r.inlier_rmse)
                rel_f = abs(fitness - f) / fitness if fitness else math.inf
                rel_e = abs(rmse - e) / rmse if rmse else math.inf
                if rel_f < crit.relative_fitness and rel_e < crit.relative_rmse:
                    break
                fitness, rmse = f, e
        return T.cpu().numpy().astype(np.float64), fitness, rmse

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        if self._sync is not None:
            self._reg_samples = self._sync.update(np.asarray(frame.rgb), depth).depth_samples
        self._T_odom_reg, self._sample_velocity = np.eye(4), np.eye(4)
        self._ref = self._image(frame, depth)
        self._T_odom_ref = np.eye(4)
        self._prev = (self._ref, np.eye(4))

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        cfg = self.config
        if self._sync is not None:
            s = self._sync.update(np.asarray(frame.rgb), depth)
            self._last = {"color_new": s.color_new, "depth_new": s.depth_new}
            # constant velocity per depth sample from the last registered frame (repeats are no motion)
            gap = s.depth_samples - self._reg_samples
            guess = self._T_odom_reg @ np.linalg.matrix_power(self._sample_velocity, gap)
            if not s.in_step:
                self._pending = (None, False, s.depth_samples)  # never a reference: colour and depth differ
                # a repeated depth is the previous frame's instant; a stale colour: the prediction
                return self._T_odom_cam if not s.depth_new else guess
        cur = self._image(frame, depth)
        if cfg.keyframe_refine and self._prev is not None and self._prev[0] is not self._ref:
            T_prev_cur, fit0, _ = self.register(cur, self._prev[0], rigid_inverse(self._prev[1]) @ guess)
            if np.isfinite(T_prev_cur).all() and fit0 >= cfg.min_fitness:
                guess = self._prev[1] @ orthonormalize(T_prev_cur)
        T_ref_cur, fitness, rmse = self.register(cur, self._ref, rigid_inverse(self._T_odom_ref) @ guess)
        self._last = {**self._last, "fitness": fitness, "inlier_rmse": rmse}
        if not np.isfinite(T_ref_cur).all() or not fitness >= cfg.min_fitness:
            raise RegistrationFailed(f"RGB-D odometry failed (fitness {fitness:.3f} < min_fitness {cfg.min_fitness})")
        # keep every stored pose on SE(3): rigid_inverse of a drifting matrix feeds back through the
        # initial guess and the error then doubles per frame
        T_ref_cur = orthonormalize(T_ref_cur)
        T = self._planarize(orthonormalize(self._T_odom_ref @ T_ref_cur))
        T_ref_cur = rigid_inverse(self._T_odom_ref) @ T
        use_kf = cfg.keyframe_translation > 0 or cfg.keyframe_rotation > 0
        if not use_kf:
            new_ref = True
        else:
            moved_t = float(np.linalg.norm(T_ref_cur[:3, 3]))
            moved_r = float(rotation_angle(T_ref_cur))
            new_ref = (
                (cfg.keyframe_translation > 0 and moved_t > cfg.keyframe_translation)
                or (cfg.keyframe_rotation > 0 and moved_r > cfg.keyframe_rotation)
                or fitness < cfg.keyframe_min_fitness
            )
        # the reference changes in _accept, once the skeleton took the pose
        self._pending = (cur, new_ref, s.depth_samples if self._sync is not None else 0)
        return T

    def _accept(self, frame: Any, T_odom_cam: np.ndarray) -> None:
        cur, new_ref, samples = self._pending
        self._pending = None
        if cur is None:
            return
        if self._sync is not None:
            if samples - self._reg_samples == 1:
                self._sample_velocity = orthonormalize(rigid_inverse(self._T_odom_reg) @ T_odom_cam)
            self._reg_samples, self._T_odom_reg = samples, T_odom_cam
        self._prev = (cur, T_odom_cam)
        if new_ref:  # never a frame the skeleton rejected (a jump): it would become the reference
            self._ref, self._T_odom_ref = cur, T_odom_cam

    def _on_lost(self, frame: Any, predicted: np.ndarray) -> None:
        self._last, self._pending = {}, None

    def _info(self) -> dict[str, Any]:
        return dict(self._last)
