"""Image motion of a moving camera: the flow of each pixel between two frames and a warp along it.

:class:`logogeo.sim.sensor.SensorModel` uses them for rolling shutter, motion blur and the RGB-to-depth
time offset (images warped along the camera's own inter-frame flow, linearly in time).
"""

from __future__ import annotations

import numpy as np

from logogeo.lie.matrix import inverse_transform_points

__all__ = ["inter_frame_flow", "warp"]


def inter_frame_flow(depth: np.ndarray, K: np.ndarray, T_cur_prev: np.ndarray) -> np.ndarray:
    """Flow ``(H, W, 2)`` from each pixel of the current image to where its point was in the previous one.

    ``T_cur_prev`` is the previous camera's pose in the current camera frame (4x4). Pixels without depth
    get zero flow.
    """
    H, W = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    z = np.asarray(depth, dtype=np.float64)
    X = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)
    Xp = inverse_transform_points(T_cur_prev, X)  # R^T (X - t)
    zp = Xp[..., 2]
    ok = (z > 0) & (zp > 1e-3)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(ok, fx * Xp[..., 0] / zp + cx, u)
        vp = np.where(ok, fy * Xp[..., 1] / zp + cy, v)
    return np.stack([up - u, vp - v], axis=-1)


def _grid(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """The pixel grid ``(v, u)`` as float64 ``(H, W)`` arrays (cached per size; read-only)."""
    g = _GRIDS.get((H, W))
    if g is None:
        v, u = np.mgrid[0:H, 0:W].astype(np.float64)
        v.flags.writeable = u.flags.writeable = False
        g = _GRIDS[H, W] = (v, u)
    return g


_GRIDS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def warp(img: np.ndarray, flow: np.ndarray, s: np.ndarray | float, nearest: bool = False) -> np.ndarray:
    """The image at time offset ``s`` (frames; per row when an ``(H,)`` array): ``img`` sampled at ``q + s f(q)``.

    Bilinear (``nearest=False``) for colour, nearest for depth (no mixing across edges). Samples outside the
    image are clamped to the border.
    """
    H, W = img.shape[:2]
    s = np.broadcast_to(np.asarray(s, dtype=np.float64).reshape(-1, 1) if np.ndim(s) else s, (H, W))
    v, u = _grid(H, W)
    us = np.clip(u + s * flow[..., 0], 0, W - 1)
    vs = np.clip(v + s * flow[..., 1], 0, H - 1)
    if nearest:
        return img.reshape(H * W, *img.shape[2:])[np.rint(vs).astype(np.intp) * W + np.rint(us).astype(np.intp)]
    u0, v0 = np.floor(us).astype(np.intp), np.floor(vs).astype(np.intp)
    u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
    a, b = (us - u0).ravel(), (vs - v0).ravel()
    a1, b1 = 1 - a, 1 - b
    r0, r1 = (v0 * W).ravel(), (v1 * W).ravel()
    u0, u1 = u0.ravel(), u1.ravel()
    # channel planes (C, H*W) and flat indices: one contiguous gather per corner and channel; the same
    # products in the same order as the textbook form f00 (1-a)(1-b) + f01 a (1-b) + f10 (1-a) b + f11 a b
    f = np.ascontiguousarray(img.reshape(H * W, -1).T, dtype=np.float64)
    out = np.take(f, r0 + u0, axis=1) * a1 * b1
    out += np.take(f, r0 + u1, axis=1) * a * b1
    out += np.take(f, r1 + u0, axis=1) * a1 * b
    out += np.take(f, r1 + u1, axis=1) * a * b
    return out.T.reshape(img.shape)
