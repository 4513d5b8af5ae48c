"""Sensor profiles drawn around a base profile: the learned models' training data rule.

Every learned model trains on what it is tested on: each training scene is rendered through a
profile drawn by :func:`randomized_profile` around the default sensor (:data:`~logogeo.sim.sensor.
DEFAULT_SENSOR`), so the models see the benchmark's sensor and its unit-to-unit variation. The
profile types and their validation live in :mod:`logogeo.sim.sensor`.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from logogeo.config import ConfigError
from logogeo.sim.sensor import DEFAULT_SENSOR, SensorProfile, get_profile

__all__ = ["RANDOMIZED_FIELDS", "SIGNED_FIELDS", "randomized_ranges", "randomized_profile"]


RANDOMIZED_FIELDS: tuple[str, ...] = (
    "axial_scale", "lateral_noise_px", "disparity_step_px", "edge_dropout", "flying_pixels", "random_dropout",
    "dark_dropout", "grazing_dropout", "readout_s", "rgb_depth_offset_s", "focal_error", "depth_scale_error",
    "shake_deg")
"""The fields :func:`randomized_profile` draws, in the order of the draws."""
SIGNED_FIELDS: tuple[str, ...] = ("focal_error", "depth_scale_error")
"""The randomized fields whose sign is drawn too (a unit's calibration error has either sign)."""
_PROBABILITIES = ("edge_dropout", "flying_pixels", "random_dropout", "dark_dropout", "grazing_dropout")


def randomized_ranges(base: str | SensorProfile = DEFAULT_SENSOR, spread: float = 0.5
                      ) -> dict[str, tuple[float, float]]:
    """Each randomized field's range ``(lo, hi)`` under :func:`randomized_profile` (for a signed field: the range
    of its magnitude; the value is ``+-`` that). Structural fields are absent (they keep the base's value)."""
    prof = get_profile(base) if isinstance(base, str) else base
    s = _check_spread(spread)
    out: dict[str, tuple[float, float]] = {}
    for name in RANDOMIZED_FIELDS:
        b = abs(float(getattr(prof, name)))
        lo, hi = b * (1 - s), b * (1 + s)
        if name in _PROBABILITIES:
            lo, hi = min(lo, 1.0), min(hi, 1.0)
        if name == "shake_deg":
            hi = min(hi, 89.0)
        if name == "axial_scale" and not prof.axial_noise:  # no axial noise: nothing to scale
            lo = hi = b
        out[name] = (lo, hi)
    return out


def _check_spread(spread: float) -> float:
    if isinstance(spread, bool) or not isinstance(spread, (int, float, np.integer, np.floating)) \
            or not 0.0 <= float(spread) <= 1.0:
        raise ConfigError(f"sensor spread = {spread!r}: must be a real number in [0, 1] (each randomized field "
                          "is scaled by a factor drawn uniformly in [1 - spread, 1 + spread])")
    return float(spread)


def randomized_profile(base: str | SensorProfile = DEFAULT_SENSOR, rng: np.random.Generator | int | None = None,
                       spread: float = 0.5) -> SensorProfile:
    """A profile drawn around ``base`` (default ``kinect-v1``): the training data's sensor, one draw per scene.

    Each field of :data:`RANDOMIZED_FIELDS` is the base's value times a factor drawn uniformly in
    ``[1 - spread, 1 + spread]`` (one draw per field, in that order, then one sign per :data:`SIGNED_FIELDS`
    entry: ``+`` or ``-`` with probability 1/2). With the ``kinect-v1`` base and ``spread = 0.5`` the ranges are
    (:func:`randomized_ranges` computes them for any base):

    ==========================  =====================  ==========================================
    field                       kinect-v1              drawn
    ==========================  =====================  ==========================================
    ``axial_scale``             1                      0.5 - 1.5 (axial sigma(z) x factor)
    ``lateral_noise_px``        0.8 px                 0.4 - 1.2 px
    ``disparity_step_px``       0.125 px               0.0625 - 0.1875 px
    ``edge_dropout``            0.5                    0.25 - 0.75
    ``flying_pixels``           0.2                    0.1 - 0.3
    ``random_dropout``          0.01                   0.005 - 0.015
    ``dark_dropout``            0.8                    0.4 - 1 (1.2 clipped: a probability)
    ``grazing_dropout``         0.8                    0.4 - 1 (clipped)
    ``readout_s``               0.03 s                 0.015 - 0.045 s
    ``rgb_depth_offset_s``      0.015 s                0.0075 - 0.0225 s
    ``focal_error``             0.01                   +-(0.005 - 0.015), either sign
    ``depth_scale_error``       0.01                   +-(0.005 - 0.015), either sign
    ``shake_deg``               0.3 deg                0.15 - 0.45 deg (at most 89)
    ==========================  =====================  ==========================================

    Probabilities are clipped to [0, 1]; ``axial_scale`` stays without ``axial_noise`` (so a draw around
    ``clean`` is clean). Everything else keeps the base's value: the name's stem, the depth
    range, the native focal length and baseline, the booleans (axial noise, projector shadow), the thresholds
    (edge, dark, grazing angle), the colour noise and exposure, the shake frequency and the wheel odometry.
    ``spread = 0`` returns ``base`` itself (no draw, no sign). ``rng``: a generator or a seed (the draw is a
    function of it). The result passes the profile's own validation; its name is ``"<base>~<digest>"`` (the
    first 8 hex digits of the SHA-1 of the drawn values). ConfigError for a spread outside [0, 1].
    """
    prof = get_profile(base) if isinstance(base, str) else base
    s = _check_spread(spread)
    if s == 0.0:
        return prof
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    factors = rng.uniform(1.0 - s, 1.0 + s, len(RANDOMIZED_FIELDS))
    signs = np.where(rng.random(len(SIGNED_FIELDS)) < 0.5, -1.0, 1.0)
    ranges = randomized_ranges(prof, s)
    drawn: dict[str, float] = {}
    for name, f in zip(RANDOMIZED_FIELDS, factors):
        lo, hi = ranges[name]
        v = min(max(abs(float(getattr(prof, name))) * float(f), lo), hi)  # the clip of probabilities and shake
        if name in SIGNED_FIELDS:
            v *= float(signs[SIGNED_FIELDS.index(name)]) * (1.0 if getattr(prof, name) >= 0 else -1.0)
        drawn[name] = v
    import hashlib

    digest = hashlib.sha1(json.dumps(drawn, sort_keys=True).encode()).hexdigest()[:8]
    return replace(prof, name=f"{prof.name.split('~')[0]}~{digest}", **drawn)
