"""Compiled loops of the sensor model (:mod:`logogeo.sim.sensor`), the same numbers as its numpy form.

Each kernel here runs one of the numpy steps of :meth:`logogeo.sim.sensor.SensorModel.apply` as a single
pass over the image, with the same floating-point operations in the same order (no fused multiply-add, no
reassociation: numba's default, ``fastmath`` off), so its result is equal number for number to the numpy
form's; ``tests/test_sensor_kernels.py`` checks that on rendered frames of both families. What they leave
out is only the temporaries (the numpy form allocates about 40 full-image arrays per frame).

What stays in numpy, because a compiled copy would not be the same number on every CPU: the random draws
(the same ``numpy.random.Generator`` calls in the same order, so a seed gives the same images), the
matrix products (BLAS may fuse and block them differently from a loop), and the transcendental functions
(``arccos``: numpy may use its own SIMD implementations).

numba is optional (the ``fast`` extra). Without it, or with ``LOGOGEO_SENSOR_JIT=0`` in the environment,
:data:`ENABLED` is False and the sensor model runs its numpy form: the same images, about 3x slower.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["ENABLED", "warp_mean", "warp_nearest", "edge_mask", "projector_shadow", "grazing_cos",
           "lateral_gather", "rgb_out"]

try:  # pragma: no cover - which branch runs depends on the install
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None

ENABLED: bool = _numba is not None and os.environ.get("LOGOGEO_SENSOR_JIT", "1") != "0"
"""Whether :class:`~logogeo.sim.sensor.SensorModel` runs these kernels (numba importable and
``LOGOGEO_SENSOR_JIT`` not ``0``)."""


def _jit(fn):  # type: ignore[no-untyped-def]
    """``numba.njit`` (cached on disk, no GIL, no fastmath) when numba is installed, else the plain function."""
    if _numba is None:  # pragma: no cover
        return fn
    return _numba.njit(cache=True, nogil=True, fastmath=False)(fn)


@_jit
def warp_mean(img: np.ndarray, flow: np.ndarray, offsets: np.ndarray) -> np.ndarray:  # pragma: no cover - jit
    """:func:`logogeo.sim.image_motion.warp_mean` of an ``(H, W, C)`` image at per-row offsets ``(n, H)``."""
    H, W, C = img.shape
    n = offsets.shape[0]
    out = np.zeros((H, W, C))
    for k in range(n):  # the offsets in order, each added to the running sum (the numpy form's ``acc += out``)
        for i in range(H):
            s = offsets[k, i]
            for j in range(W):
                x = min(max(s * flow[i, j, 0] + j, 0.0), W - 1.0)
                y = min(max(s * flow[i, j, 1] + i, 0.0), H - 1.0)
                fu0, fv0 = np.floor(x), np.floor(y)
                u0, v0 = int(fu0), int(fv0)
                a, b = x - fu0, y - fv0
                a1, b1 = 1 - a, 1 - b
                u1, v1 = min(u0 + 1, W - 1), min(v0 + 1, H - 1)
                for c in range(C):
                    t = (img[v0, u0, c] * a1) * b1
                    t += (img[v0, u1, c] * a) * b1
                    t += (img[v1, u0, c] * a1) * b
                    t += (img[v1, u1, c] * a) * b
                    out[i, j, c] = t if k == 0 else out[i, j, c] + t
    for i in range(H):
        for j in range(W):
            for c in range(C):
                out[i, j, c] /= n
    return out


@_jit
def warp_nearest(img: np.ndarray, flow: np.ndarray, s: np.ndarray) -> np.ndarray:  # pragma: no cover - jit
    """:func:`logogeo.sim.image_motion.warp` with ``nearest=True`` of an ``(H, W)`` image, offsets per row ``(H,)``."""
    H, W = img.shape
    out = np.empty((H, W), dtype=img.dtype)
    for i in range(H):
        for j in range(W):
            x = min(max(s[i] * flow[i, j, 0] + j, 0.0), W - 1.0)
            y = min(max(s[i] * flow[i, j, 1] + i, 0.0), H - 1.0)
            out[i, j] = img[int(np.rint(y)), int(np.rint(x))]
    return out


@_jit
def edge_mask(d: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - jit
    """:func:`logogeo.sim.sensor.edge_mask` (4-neighbours in its order; the border repeats the edge pixel)."""
    H, W = d.shape
    edge = np.zeros((H, W), dtype=np.bool_)
    other = d.copy()
    for i in range(H):
        for j in range(W):
            z = d[i, j]
            for q in range(4):
                ii = i if q < 2 else (min(i + 1, H - 1) if q == 2 else max(i - 1, 0))
                jj = (min(j + 1, W - 1) if q == 0 else max(j - 1, 0)) if q < 2 else j
                nb = d[ii, jj]
                jump = (z > 0 and nb > 0 and abs(nb - z) > threshold * z) or (z > 0 and nb <= 0)
                if jump:
                    edge[i, j] = True
                    if nb > 0 and abs(nb - z) > abs(other[i, j] - z):
                        other[i, j] = nb
    return edge, other


@_jit
def projector_shadow(z: np.ndarray, fb: float) -> np.ndarray:  # pragma: no cover - jit
    """:func:`logogeo.sim.sensor.projector_shadow` with ``fb = focal_px * baseline_m``."""
    H, W = z.shape
    d = np.zeros((H, W))
    dmax = 0.0
    for i in range(H):
        for j in range(W):
            if z[i, j] > 0:
                d[i, j] = fb / max(z[i, j], 1e-6)
                dmax = max(dmax, d[i, j])
    kmax = int(min(np.ceil(dmax), W - 1))
    shadow = np.zeros((H, W), dtype=np.bool_)
    for i in range(H):
        for j in range(W):
            if z[i, j] > 0:
                for k in range(1, min(kmax, W - 1 - j) + 1):
                    if d[i, j + k] - d[i, j] >= k:
                        shadow[i, j] = True
                        break
    return shadow


@_jit
def grazing_cos(z: np.ndarray, fx: float) -> np.ndarray:  # pragma: no cover - jit
    """``sensor._grazing_cos``: ``1 / sqrt(1 + sx^2 + sy^2)`` of ``numpy.gradient``'s slopes (``H, W >= 2``)."""
    H, W = z.shape
    out = np.empty((H, W))
    for i in range(H):
        for j in range(W):
            if i == 0:
                gy = (z[1, j] - z[0, j]) / 1.0
            elif i == H - 1:
                gy = (z[H - 1, j] - z[H - 2, j]) / 1.0
            else:
                gy = (z[i + 1, j] - z[i - 1, j]) / 2.0
            if j == 0:
                gx = (z[i, 1] - z[i, 0]) / 1.0
            elif j == W - 1:
                gx = (z[i, W - 1] - z[i, W - 2]) / 1.0
            else:
                gx = (z[i, j + 1] - z[i, j - 1]) / 2.0
            px = max(z[i, j], 1e-6) / fx
            sx, sy = gx / px, gy / px
            out[i, j] = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
    return out


