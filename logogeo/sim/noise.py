"""Sensor noise models: Kinect-style depth noise and dropouts, RGB noise, wheel odometry (numpy only)."""

from __future__ import annotations

import math

import numpy as np

from logogeo.lie.matrix import xytheta_between
from logogeo.sim.config import NoiseSpec

__all__ = ["kinect_sigma", "add_depth_noise", "add_rgb_noise", "noisy_odometry", "relative_increments"]


def kinect_sigma(z: np.ndarray) -> np.ndarray:
    """Axial depth noise of a Kinect-style sensor, ``0.0012 + 0.0019 (z - 0.4)^2`` metres."""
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


def noisy_odometry(increments: np.ndarray, rng: np.random.Generator, spec: NoiseSpec) -> np.ndarray:
    """Wheel-odometry readings of true increments ``(N, 3)`` (dx, dy, dtheta in the chassis frame).

    The translation gets a multiplicative error of ``odom_trans`` per metre (forward and lateral), the
    heading a multiplicative error of ``odom_rot`` per radian plus ``odom_rot_per_m`` per metre: the
    usual odometry motion model, for a dead-reckoning baseline.
    """
    inc = np.asarray(increments, dtype=np.float64)
    dist = np.linalg.norm(inc[:, :2], axis=-1)
    out = inc.copy()
    out[:, 0] += rng.standard_normal(len(inc)) * spec.odom_trans * dist
    out[:, 1] += rng.standard_normal(len(inc)) * spec.odom_trans * dist * 0.5
    out[:, 2] += rng.standard_normal(len(inc)) * (spec.odom_rot * np.abs(inc[:, 2]) + spec.odom_rot_per_m * dist)
    return out
