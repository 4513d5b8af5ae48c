"""Typed configuration of the embedded world: robot, motion limits, sensor noise (numpy only)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["FOV_Y_DEG", "RobotSpec", "Limits", "NoiseSpec", "WheelSpec", "MountRange", "sample_mount"]

FOV_Y_DEG = 58.0
"""Vertical field of view of the embedded world's camera, degrees: the default of every world, data set,
training set and benchmark camera (``PinholeCamera.from_fov(width, height, math.radians(FOV_Y_DEG))``)."""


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
    rate: float = field(default=10.0, metadata={"help": "Frame rate in Hz (> 0)."})  # `logogeo generate --rate`

    @property
    def w_eff(self) -> float:
        """Effective turning-rate limit, rad/s."""
        return min(self.w_max, self.turn_per_frame * self.rate)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return asdict(self)


@dataclass(frozen=True)
class NoiseSpec:
    """The legacy noise model (deprecated: use :class:`logogeo.sim.sensor.SensorProfile`).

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
class WheelSpec:
    """Wheel odometry of a differential-drive base: systematic and random errors (0 = exact odometry).

    The model (:func:`logogeo.sim.noise.wheel_odometry`): a true increment is driven as left/right wheel arcs
    ``s -/+ b_true dtheta / 2`` with ``b_true = Eb b``; each wheel slips by a Gaussian of variance
    ``slip_per_m^2 |s_wheel|`` (Chong & Kleeman 1997: per-wheel variance proportional to the distance) plus
    ``slip_per_rad^2 b/2 |dtheta|`` when turning; the encoders turn the wheel arcs into readings with the
    nominal radius while the true radii differ: right/left ``2 Ed / (Ed + 1)`` and ``2 / (Ed + 1)`` times
    ``Es`` (UMBmark keeps the mean radius: Borenstein & Feng 1996); the reading is rebuilt with the nominal
    track width ``b``. On a straight line the odometry then curves by
    ``kappa = ((Ed + 1) / 2) (1 / Ed - 1) / (Es b)`` rad/m.

    Attributes:
        track_width: nominal wheel separation ``b``, metres. 0.4 (the 0.25 m radius robot).
        diameter_ratio_error: ``Ed - 1``, Ed = right/left wheel diameter ratio (signed). UMBmark profile: 0.002.
        track_width_error: ``Eb - 1``, Eb = true/nominal track width (signed). UMBmark profile: 0.01.
        scale_error: ``Es - 1``, Es = true/nominal mean wheel diameter (signed). UMBmark profile: -0.005 (worn
            or under-inflated wheels: the base travels less than it counts).
        slip_per_m: random slip, standard deviation of each wheel's distance after 1 m of that wheel's
            travel, metres per sqrt(metre). UMBmark profile: 0.005.
        slip_per_rad: extra random slip when turning, per wheel, metres per sqrt(metre of turning arc).
            UMBmark profile: 0.01.

    The systematic errors are one base's (every episode the same unit, so they are a bias, not noise: the
    wheel odometry of a step is a pure function of the step and the random slip).
    """

    track_width: float = 0.4
    diameter_ratio_error: float = 0.0
    track_width_error: float = 0.0
    scale_error: float = 0.0
    slip_per_m: float = 0.0
    slip_per_rad: float = 0.0

    @classmethod
    def umbmark(cls) -> WheelSpec:
        """An uncalibrated indoor base of the order Borenstein & Feng 1996 measured with UMBmark (before their
        correction, which cut the systematic return errors 10-20x): Ed = 1.002, Eb = 1.01, a -0.5 % scale
        error and slip of 0.5 % per wheel per sqrt(m) (1 % per sqrt(m) of turning arc)."""
        return cls(diameter_ratio_error=0.002, track_width_error=0.01, scale_error=-0.005, slip_per_m=0.005,
                   slip_per_rad=0.01)

    @property
    def exact(self) -> bool:
        """Whether the odometry is exact."""
        return not (self.diameter_ratio_error or self.track_width_error or self.scale_error or self.slip_per_m
                    or self.slip_per_rad)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return asdict(self)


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
