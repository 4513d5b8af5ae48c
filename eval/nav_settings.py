"""The closed loop's settings, :class:`NavSettings`: everything about an episode that is not a planner, a
localizer or the episode itself, and the success rules it may name (:data:`SUCCESS_RULES`).

Below :mod:`eval.stop_rule`, :mod:`eval.nav_metrics` and :mod:`eval.closed_loop`, which all read the settings;
the names are also importable from :mod:`eval.closed_loop` (``NavSettings``) and :mod:`eval.stop_rule`
(``SUCCESS_RULES``), where they were first defined.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from eval.controller import PurePursuitConfig
from logogeo.dataclass_fields import option
from logogeo.sim.sensor import DEFAULT_SENSOR

__all__ = ["NavSettings", "SUCCESS_RULES"]

SUCCESS_RULES = ("stop", "oracle-stop")
"""``NavSettings.success_rule``: ``"stop"`` (a success is a stop within the radius, goal in sight; the default) or
``"oracle-stop"`` (the old rule: success at the first step in the region; for comparison). See the module
docstring of :mod:`eval.nav_metrics`."""


_SETTING_OPTIONS = {"max_seconds": "--max-seconds", "stuck_turn": "--stuck-turn", "allow_contacts": "--allow-contacts",
                    "sensor": "--sensor", "mount": "--mount", "success_rule": "--success"}
"""The ``logogeo navigate`` option of a :class:`NavSettings` field, named in its validation error."""

_POSITIVE_GAINS = frozenset({"lookahead", "v_max", "w_max", "slow_gain"})
"""The pure-pursuit gains that must be > 0 (the others may be 0)."""


@dataclass(frozen=True)
class NavSettings:
    """Everything about the closed loop that is not a planner, a localizer or an episode.

    Attributes:
        success_radius: success when the robot stops with its true position this close to the goal, metres. 1.0.
        success_rule: ``"stop"`` (a success needs the robot's stop within the radius, goal in sight; NE at the
            stop) or ``"oracle-stop"`` (the old rule: success on entering the region), :mod:`eval.stop_rule`.
            ``"stop"``.
        standstill_v, standstill_w, standstill_steps: the robot stops (besides its planner's REACHED) when the
            commanded ``|v| < standstill_v`` m/s and ``|w| < standstill_w`` rad/s held for ``standstill_steps``
            consecutive steps. 0.02, 0.05, 10.
        max_seconds: timeout, seconds of simulated time. 120.
        stuck_window, stuck_distance, stuck_turn: stuck when the robot moved less than
            ``stuck_distance`` metres over ``stuck_window`` steps and turned less than ``stuck_turn``
            radians net, or moved less than ``stuck_distance`` over ``4 * stuck_window`` steps.
            30, 0.1, 0.5 (``stuck_turn=0``: plain "moved < 0.1 m over 30 steps").
        allow_contacts: a collision does not end the episode (contacts are counted). False.
        sensor: the sensor and base profile (:data:`logogeo.sim.sensor.PROFILES`): ``"kinect-v1"`` (the
            default: Kinect v1 depth and colour, calibration error, shake, an uncalibrated wheel base) or
            ``"clean"`` (exact images and wheel odometry). ``"kinect-v1"``.
        mount: ``"estimated"`` (the default: no method gets the true mount, ``reset(camera, None)``;
            classical localizers and the oracle estimate it from the first frame's floor, the implicit
            localizer and logoplanner learn it, and each planner lifts depth with its localizer's estimate,
            so every row of the default grid runs on the same information as the end-to-end one) or
            ``"given"`` (the localizer and the planner get the episode's true mount: a calibrated robot;
            the implicit localizer ignores it). The rows' ``mount`` and ``planner_mount`` columns say what
            each used. ``"estimated"``.
        width, height: image size (fovy 58 degrees). 160, 120.
        controller: pure-pursuit gains.

    Every field is checked on construction (:meth:`validate`: ConfigError, a ValueError, naming the field).
    """

    success_radius: float = 1.0
    success_rule: str = option("stop", "Success rule: stop (the robot must stop, by its planner's REACHED or a "
                               "standstill, within the radius with the goal in sight) or oracle-stop (the old rule: "
                               "success on entering the region; for comparison).", flag="success")
    standstill_v: float = 0.02
    standstill_w: float = 0.05
    standstill_steps: int = 10
    max_seconds: float = option(120.0, "Timeout per episode, simulated seconds (>= 0.1: one step).")
    stuck_window: int = 30
    stuck_distance: float = 0.1
    stuck_turn: float = option(0.5, "A robot that moved < 0.1 m over 30 steps is not stuck while it turned more "
                                    "than this (radians) on the spot, for up to 120 steps; 0: plain rule (>= 0).")
    allow_contacts: bool = option(False, "Count collisions and go on (default: a collision ends the episode as a "
                                         "failure).", switch=True)
    sensor: str = option(DEFAULT_SENSOR, f"Sensor and base profile: {DEFAULT_SENSOR} (Kinect v1 depth/colour, "
                                         "calibration error, shake, an uncalibrated wheel base; docs/world.md) or "
                                         "clean (exact images and wheel odometry).")
    mount: str = option("estimated", "estimated (no method gets the true mount: classical localizers and the "
                                     "oracle estimate it from the first frame's floor, the learned ones learn it, "
                                     "planners use their localizer's; every row on the same information) or given "
                                     "(localizers and planners get the episode's true mount: a calibrated robot); "
                                     "the rows' mount columns say what each method used.")
    width: int = 160
    height: int = 120
    controller: PurePursuitConfig = field(default_factory=PurePursuitConfig)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> NavSettings:
        """``self`` when every field is in range, else :class:`~logogeo.config.ConfigError` naming the field
        (and its ``logogeo navigate`` option), the rule and the value.

        The one check of the closed-loop settings, run on every construction (``NavSettings(...)``,
        ``dataclasses.replace``, :meth:`from_dict`), so the command-line options, a ``--manifest``'s settings
        and the library's callers (``NavEnv``, ``EpisodeRunner``) are checked alike: ``success_radius`` and
        ``stuck_distance`` finite and > 0 / >= 0 metres, ``success_rule`` stop or oracle-stop,
        ``standstill_v`` and ``standstill_w`` finite and > 0, ``standstill_steps`` an int >= 1, ``max_seconds``
        finite and at least one control period (``1 / Limits.rate`` s), ``stuck_window`` an int >= 1,
        ``stuck_turn`` finite and >= 0, ``allow_contacts`` a bool, ``sensor`` a profile of
        :data:`logogeo.sim.sensor.PROFILES`, ``mount`` given or estimated, ``width`` and ``height`` ints >= 1
        pixel, and every pure-pursuit gain finite (``lookahead``, ``v_max``, ``w_max``, ``slow_gain`` > 0; the
        rest >= 0).
        """
        from logogeo.config import ConfigError
        from logogeo.sim.config import Limits
        from logogeo.sim.sensor import PROFILES

        def bad(name: str, rule: str, value: Any) -> ConfigError:
            opt = _SETTING_OPTIONS.get(name)
            return ConfigError(f"closed-loop setting {name}{f' ({opt})' if opt else ''} must be {rule}, "
                               f"got {value!r}")

        def real(name: str, value: Any, low: float, strict: bool, unit: str = "") -> None:
            ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and \
                math.isfinite(value) and (value > low if strict else value >= low)
            if not ok:
                raise bad(name, f"a finite number {'>' if strict else '>='} {low:g}{f' ({unit})' if unit else ''}",
                          value)

        def count(name: str, value: Any, unit: str) -> None:
            if not (isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)) and value >= 1):
                raise bad(name, f"an integer >= 1 ({unit})", value)

        real("success_radius", self.success_radius, 0.0, True, "metres")
        if not isinstance(self.success_rule, str) or self.success_rule not in SUCCESS_RULES:
            raise bad("success_rule", " or ".join(SUCCESS_RULES), self.success_rule)
        real("standstill_v", self.standstill_v, 0.0, True, "m/s")
        real("standstill_w", self.standstill_w, 0.0, True, "rad/s")
        count("standstill_steps", self.standstill_steps, "steps")
        period = 1.0 / Limits().rate
        real("max_seconds", self.max_seconds, period, False, f"seconds: one control period at {Limits().rate:g} Hz")
        count("stuck_window", self.stuck_window, "steps")
        real("stuck_distance", self.stuck_distance, 0.0, False, "metres")
        real("stuck_turn", self.stuck_turn, 0.0, False, "radians")
        if not isinstance(self.allow_contacts, (bool, np.bool_)):
            raise bad("allow_contacts", "true or false", self.allow_contacts)
        if not isinstance(self.sensor, str) or self.sensor not in PROFILES:
            raise bad("sensor", f"one of {', '.join(PROFILES)}", self.sensor)
        if self.mount not in ("given", "estimated"):
            raise bad("mount", "given or estimated", self.mount)
        count("width", self.width, "pixels")
        count("height", self.height, "pixels")
        c = self.controller
        if not isinstance(c, PurePursuitConfig):
            raise bad("controller", "a PurePursuitConfig", c)
        for f in dataclasses.fields(c):
            real(f"controller.{f.name}", getattr(c, f.name), 0.0, f.name in _POSITIVE_GAINS)
        return self

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NavSettings:
        """The inverse of :meth:`to_dict` (ConfigError for an unknown or missing field, e.g. from a manifest, or
        a value :meth:`validate` rejects)."""
        from logogeo.config import ConfigError

        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(d, dict) or set(d) != names:
            got = set(d) if isinstance(d, dict) else set()
            raise ConfigError(f"closed-loop settings {d!r}: unknown {sorted(got - names)}, missing "
                              f"{sorted(names - got)}")
        try:
            return cls(**{**d, "controller": PurePursuitConfig(**d["controller"])})
        except TypeError as exc:
            raise ConfigError(f"closed-loop settings: {exc}") from None
