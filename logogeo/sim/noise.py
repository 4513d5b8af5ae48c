"""Sensor noise models: Kinect-style depth noise and dropouts, RGB noise, wheel odometry (numpy only).

The realistic camera is :mod:`logogeo.sim.sensor`; this module keeps the axial-noise formula it uses, the
legacy :class:`NoiseSpec` image noise, and the one wheel-odometry model (:func:`wheel_odometry`).
"""

from __future__ import annotations

import math

import numpy as np

from logogeo.lie.matrix import xytheta_between
from logogeo.sim.config import NoiseSpec, WheelSpec

__all__ = ["kinect_sigma", "add_depth_noise", "add_rgb_noise", "noisy_odometry", "wheel_odometry",
           "draw_base_errors", "relative_increments"]


def kinect_sigma(z: np.ndarray) -> np.ndarray:
    """Axial depth noise of a Kinect v1, ``0.0012 + 0.0019 (z - 0.4)^2`` metres (Nguyen, Izadi & Lovell 2012)."""
    z = np.asarray(z, dtype=np.float64)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


def add_depth_noise(depth: np.ndarray, rng: np.random.Generator, spec: NoiseSpec) -> np.ndarray:
    """Noisy copy of a depth image (float32 metres, 0 invalid): axial noise, range cut-off, dropouts."""
    d = depth.astype(np.float64)
    valid = d > 0
    if spec.depth:
        d = d + rng.standard_normal(d.shape) * kinect_sigma(d)
    if math.isfinite(spec.depth_max):
        valid &= d <= spec.depth_max
    if spec.depth_dropout > 0:
        valid &= rng.random(d.shape) >= spec.depth_dropout
    valid &= d > 0
    return np.where(valid, d, 0.0).astype(np.float32)


def add_rgb_noise(rgb: np.ndarray, rng: np.random.Generator, spec: NoiseSpec) -> np.ndarray:
    """Noisy copy of an RGB image (uint8): additive Gaussian noise of ``spec.rgb_sigma`` levels."""
    if spec.rgb_sigma <= 0:
        return rgb.copy()
    noisy = rgb.astype(np.float32) + rng.standard_normal(rgb.shape).astype(np.float32) * spec.rgb_sigma
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def relative_increments(poses: np.ndarray) -> np.ndarray:
    """Per-step increments ``(dx, dy, dtheta)`` of SE2 poses ``(N, 3)`` in the current chassis frame, ``(N-1, 3)``."""
    p = np.asarray(poses, dtype=np.float64)
    return xytheta_between(p[:-1], p[1:])


def draw_base_errors(rng: np.random.Generator | None, spec: WheelSpec) -> tuple[float, float, float]:
    """The systematic errors ``(Ed, Eb, Es)`` of the spec's base (signed in the spec; ``rng`` is not drawn
    from: every episode drives the same unit)."""
    return 1.0 + spec.diameter_ratio_error, 1.0 + spec.track_width_error, 1.0 + spec.scale_error


def wheel_odometry(increments: np.ndarray, rng: np.random.Generator, spec: WheelSpec,
                   errors: tuple[float, float, float] | None = None) -> np.ndarray:
    """Wheel-odometry readings ``(N, 3)`` of true increments ``(N, 3)`` (dx, dy, dtheta, chassis frame).

    The model of :class:`logogeo.sim.config.WheelSpec` (UMBmark's Ed and Eb, a scale error, per-wheel slip);
    one increment at a time or all at once give the same systematic error. ``errors``: ``(Ed, Eb, Es)``
    instead of the spec's (:func:`draw_base_errors`). Exact readings when the spec is exact (and ``rng`` is
    not drawn from).
    """
    inc = np.asarray(increments, dtype=np.float64).reshape(-1, 3)
    if spec.exact and errors is None:
        return inc.copy()
    Ed, Eb, Es = draw_base_errors(rng, spec) if errors is None else errors
    b = spec.track_width
    s = np.hypot(inc[:, 0], inc[:, 1]) * np.sign(np.where(inc[:, 0] == 0, 1.0, inc[:, 0]))
    dth = inc[:, 2]
    sR = s + Eb * b * dth / 2
    sL = s - Eb * b * dth / 2
    if spec.slip_per_m > 0 or spec.slip_per_rad > 0:
        turn = b / 2 * np.abs(dth)
        for w in (sR, sL):
            sd = np.sqrt(spec.slip_per_m**2 * np.abs(w) + spec.slip_per_rad**2 * turn)
            w += rng.standard_normal(len(w)) * sd
    # the encoders count wheel turns; the reading uses the nominal radius, the wheels have the true ones
    rR = Es * 2 * Ed / (Ed + 1)
    rL = Es * 2 / (Ed + 1)
    mR, mL = sR / rR, sL / rL
    s_m = (mR + mL) / 2
    dth_m = (mR - mL) / b
    out = np.empty_like(inc)
    out[:, 0] = s_m * np.cos(dth_m / 2)
    out[:, 1] = s_m * np.sin(dth_m / 2)
    out[:, 2] = dth_m
    return out


def noisy_odometry(increments: np.ndarray, rng: np.random.Generator, spec: object) -> np.ndarray:
    """Wheel-odometry readings of true increments: :func:`wheel_odometry` with ``spec`` a
    :class:`WheelSpec`, a :class:`logogeo.sim.sensor.SensorProfile` (its ``wheel``) or a legacy
    :class:`NoiseSpec` (slip ``odom_trans`` per sqrt(m), ``odom_rot`` when turning, no systematic error)."""
    if isinstance(spec, NoiseSpec):
        spec = WheelSpec(slip_per_m=spec.odom_trans, slip_per_rad=spec.odom_rot)
    elif not isinstance(spec, WheelSpec):
        spec = spec.wheel  # type: ignore[attr-defined]
    return wheel_odometry(increments, rng, spec)
