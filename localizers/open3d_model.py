"""Frame-to-model tracking: Open3D's voxel-block TSDF model (KinectFusion-style), depth only.

Each frame's depth is registered (projective point-to-plane ICP, ``t.pipelines.slam.Model.
track_frame_to_model``) against the depth and normals ray-cast from a TSDF volume that fuses
every earlier frame at its tracked pose, instead of against the previous frame alone: the local
map averages the sensor noise and the registration error does not accumulate frame by frame while
the camera stays over mapped surfaces. This is how 7-Scenes' own ground truth was made
(KinectFusion); Open3D's ``examples/python/t_reconstruction_system/dense_slam.py`` is the anchor.

The pose goes through the tracking skeleton (:class:`~localizers.base.TrackingLocalizer`: jump
checks, the floor prior on a ground robot) before it is fused: the model is updated in
:meth:`Open3DModelLocalizer._accept`, so a rejected registration never enters the map. The volume
is ray-cast at the last fused pose and the ICP starts there (Open3D's API takes no initial guess),
so the frame-to-frame motion must stay within the ICP's reach (``depth_diff``).

Cost grows with the volume's resolution: on 7-Scenes (640x480, registered at 320x240, one thread)
about 17 ms integration, 36 ms ray casting and 11 ms ICP per frame at 0.02 m voxels and twice
that at 0.01 m (docs/handheld.md). ``update_every`` fuses and ray-casts only every n-th frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from localizers.base import NO_FLOOR_PRIOR, ConfigError, LocalizerConfig, RegistrationFailed, TrackingLocalizer
from localizers.open3d_common import load_open3d, open3d_setup, sample_depth
from logogeo.config import check_min

__all__ = ["Open3DModelConfig", "Open3DModelLocalizer", "MAX_BLOCK_SIZE"]

MAX_BLOCK_SIZE = 0.32
"""Largest voxel block edge (``voxel_size * block_resolution``, metres) allowed: 0.32 m (0.02 m
voxels) ran on 7-Scenes and the embedded world; with 0.64 m blocks (0.04 m voxels) Open3D's
``synthesize_model_frame`` segfaulted on the embedded world's test arc, which no ``try`` catches."""


@dataclass
class Open3DModelConfig(LocalizerConfig):
    """Frame-to-model options.

    Attributes:
        voxel_size: TSDF voxel size in metres. 0.01.
        block_resolution: voxels per block edge (Open3D's voxel-block grid). 16.
        block_count: blocks allocated up front (the hash map grows beyond it). 20000: about 1.2 GB.
        trunc_voxels: TSDF truncation distance in voxels. 8.0.
        depth_min, depth_max: depth range in metres fused and registered. 0.1, 3.0.
        depth_diff: ICP correspondence distance in metres. 0.07 (Open3D's default).
        iterations: ICP iterations per pyramid level, finest first (Open3D's default (6, 3, 1)).
        min_fitness: a registration with fewer inlier pixels than this fraction is failed (LOST).
            0.2.
        predict: ray-cast the model at the constant-velocity prediction and start the ICP there
            (a ray-cast every frame); False: ray-cast at the last fused pose, as KinectFusion (the
            ICP then starts from no motion). False (docs/handheld.md). On a ground robot's planar
            walls neither setting tracks well (depth-only ICP slides along them); use open3d-rgbd.
        grid_shift: ray-cast from the pose moved by this many voxels along each model axis. On a
            still camera Open3D's ray-cast surface sits about half a voxel off the fused depth along
            (+x, +y, +z) of the model frame, so the ICP walks the camera away (by an amount that
            scales with the voxel); 0.5 cuts most of that walk. 0.0 (7-Scenes' ground truth is itself
            KinectFusion's and may share the offset; the figures are in docs/handheld.md).
        update_every: fuse every n-th tracked frame (1 = every frame); without ``predict`` the
            ray-cast too. 1.
        downsample: register depth shrunk by this integer factor (depth sampled at block centres,
            intrinsics from ``camera.resized``); 0 = automatic, ``max(1, width // 320)``. 0.
        threads: Open3D's CPU thread limit (process-wide); 0 = every core. 1 (repeatable runs).

    Hand-held platform defaults: no floor prior (:data:`~localizers.base.NO_FLOOR_PRIOR`).
    """

    HAND_HELD: ClassVar[dict[str, Any]] = dict(NO_FLOOR_PRIOR)

    voxel_size: float = 0.01
    block_resolution: int = 16
    block_count: int = 20000
    trunc_voxels: float = 8.0
    depth_min: float = 0.1
    depth_max: float = 3.0
    depth_diff: float = 0.07
    iterations: tuple[int, ...] = (6, 3, 1)
    min_fitness: float = 0.2
    predict: bool = False
    grid_shift: float = 0.0
    update_every: int = 1
    downsample: int = 0
    threads: int = 1

    def validate(self) -> None:
        super().validate()
        if not self.voxel_size > 0:
            raise ConfigError(f"voxel_size must be > 0 metres, got {self.voxel_size}")
        if not 0 <= self.depth_min < self.depth_max:
            raise ConfigError(f"need 0 <= depth_min < depth_max, got {self.depth_min}, {self.depth_max}")
        if not self.iterations or any(i < 1 for i in self.iterations):
            raise ConfigError(f"iterations must be a non-empty tuple of positive ints, got {self.iterations}")
        if not 0.0 <= self.min_fitness <= 1.0:
            raise ConfigError(f"min_fitness must be in [0, 1], got {self.min_fitness}")
        for key in ("block_resolution", "block_count", "update_every"):
            check_min(self, 1, key)
        for key in ("downsample", "threads"):
            check_min(self, 0, key)
        if self.voxel_size * self.block_resolution > MAX_BLOCK_SIZE + 1e-12:
            edge = self.voxel_size * self.block_resolution
            raise ConfigError(f"voxel_size x block_resolution = {edge:.3f} m: at most {MAX_BLOCK_SIZE} m "
                              "(Open3D's ray casting crashed the process with 0.64 m blocks)")
        if not self.trunc_voxels > 0 or not self.depth_diff > 0:
            raise ConfigError(f"trunc_voxels and depth_diff must be > 0, got {self.trunc_voxels}, {self.depth_diff}")


