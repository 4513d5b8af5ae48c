"""The Open3D helpers that the Open3D localizers share: the one module that imports open3d.

:func:`load_open3d` imports it on first use (``import localizers`` stays numpy-only);
:func:`open3d_setup` sets its thread limit and the registration size, :func:`check_device` checks a
tensor-API device, :func:`sample_depth` and :func:`block_mean` bring depth and colour to the
registration size (``localizers.open3d_rgbd`` and ``localizers.open3d_model``), and
:func:`make_cloud`, :func:`cloud_size` and :func:`icp` serve the pose graph's loop-closure
verification (``localizers.pose_graph``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from localizers.base import ConfigError

__all__ = ["load_open3d", "open3d_setup", "check_device", "sample_depth", "block_mean", "make_cloud", "cloud_size",
           "icp"]

_o3d: Any = None


def load_open3d() -> Any:
    """The ``open3d`` module, imported on first use with its log level set to errors only."""
    global _o3d
    if _o3d is None:
        import open3d as o3d

        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        _o3d = o3d
    return _o3d


def check_device(o3d: Any, device: str) -> Any:
    """The Open3D device ``device``, or a ConfigError where this machine or this Open3D build has none
    (a setup error, raised by ``reset``: otherwise every frame would fail and read as tracking loss)."""
    kind, _, index = str(device).upper().partition(":")
    if kind == "CUDA":
        n = o3d.core.cuda.device_count() if o3d.core.cuda.is_available() else 0
        if int(index) >= n:
            raise ConfigError(f"device {device!r}: this Open3D build sees {n} CUDA device(s) on this machine; "
                              "use device 'CPU:0'")
    elif kind == "SYCL":
        if not getattr(o3d.core, "sycl", None) or not o3d.core.sycl.is_available():
            raise ConfigError(f"device {device!r}: this Open3D build has no SYCL device; use device 'CPU:0'")
    return o3d.core.Device(str(device).upper())


def open3d_setup(camera: Any, threads: int, downsample: int) -> tuple[Any, int, Any]:
    """Open3D with its CPU thread limit set (``threads``; 0 leaves Open3D's default), the
    registration's downsampling factor (``downsample``, 0 = automatic ``max(1, width // 320)``) and
    the camera at that size (``camera.resized``): ``(open3d, n, camera)``."""
    o3d = load_open3d()
    if threads:
        o3d.utility.set_max_threads(threads)
    n = downsample or max(1, camera.width // 320)
    return o3d, n, camera if n == 1 else camera.resized(camera.width // n, camera.height // n)


def block_mean(image: np.ndarray, n: int, height: int, width: int) -> np.ndarray:
    """The float32 mean of each ``n`` x ``n`` block of an H x W x C image, cropped to ``height`` x
    ``width`` blocks: the blocks' pixels added one shifted slice at a time in a fixed order (a
    numpy reduction over the block axes was 10x slower and its summation order is numpy's choice)."""
    img = np.asarray(image)[: height * n, : width * n]
    acc = np.zeros((height, width) + img.shape[2:], np.float32)
    for dy in range(n):
        for dx in range(n):
            acc = acc + img[dy::n, dx::n].astype(np.float32)
    return acc / np.float32(n * n)


def sample_depth(depth: np.ndarray, n: int, height: int, width: int) -> np.ndarray:
    """Depth ``n`` times smaller, sampled at the centres of ``n`` x ``n`` blocks (no mixing across
    depth edges), cropped to ``height`` x ``width`` (the intrinsics of ``camera.resized``)."""
    return depth if n == 1 else depth[n // 2 :: n, n // 2 :: n][:height, :width]


# ---------------------------------------------------------------------------------- ICP helpers
def make_cloud(points: np.ndarray, voxel: float, normal_radius: float | None = None) -> Any:
    """An Open3D point cloud (legacy) from (N, 3) points, voxel-downsampled, with normals."""
    o3d = load_open3d()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if voxel > 0:
        pc = pc.voxel_down_sample(voxel)
    r = normal_radius if normal_radius is not None else max(3 * voxel, 0.05)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=r, max_nn=30))
    return pc


def cloud_size(cloud: Any) -> int:
    """Number of points of a cloud made by :func:`make_cloud`."""
    return len(cloud.points)


def icp(source: Any, target: Any, init_target_source: np.ndarray, max_distance: float,
        iterations: int = 30, point_to_plane: bool = True) -> tuple[np.ndarray, float, float]:
    """Point-to-plane (or point-to-point) ICP: returns ``(T_target_source, fitness, inlier_rmse)``.

    ``fitness`` is the fraction of source points with a target point within ``max_distance``.
    """
    o3d = load_open3d()
    reg = o3d.pipelines.registration
    est = (reg.TransformationEstimationPointToPlane() if point_to_plane
           else reg.TransformationEstimationPointToPoint())
    res = reg.registration_icp(
        source, target, max_distance, np.ascontiguousarray(init_target_source, dtype=np.float64), est,
        reg.ICPConvergenceCriteria(max_iteration=int(iterations)),
    )
    return np.asarray(res.transformation, dtype=np.float64), float(res.fitness), float(res.inlier_rmse)
