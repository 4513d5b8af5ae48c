"""The image pyramid of dense RGB-D odometry, in numpy, so that it repeats bit for bit.

Open3D's ``t.pipelines.odometry.rgbd_odometry_multi_scale`` builds its pyramid with Intel IPP
(``Image.PyrDown``, ``FilterSobel``, ``RGBToGray``). IPP's Gaussian pyramid rounds differently
with the alignment of the buffers it allocates, so one registration of one image pair gave one of
a small set of transforms, by process and by call (measured: 4 distinct results over 12 calls of
the same pair; the same results with address randomisation off), and the frame-to-frame chain
turned those last-bit differences into ATE 0.0068 / 0.0084 m on the same 60 frames. Every other
stage (the per-iteration Gauss-Newton kernel ``compute_odometry_result_*`` included) repeated
exactly. :mod:`localizers.open3d_rgbd` therefore builds the pyramid here and calls Open3D's
kernel once per iteration, with Open3D's own level order and convergence test.

Each step reproduces Open3D's definition to the last bits of float32 (checked against Open3D in
tests/test_repeatability.py):

- intensity: ``0.299 R + 0.587 G + 0.114 B`` of colour in [0, 1];
- depth: metres, NaN outside ``(0, depth_max)`` (Open3D's ``ClipTransform``);
- intensity pyramid: 5x5 Gaussian (sigma 1, edge pixels replicated), every second pixel;
- depth pyramid: the bilateral 5x5 average of KinectFusion / ICPCUDA (binomial weights over the
  neighbours within ``depth_diff`` of the centre; NaN where the centre is);
- gradients: 3x3 Sobel, edge pixels replicated (unnormalised, as Open3D's);
- vertex map: the pinhole back-projection, NaN where depth is; normal map: the cross product of
  the forward differences, NaN on the last row and column and next to invalid depth.

Only element-wise float32 arithmetic in a fixed order is used (no reductions, no transcendental
functions), which IEEE 754 rounds the same way on every x86 CPU whatever its vector width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PyramidLevel", "build_pyramid", "gray", "pyr_down", "pyr_down_depth", "sobel", "vertex_map",
           "normal_map"]

_F = np.float32
_GAUSS5 = np.exp(-np.arange(-2, 3, dtype=np.float64) ** 2 / 2.0)
_GAUSS5 = (_GAUSS5 / _GAUSS5.sum()).astype(_F)  # sigma 1 (Open3D's PyrDown)
_BINOM5 = np.array([1, 4, 6, 4, 1], dtype=_F) / _F(16)  # the depth pyramid's weights (0.0625, 0.25, 0.375)


@dataclass(frozen=True)
class PyramidLevel:
    """One level of an RGB-D image's pyramid (float32, C-contiguous; H x W x 1 or H x W x 3).

    ``K`` is the 3x3 intrinsic matrix at this level (float64)."""

    depth: np.ndarray
    intensity: np.ndarray
    vertex: np.ndarray
    depth_dx: np.ndarray
    depth_dy: np.ndarray
    intensity_dx: np.ndarray
    intensity_dy: np.ndarray
    normal: np.ndarray | None
    K: np.ndarray


def gray(color: np.ndarray) -> np.ndarray:
    """H x W x 3 float32 colour in [0, 1] -> H x W intensity (ITU-R 601 weights, Open3D's RGBToGray)."""
    c = np.asarray(color, dtype=_F)
    if c.ndim != 3 or c.shape[2] != 3:
        raise ValueError(f"colour must be H x W x 3, got shape {c.shape}")
    return (_F(0.299) * c[..., 0] + _F(0.587) * c[..., 1]) + _F(0.114) * c[..., 2]


def _filter5(img: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Separable 5-tap filter, edge pixels replicated, taps summed left to right."""
    H, W = img.shape
    p = np.pad(img, 2, mode="edge")
    r = w[0] * p[:, 0:W]
    for k in range(1, 5):
        r = r + w[k] * p[:, k : k + W]
    out = w[0] * r[0:H]
    for k in range(1, 5):
        out = out + w[k] * r[k : k + H]
    return out


def pyr_down(img: np.ndarray) -> np.ndarray:
    """Half-size intensity: 5x5 Gaussian (sigma 1), then the even rows and columns."""
    return np.ascontiguousarray(_filter5(np.asarray(img, dtype=_F), _GAUSS5)[::2, ::2])


def pyr_down_depth(depth: np.ndarray, depth_diff: float) -> np.ndarray:
    """Half-size depth (NaN = invalid): at each even pixel, the binomial-weighted mean of the valid
    5x5 neighbours within ``depth_diff`` of the centre (outside the image counts as invalid)."""
    d = np.asarray(depth, dtype=_F)
    H, W = d.shape
    h, w = H // 2, W // 2
    p = np.pad(d, 2, mode="constant", constant_values=np.nan)
    centre = d[0 : 2 * h : 2, 0 : 2 * w : 2]
    num = np.zeros((h, w), _F)
    den = np.zeros((h, w), _F)
    diff = _F(depth_diff)
    for dy in range(5):
        for dx in range(5):
            v = p[dy : dy + 2 * h : 2, dx : dx + 2 * w : 2]
            ok = np.abs(v - centre) < diff  # False where either is NaN
            wt = _BINOM5[dy] * _BINOM5[dx]
            num = num + np.where(ok, wt * v, _F(0))
            den = den + np.where(ok, wt, _F(0))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    return np.ascontiguousarray(np.where(np.isnan(centre), _F(np.nan), out).astype(_F))


def sobel(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """3x3 Sobel derivatives (d/dx, d/dy) with edge pixels replicated; NaN stays NaN."""
    p = np.pad(np.asarray(img, dtype=_F), 1, mode="edge")
    two = _F(2)
    dx = (p[:-2, 2:] - p[:-2, :-2]) + two * (p[1:-1, 2:] - p[1:-1, :-2]) + (p[2:, 2:] - p[2:, :-2])
    dy = (p[2:, :-2] - p[:-2, :-2]) + two * (p[2:, 1:-1] - p[:-2, 1:-1]) + (p[2:, 2:] - p[:-2, 2:])
    return np.ascontiguousarray(dx), np.ascontiguousarray(dy)


def vertex_map(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """H x W x 3 camera-frame points of a depth image (NaN where depth is NaN)."""
    d = np.asarray(depth, dtype=_F)
    H, W = d.shape
    fx, fy, cx, cy = (_F(K[0, 0]), _F(K[1, 1]), _F(K[0, 2]), _F(K[1, 2]))
    u = np.arange(W, dtype=_F)[None, :]
    v = np.arange(H, dtype=_F)[:, None]
    out = np.empty((H, W, 3), _F)
    out[..., 0] = (u - cx) * d / fx
    out[..., 1] = (v - cy) * d / fy
    out[..., 2] = d
    return out


def normal_map(vertex: np.ndarray) -> np.ndarray:
    """H x W x 3 unit normals from forward differences of a vertex map (NaN where undefined)."""
    v = np.asarray(vertex, dtype=_F)
    n = np.full(v.shape, np.nan, _F)
    a = v[:-1, 1:] - v[:-1, :-1]
    b = v[1:, :-1] - v[:-1, :-1]
    c = np.empty_like(a)
    c[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    c[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    c[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    norm = np.sqrt(c[..., 0] * c[..., 0] + c[..., 1] * c[..., 1] + c[..., 2] * c[..., 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        n[:-1, :-1] = c / norm[..., None]
    return n


def build_pyramid(color: np.ndarray, depth: np.ndarray, K: np.ndarray, levels: int, depth_max: float,
                  depth_outlier_trunc: float, normals: bool = False) -> list[PyramidLevel]:
    """The pyramid of one RGB-D image, coarsest level first (Open3D's order: ``iterations[i]`` runs
    at level ``i``).

    Args:
        color: H x W x 3 float32 in [0, 1].
        depth: H x W float32 metres, 0 = invalid.
        K: 3x3 intrinsics at full size.
        levels: number of levels (>= 1).
        depth_max: depths at or beyond this (and <= 0) are invalid.
        depth_outlier_trunc: the depth pyramid averages neighbours within twice this of the centre.
        normals: also compute the normal maps (point-to-plane odometry).
    """
    if levels < 1:
        raise ValueError(f"levels must be >= 1, got {levels}")
    d = np.asarray(depth, dtype=_F)
    d = np.where((d > 0) & (d < _F(depth_max)), d, _F(np.nan)).astype(_F)
    g = gray(color)
    Kl = np.asarray(K, dtype=np.float64).copy()
    out: list[PyramidLevel] = []
    for i in range(levels):
        vm = vertex_map(d, Kl)
        ddx, ddy = sobel(d)
        gdx, gdy = sobel(g)
        out.append(PyramidLevel(d[..., None], g[..., None], vm, ddx[..., None], ddy[..., None], gdx[..., None],
                                gdy[..., None], normal_map(vm) if normals else None, Kl.copy()))
        if i != levels - 1:
            d = pyr_down_depth(d, 2 * depth_outlier_trunc)
            g = pyr_down(g)
            Kl = Kl / 2.0
            Kl[2, 2] = 1.0
    return out[::-1]
