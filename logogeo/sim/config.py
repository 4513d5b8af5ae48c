"""Typed configuration of the embedded world: robot, motion limits, sensor noise (numpy only)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["RobotSpec", "Limits", "NoiseSpec", "MountRange", "sample_mount"]


@dataclass(frozen=True)
class RobotSpec:
    """The cylindrical differential-drive robot.

    Attributes:
        radius: cylinder radius, metres.
        height: cylinder height, metres; it covers the camera mast (camera heights up to 1.25 m), so
            the occupancy grid's height band is ``(0.02, height)``.
    """

    radius: float = 0.25
    height: float = 1.4

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return asdict(self)


@dataclass(frozen=True)
class Limits:
    """Unicycle limits of the robot and of expert paths.

    Attributes:
        v_max: forward speed limit, m/s (no reversing).
        w_max: turning-rate limit, rad/s.
        turn_per_frame: extra cap on heading change per frame (photometric odometry breaks beyond a few
            degrees per frame), radians; the effective turning limit is ``min(w_max, turn_per_frame * rate)``.
        a_max: acceleration limit for expert time parameterisation, m/s^2.
        rate: frame rate of episodes, Hz.
    """

    v_max: float = 0.5
    w_max: float = 0.6
    turn_per_frame: float = math.radians(3.0)
    a_max: float = 0.5
    rate: float = 10.0

    @property
    def w_eff(self) -> float:
        """Effective turning-rate limit, rad/s."""
        return min(self.w_max, self.turn_per_frame * self.rate)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return asdict(self)


@dataclass(frozen=True)
class NoiseSpec:
    """Optional sensor noise.

    Attributes:
        depth: Kinect-style axial depth noise, ``sigma = 0.0012 + 0.0019 (z - 0.4)^2`` metres.
        depth_dropout: probability that a valid depth pixel is dropped (set to 0).
        depth_max: depths beyond this range are invalid (0), metres (``inf`` = keep all).
        rgb_sigma: standard deviation of additive Gaussian RGB noise, intensity levels (0-255).
        odom_trans: wheel-odometry translation noise, standard deviation per metre travelled (fraction).
        odom_rot: wheel-odometry rotation noise, standard deviation per radian turned (fraction).
        odom_rot_per_m: wheel-odometry heading noise per metre travelled, rad/m.
    """

    depth: bool = True
    depth_dropout: float = 0.01
    depth_max: float = 10.0
    rgb_sigma: float = 2.0
    odom_trans: float = 0.02
    odom_rot: float = 0.05
    odom_rot_per_m: float = 0.01

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        d = asdict(self)
        if not math.isfinite(d["depth_max"]):
            d["depth_max"] = None
        return d


@dataclass(frozen=True)
class MountRange:
    """Ranges of the per-episode camera mount (LoGoPlanner: height 0.25-1.25 m, pitch 0-30 degrees)."""

    height: tuple[float, float] = (0.25, 1.25)
    pitch: tuple[float, float] = (0.0, math.radians(30.0))
    forward: float = 0.0


def sample_mount(rng: np.random.Generator, ranges: MountRange = MountRange()) -> Any:
    """Draw a :class:`logogeo.mount.CameraMount` uniformly in ``ranges``."""
    from logogeo.mount import CameraMount

    h = float(rng.uniform(*ranges.height))
    p = float(rng.uniform(*ranges.pitch))
    return CameraMount(height=round(h, 4), pitch=round(p, 6), forward=ranges.forward)
