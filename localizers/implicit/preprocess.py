"""Frame preprocessing shared by the cache builder and the localizer (numpy only).

One function brings any RGB-D frame to the model's input size, so training windows and frames
seen at inference go through exactly the same resampling:

- RGB is area-averaged (box filter over the pixels that fall into each output pixel);
- depth is averaged over the *valid* pixels of each output pixel (0 = invalid stays 0 where no
  input pixel is valid), so invalid pixels never pull depths towards zero;
- the intrinsics follow with :meth:`logogeo.camera.PinholeCamera.resized`.

Integer factors (160x120 -> 80x60) use an exact block mean; other sizes use the nearest-
neighbour-free bilinear-area rule of :func:`_area_weights` (a separable box filter).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["resize_rgbd", "ray_grid"]


def _area_weights(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) row-normalised overlap weights of a 1-D area resampling."""
    edges_in = np.arange(n_in + 1, dtype=np.float64)
    edges_out = np.linspace(0.0, n_in, n_out + 1)
    lo = np.maximum(edges_out[:-1, None], edges_in[None, :-1])
    hi = np.minimum(edges_out[1:, None], edges_in[None, 1:])
    W = np.clip(hi - lo, 0.0, None)
    return W / W.sum(axis=1, keepdims=True)


def resize_rgbd(rgb: np.ndarray, depth: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Resample an RGB-D pair to ``(height, width)``.

    Args:
        rgb: ``(H, W, 3)`` uint8.
        depth: ``(H, W)`` float metres, 0 (or non-finite) = invalid.
        width, height: output size.

    Returns:
        ``(rgb (height, width, 3) uint8, depth (height, width) float32 metres, 0 = invalid)``.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0.0))
    H, W = depth.shape
    valid = (depth > 0).astype(np.float32)
    if H % height == 0 and W % width == 0:
        fy, fx = H // height, W // width
        r = rgb.reshape(height, fy, width, fx, 3).astype(np.float32).mean(axis=(1, 3))
        ds = depth.reshape(height, fy, width, fx).sum(axis=(1, 3))
        n = valid.reshape(height, fy, width, fx).sum(axis=(1, 3))
    else:
        Wy, Wx = _area_weights(H, height).astype(np.float32), _area_weights(W, width).astype(np.float32)
        r = np.einsum("ih,hwc,jw->ijc", Wy, rgb.astype(np.float32), Wx)
        ds = Wy @ depth @ Wx.T
        n = Wy @ valid @ Wx.T
    d = np.where(n > 1e-6, ds / np.maximum(n, 1e-6), 0.0).astype(np.float32)
    return np.clip(np.rint(r), 0, 255).astype(np.uint8), d


def ray_grid(camera: Any) -> np.ndarray:
    """``(H, W, 2)`` float32 normalised image coordinates ``((u - cx) / fx, (v - cy) / fy)``."""
    u = (np.arange(camera.width, dtype=np.float64) - camera.cx) / camera.fx
    v = (np.arange(camera.height, dtype=np.float64) - camera.cy) / camera.fy
    return np.stack(np.meshgrid(u, v, indexing="xy"), axis=-1).astype(np.float32)