class Open3DModelLocalizer(TrackingLocalizer):
    """Depth frame-to-model tracking against Open3D's TSDF voxel-block model."""

    name = "open3d-model"
    Config = Open3DModelConfig

    def _reset(self) -> None:
        cfg = self.config
        o3d, self._n, cam = open3d_setup(self.camera, cfg.threads, cfg.downsample)
        self._cam = cam
        self._device = o3d.core.Device("CPU:0")
        K = o3d.core.Tensor(cam.K, o3d.core.float64)
        slam = o3d.t.pipelines.slam
        self._input = slam.Frame(cam.height, cam.width, K, self._device)
        self._raycast = slam.Frame(cam.height, cam.width, K, self._device)
        self._criteria = [o3d.t.pipelines.odometry.OdometryConvergenceCriteria(int(i)) for i in cfg.iterations]
        self._model: Any = None
        self._T_odom_ray = np.eye(4)  # the pose the current ray-cast was made at
        self._fused = 0  # frames fused into the model
        self._tracked = 0
        self._last: dict[str, Any] = {}

    def _set_input(self, frame: Any, depth: np.ndarray) -> None:
        o3d = load_open3d()
        cfg = self.config
        H, W = self._cam.height, self._cam.width
        d = sample_depth(depth, self._n, H, W)
        d = np.where((d >= cfg.depth_min) & (d <= cfg.depth_max), d, np.float32(0.0)).astype(np.float32)
        # the model fuses colour too (its integrate needs one); sampled like the depth, never registered
        rgb = sample_depth(np.asarray(frame.rgb), self._n, H, W).astype(np.float32) * np.float32(1.0 / 255.0)
        self._buffers = (np.ascontiguousarray(d), np.ascontiguousarray(rgb))  # the Open3D images share these
        self._input.set_data_from_image("depth", o3d.t.geometry.Image(self._buffers[0]))
        self._input.set_data_from_image("color", o3d.t.geometry.Image(self._buffers[1]))

    def _fuse(self, T_odom_cam: np.ndarray) -> None:
        o3d = load_open3d()
        cfg = self.config
        self._model.update_frame_pose(self._fused, o3d.core.Tensor(np.ascontiguousarray(T_odom_cam)))
        self._model.integrate(self._input, 1.0, cfg.depth_max, cfg.trunc_voxels)
        self._fused += 1
        if not cfg.predict or self._fused == 1:
            self._raycast_at(T_odom_cam)

    def _raycast_at(self, T_odom_cam: np.ndarray) -> None:
        o3d = load_open3d()
        cfg = self.config
        T = np.array(T_odom_cam, dtype=np.float64)
        T[:3, 3] += cfg.grid_shift * cfg.voxel_size  # see Open3DModelConfig.grid_shift
        self._model.update_frame_pose(max(0, self._fused - 1), o3d.core.Tensor(np.ascontiguousarray(T)))
        self._model.synthesize_model_frame(self._raycast, 1.0, cfg.depth_min, cfg.depth_max, cfg.trunc_voxels, False)
        self._T_odom_ray = np.array(T_odom_cam, dtype=np.float64)

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        o3d = load_open3d()
        cfg = self.config
        self._model = o3d.t.pipelines.slam.Model(cfg.voxel_size, cfg.block_resolution, cfg.block_count,
                                                 o3d.core.Tensor(np.eye(4)), self._device)
        self._fused = self._tracked = 0
        self._set_input(frame, depth)
        self._fuse(np.eye(4))

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        cfg = self.config
        o3d = load_open3d()
        self._set_input(frame, depth)
        if cfg.predict:
            self._raycast_at(guess)
        res = self._model.track_frame_to_model(self._input, self._raycast, 1.0, cfg.depth_max, cfg.depth_diff,
                                               o3d.t.pipelines.odometry.Method.PointToPlane, self._criteria)
        T_ray_cur = res.transformation.cpu().numpy().astype(np.float64)
        fitness = float(res.fitness)
        self._last = {"fitness": fitness, "inlier_rmse": float(res.inlier_rmse)}
        if not np.isfinite(T_ray_cur).all() or not fitness >= cfg.min_fitness:
            raise RegistrationFailed(f"frame-to-model ICP failed (fitness {fitness:.3f} < min_fitness "
                                     f"{cfg.min_fitness})")
        return self._T_odom_ray @ T_ray_cur

    def _accept(self, frame: Any, T_odom_cam: np.ndarray) -> None:
        self._tracked += 1
        if self._tracked % self.config.update_every == 0:
            self._fuse(T_odom_cam)

    def _on_lost(self, frame: Any, predicted: np.ndarray) -> None:
        self._last = {}

    def _info(self) -> dict[str, Any]:
        return dict(self._last)
