"""KISS-ICP on unprojected depth clouds, tuned for RGB-D.

KISS-ICP (``kiss_icp.kiss_icp.KissICP`` with a ``KISSConfig``) is a LiDAR odometry: its defaults
(no voxel size, deskewing, 100 m range, up to 500 iterations) do not suit a dense depth camera.
Here the camera cloud (OpenCV camera frame, every ``pixel_stride``-th pixel) is fed directly,
so KISS-ICP's poses are ``T_cam0_camk``, i.e. ``T_odom_cam``. The pipeline is KISS-ICP's own
``register_frame`` (preprocess, voxelize, adaptive threshold, align to the local voxel map,
update the map) with two changes: the initial guess is this package's constant-velocity
prediction, so that a LOST gap of several frames is bridged (KISS-ICP would predict one step), and
the map is updated only in :meth:`KissICPLocalizer._accept`, once the tracking skeleton has
projected the pose onto planar motion (``config.planar``) and accepted it (jump check), so that a
rejected scan never enters the map.

This is the only module that imports kiss_icp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from localizers.base import NO_FLOOR_PRIOR, ConfigError, LocalizerConfig, RegistrationFailed, TrackingLocalizer
from logogeo.config import check_min
from logogeo.lie.matrix import rigid_inverse, transform_points

__all__ = ["KissICPConfig", "KissICPLocalizer"]


@dataclass
class KissICPConfig(LocalizerConfig):
    """KISS-ICP options for RGB-D (defaults measured on 7-Scenes at 640x480).

    Attributes:
        voxel_size: map voxel size in metres (KISS-ICP: ``mapping.voxel_size``). 0.05.
        max_points_per_voxel: points kept per map voxel. 5.
        max_range, min_range: depth range in metres (``data.max_range/min_range``). 8.0, 0.1.
        initial_threshold: initial correspondence threshold in metres. 0.1 (0.5 let the
            first frames of the embedded world drift: 3.7 -> 3.3 % on home, 11.8 -> 6.6 % on a loop).
        min_motion_th: motion below which the adaptive threshold is not updated. 0.01.
        fixed_threshold: a fixed correspondence threshold instead of the adaptive one. None.
        max_num_iterations: ICP iterations per frame. 20.
        convergence_criterion: ICP convergence criterion. 1e-4.
        max_num_threads: KISS-ICP threads (0 = all cores). 1: on a small, shared CPU one thread
            was faster (59 -> 37 ms per frame at 160x120).
        pixel_stride: use every n-th pixel in both directions; 0 = automatic
            (``max(1, width // 320)``: 2 at 640x480, 1 at 160x120). 0.
        min_points: frames with fewer valid points after subsampling are LOST. 200.
        min_overlap: a registration is failed (LOST) when fewer than this fraction of the
            frame's (voxelized) points have a map point within the adaptive threshold (KISS-ICP's
            ``sigma``, the kernel scale of the alignment) after it: a frame from another place
            aligned to the map. 0 = no check (the check costs 5-7 ms per frame). 0.6: normal
            frames measured 0.71-1.0 (lowest 0.983 on 7-Scenes 0-499, 0.71 on the embedded
            commercial_s001), the 7-Scenes jump from frame 14 to frame 400 0.25 (after frames
            0-14) and 0.48 (after frame 14 alone).

    Hand-held platform defaults: no floor prior (:data:`~localizers.base.NO_FLOOR_PRIOR`); the
    options above were measured on hand-held 7-Scenes already.
    """

    HAND_HELD: ClassVar[dict[str, Any]] = NO_FLOOR_PRIOR

    voxel_size: float = 0.05
    max_points_per_voxel: int = 5
    max_range: float = 8.0
    min_range: float = 0.1
    initial_threshold: float = 0.1
    min_motion_th: float = 0.01
    fixed_threshold: float | None = None
    max_num_iterations: int = 20
    convergence_criterion: float = 1e-4
    max_num_threads: int = 1
    pixel_stride: int = 0
    min_points: int = 200
    min_overlap: float = 0.6

    def validate(self) -> None:
        super().validate()
        check_min(self, 0, "voxel_size", strict=True)
        if not 0 <= self.min_range < self.max_range:
            raise ConfigError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")
        check_min(self, 0, "pixel_stride")
        check_min(self, 1, "max_num_iterations")
        if not 0.0 <= self.min_overlap <= 1.0:
            raise ConfigError(f"min_overlap must be in [0, 1], got {self.min_overlap}")


class KissICPLocalizer(TrackingLocalizer):
    """KISS-ICP point-to-map odometry on the depth cloud."""

    name = "kiss-icp"
    Config = KissICPConfig

    def _reset(self) -> None:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP

        c = self.config
        kc = KISSConfig()
        kc.data.deskew = False
        kc.data.max_range = c.max_range
        kc.data.min_range = c.min_range
        kc.mapping.voxel_size = c.voxel_size
        kc.mapping.max_points_per_voxel = c.max_points_per_voxel
        kc.adaptive_threshold.initial_threshold = c.initial_threshold
        kc.adaptive_threshold.min_motion_th = c.min_motion_th
        kc.adaptive_threshold.fixed_threshold = c.fixed_threshold
        kc.registration.max_num_iterations = c.max_num_iterations
        kc.registration.convergence_criterion = c.convergence_criterion
        kc.registration.max_num_threads = c.max_num_threads
        self._kiss = KissICP(kc)
        stride = c.pixel_stride or max(1, self.camera.width // 320)
        self._stride = stride
        rays = self.camera.rays_as(np.float64)[::stride, ::stride]
        self._rays = np.ascontiguousarray(rays)
        self._no_time = np.zeros(0)
        self._last: dict[str, Any] = {}

    def _cloud(self, depth: np.ndarray) -> np.ndarray:
        c = self.config
        z = depth[:: self._stride, :: self._stride]
        m = (z > c.min_range) & (z < c.max_range)
        pts = self._rays[m] * z[m, None].astype(np.float64)
        if pts.shape[0] < c.min_points:
            raise RegistrationFailed(f"only {pts.shape[0]} depth points (need {c.min_points})")
        return pts

    def _register(self, pts: np.ndarray, guess: np.ndarray) -> np.ndarray:
        k = self._kiss
        frame = k.preprocessor.preprocess(pts, self._no_time, k.last_delta)
        source, frame_downsample = k.voxelize(frame)
        if source.shape[0] < 10:
            raise RegistrationFailed(f"only {source.shape[0]} points after voxelization")
        sigma = k.adaptive_threshold.get_threshold()
        if k.local_map.empty():
            new_pose = guess
        else:
            new_pose = k.registration.align_points_to_map(
                points=source,
                voxel_map=k.local_map,
                initial_guess=guess,
                max_correspondance_distance=3 * sigma,
                kernel=sigma,
            )
        new_pose = np.asarray(new_pose, dtype=np.float64)
        if not np.isfinite(new_pose).all():
            raise RegistrationFailed("ICP diverged")
        self._last = {"threshold": float(sigma), "points": int(source.shape[0])}
        if self.config.min_overlap > 0 and not k.local_map.empty():
            overlap = self._overlap(source, new_pose, sigma)
            self._last["overlap"] = overlap
            if not overlap >= self.config.min_overlap:
                raise RegistrationFailed(f"only {overlap:.2f} of the points are within {sigma:.3f} m of the map "
                                         f"after ICP (min_overlap {self.config.min_overlap})")
        # the skeleton may still reject the pose (jump check): the map is updated in _accept
        self._pending = (guess, frame_downsample)
        return new_pose

    def _overlap(self, source: np.ndarray, T_odom_cam: np.ndarray, distance: float) -> float:
        """The fraction of ``source`` points (camera frame) that, moved by ``T_odom_cam``, have a
        local-map point within ``distance`` metres."""
        from scipy.spatial import cKDTree

        src = transform_points(T_odom_cam, np.asarray(source, dtype=np.float64))
        # built once per frame (the map changes every frame): the fast-build options halve its cost
        tree = cKDTree(self._kiss.local_map.point_cloud(), balanced_tree=False, compact_nodes=False)
        d, _ = tree.query(src, k=1, distance_upper_bound=distance)
        return float(np.count_nonzero(np.isfinite(d))) / max(1, src.shape[0])

    def _commit(self, new_pose: np.ndarray) -> None:
        guess, frame_downsample = self._pending
        k = self._kiss
        k.adaptive_threshold.update_model_deviation(rigid_inverse(guess) @ new_pose)
        k.local_map.update(frame_downsample, new_pose)
        k.last_delta = rigid_inverse(k.last_pose) @ new_pose
        k.last_pose = new_pose

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        first = self._register(self._cloud(depth), np.eye(4))  # the identity: the map is empty
        self._commit(self._planarize(first))

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        return self._register(self._cloud(depth), guess)

    def _accept(self, frame: Any, T_odom_cam: np.ndarray) -> None:
        self._commit(T_odom_cam)  # planar and within the jump limits: into the map

    def _on_lost(self, frame: Any, predicted: np.ndarray) -> None:
        self._last = {}

    def _info(self) -> dict[str, Any]:
        return dict(self._last)
