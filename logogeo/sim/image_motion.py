"""Image motion of a moving camera: the flow of each pixel between two frames and a warp along it.

:class:`logogeo.sim.sensor.SensorModel` uses them for rolling shutter, motion blur and the RGB-to-depth
time offset (images warped along the camera's own inter-frame flow, linearly in time).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from logogeo.lie.matrix import inverse_transform_points

__all__ = ["inter_frame_flow", "warp", "warp_mean"]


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
    if not nearest:
        return warp_mean(img, flow, [s])
    H, W = img.shape[:2]
    us, vs = _sample_points(H, W, flow, s, np.empty((H, W)), np.empty((H, W)))
    return img.reshape(H * W, *img.shape[2:])[np.rint(vs).astype(np.intp) * W + np.rint(us).astype(np.intp)]


def _sample_points(H: int, W: int, flow: np.ndarray, s: np.ndarray | float, us: np.ndarray, vs: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``q + s f(q)`` clamped to the image, written into ``us`` and ``vs`` (``(H, W)`` float64)."""
    v, u = _grid(H, W)
    s = np.asarray(s, dtype=np.float64)
    s = s.reshape(-1, 1) if s.ndim else s
    np.multiply(s, flow[..., 0], out=us)
    us += u
    np.clip(us, 0, W - 1, out=us)
    np.multiply(s, flow[..., 1], out=vs)
    vs += v
    np.clip(vs, 0, H - 1, out=vs)
    return us, vs


def warp_mean(img: np.ndarray, flow: np.ndarray, offsets: Sequence[np.ndarray | float]) -> np.ndarray:
    """The mean of the bilinear :func:`warp` of ``img`` at each time offset (motion blur over an exposure).

    Float64; the same products in the same order as the textbook form
    ``f00 (1-a)(1-b) + f01 a (1-b) + f10 (1-a) b + f11 a b`` summed over the offsets in order and divided by
    their number, so the result is the same number for number as ``sum(warp(img, flow, s) for s in offsets) / n``.
    The channel planes are gathered in ``img``'s own dtype (uint8 products promote exactly) and the
    temporaries are reused across offsets: about twice as fast as warping offset by offset.
    """
    H, W = img.shape[:2]
    f = np.ascontiguousarray(img.reshape(H * W, -1).T)  # channel planes (C, H*W): one gather per corner
    g = np.empty(f.shape, dtype=f.dtype)
    t = np.empty(f.shape)
    us, vs = np.empty((H, W)), np.empty((H, W))
    acc: np.ndarray | None = None
    for s in offsets:
        _sample_points(H, W, flow, s, us, vs)
        fu0, fv0 = np.floor(us), np.floor(vs)
        u0, v0 = fu0.astype(np.intp).ravel(), fv0.astype(np.intp).ravel()
        a, b = (us - fu0).ravel(), (vs - fv0).ravel()
        a1, b1 = 1 - a, 1 - b
        u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
        r0, r1 = v0 * W, v1 * W
        np.take(f, r0 + u0, axis=1, out=g)
        out = np.multiply(g, a1)
        out *= b1
        for idx, wu, wv in ((r0 + u1, a, b1), (r1 + u0, a1, b), (r1 + u1, a, b)):
            np.take(f, idx, axis=1, out=g)
            np.multiply(g, wu, out=t)
            t *= wv
            out += t
        if acc is None:
            acc = out
        else:
            acc += out
    if acc is None:
        raise ValueError("warp_mean needs at least one time offset")
    acc /= len(offsets)
    return acc.T.reshape(img.shape)