@_jit
def lateral_gather(z: np.ndarray, valid: np.ndarray, nu: np.ndarray, nv: np.ndarray, s: float
                   ) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - jit
    """Depth and validity sampled at the pixel ``rint(q + s n)`` (clamped): the lateral noise of ``apply``."""
    H, W = z.shape
    zo = np.empty((H, W))
    vo = np.empty((H, W), dtype=np.bool_)
    for i in range(H):
        for j in range(W):
            uu = int(min(max(np.rint(j + nu[i, j] * s), 0.0), W - 1.0))
            vv = int(min(max(np.rint(i + nv[i, j] * s), 0.0), H - 1.0))
            zo[i, j] = z[vv, uu]
            vo[i, j] = valid[vv, uu]
    return zo, vo


@_jit
def rgb_out(col: np.ndarray, noise: np.ndarray, sigma: float) -> np.ndarray:  # pragma: no cover - jit
    """``clip(rint(col + noise * sigma), 0, 255)`` as uint8 (the colour image's last step in ``apply``)."""
    a = col.ravel()
    e = noise.ravel()
    out = np.empty(a.size, dtype=np.uint8)
    for i in range(a.size):
        out[i] = np.uint8(min(max(np.rint(a[i] + e[i] * sigma), 0.0), 255.0))
    return out.reshape(col.shape)
