"""The planner protocol, its result type :class:`Plan`, a shared base class and the registry.

A planner turns the current RGB-D frame and the localizer's estimate into a short plan::

    planner = planners.create("astar", history=40)
    planner.reset(camera, mount, goal_start)   # goal (x, y) in the start chassis frame
    for frame in stream:
        est = localizer.update(frame)           # localizers.base.Estimate
        plan = planner.plan(frame, est)         # Plan: SE2 waypoints in the current chassis frame

Frames (``docs/conventions.md``)
--------------------------------
- The goal is given once, in the **start chassis frame** (x forward, y left, ground z = 0), which is
  also the localizers' world frame when a mount is known. "The goal in the current frame" is
  ``inverse(T_start_base_i)`` applied to it (:func:`logogeo.mount.goal_in_current`) with the
  localizer's planar chassis pose ``estimate.planar``: a drifting localizer moves the goal.
- :attr:`Plan.waypoints` are SE2 poses ``(x, y, theta)`` in the **current chassis frame** (the robot
  is at the origin, facing +x), in metres and radians, ordered along the path.

Configuration
-------------
Every planner has one typed config dataclass (a subclass of :class:`PlannerConfig`);
:func:`create` builds it from a dict and/or keyword overrides, rejects unknown keys (naming the
valid ones) and type-checks the values.

Registry
--------
Planners are made by name (``create("astar")``); a name maps to ``"module:Class"`` and the optional
dependencies it needs, and nothing is imported before :func:`create`. The learned planners
(``diffusion``, ``logoplanner``) are listed here and become :func:`available` once their modules
exist and their dependencies are installed; :func:`register` adds or replaces an entry.

This module imports numpy and logogeo only. Planners never import ``eval``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from logogeo.config import ConfigError, check_min, make_config
from logogeo.registry import Registry

if TYPE_CHECKING:  # pragma: no cover
    from localizers.base import Estimate
    from logogeo.camera import PinholeCamera
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE2
    from logogeo.mount import CameraMount

__all__ = [
    "Plan",
    "PlanStatus",
    "Planner",
    "PlannerConfig",
    "BasePlanner",
    "ConfigError",
    "REGISTRY",
    "register",
    "create",
    "available",
    "registered",
    "config_class",
    "make_config",
    "goal_in_current_frame",
    "uses_localizer",
    "weights_digest",
]


class PlanStatus:
    """String constants for :attr:`Plan.status`."""

    OK = "ok"  #: a path towards the goal
    REACHED = "reached"  #: the (estimated) goal is within the planner's tolerance: stop
    NO_PATH = "no_path"  #: no path found: the waypoints turn the robot in place
    NO_POSE = "no_pose"  #: the estimate has no planar pose (no mount): nothing can be planned


@dataclass(eq=False)
class Plan:
    """What a planner returns for one frame.

    Attributes:
        waypoints: ``(N, 3)`` SE2 poses ``(x, y, theta)`` in the current chassis frame, metres and
            radians, ordered along the path (the first is at or near the origin). A turn in place
            is a few waypoints at ``(0, 0)`` with changing ``theta``.
        candidates: ``(C, N_c, 3)`` every sampled candidate trajectory (same frame), ``(0, 0, 3)`` when
            the planner samples none (``astar``).
        scores: ``(C,)`` critic scores of the candidates (higher is better), empty for ``astar``.
        goal: ``(2,)`` the goal in the current chassis frame as the planner saw it.
        status: one of :class:`PlanStatus` (``"ok"``, ``"reached"``, ``"no_path"``, ``"no_pose"``).
        cost: the planner's cost of the chosen path (metres for ``astar``), NaN when not defined.
        seconds: wall-clock time of :meth:`Planner.plan`.
        info: planner diagnostics (grid size, number of fused points, ...).
    """

    waypoints: np.ndarray
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    goal: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    status: str = PlanStatus.OK
    cost: float = float("nan")
    seconds: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 3:
            raise ValueError(f"Plan.waypoints must be (N, 3) SE2 poses (x, y, theta), got shape {w.shape}")
        if len(w) == 0:
            w = np.zeros((1, 3))
        self.waypoints = w
        c = np.asarray(self.candidates, dtype=np.float64)
        if c.size == 0:
            c = np.zeros((0, 0, 3))
        if c.ndim != 3 or c.shape[-1] != 3:
            raise ValueError(f"Plan.candidates must be (C, N, 3), got shape {c.shape}")
        self.candidates = c
        s = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        if len(s) != len(c):
            raise ValueError(f"Plan.scores has {len(s)} entries for {len(c)} candidates")
        self.scores = s
        self.goal = np.asarray(self.goal, dtype=np.float64).reshape(2)

    @property
    def se2(self) -> SE2:
        """The waypoints as a batched :class:`~logogeo.lie.SE2` of shape ``(N,)``."""
        from logogeo.lie import SE2

        w = self.waypoints
        return SE2.from_xytheta(w[:, 0], w[:, 1], w[:, 2])

    @property
    def end(self) -> np.ndarray:
        """``(2,)`` the last waypoint's position (current chassis frame)."""
        return self.waypoints[-1, :2].copy()

    @property
    def length(self) -> float:
        """Length of the waypoint polyline, metres."""
        return float(np.linalg.norm(np.diff(self.waypoints[:, :2], axis=0), axis=1).sum())


@runtime_checkable
class Planner(Protocol):
    """What every planner provides (structural: any object with these methods qualifies)."""

    def reset(self, camera: PinholeCamera, mount: CameraMount | None, goal_start: np.ndarray) -> None:
        """Start an episode: the camera, its mount (None: take the estimate's) and the goal ``(x, y)`` in
        the start chassis frame."""
        ...

    def plan(self, frame: RGBDFrame, estimate: Estimate) -> Plan:
        """Plan from this frame and the localizer's estimate of it."""
        ...


# ---------------------------------------------------------------------------------- configs
@dataclass
class PlannerConfig:
    """Options every planner shares (each planner's config dataclass extends this).

    Attributes:
        goal_tolerance: when the goal in the current frame is closer than this (metres), the plan
            is :attr:`PlanStatus.REACHED` (stop). Default 0.25 m.
    """

    goal_tolerance: float = 0.25

    def validate(self) -> None:
        """Raise :class:`ConfigError` for out-of-range values (subclasses extend this)."""
        check_min(self, 0, "goal_tolerance")


# ---------------------------------------------------------------------------------- base class
def goal_in_current_frame(estimate: Estimate, goal_start: np.ndarray) -> np.ndarray | None:
    """The goal ``(2,)`` in the current chassis frame from the estimate's planar pose (None without one)."""
    from logogeo.mount import goal_in_current

    if estimate.planar is None:
        return None
    return np.asarray(goal_in_current(estimate.planar, np.asarray(goal_start, float)[:2]), dtype=np.float64)


class BasePlanner(abc.ABC):
    """Shared skeleton: config handling, episode state, the goal in the current frame, timing.

    A subclass sets ``name`` and ``Config``, implements ``_plan(frame, estimate, goal) -> Plan``
    (``goal`` is the goal in the current chassis frame) and may override ``_reset()``.
    :meth:`plan` handles the cases every planner shares: no planar pose (``no_pose``: stay) and a
    goal within ``goal_tolerance`` (``reached``: stay), and fills in ``goal`` and ``seconds``.
    """

    name: ClassVar[str] = "?"
    Config: ClassVar[type[PlannerConfig]] = PlannerConfig
    uses_localizer: ClassVar[bool] = True
    """False for an end-to-end planner that ignores the localizer's estimate (it runs beside none)."""
    estimates_pose: ClassVar[bool] = False
    """True for a planner that keeps its own pose estimate (:meth:`pose_estimate`, e.g. logoplanner's odometry)."""

    def __init__(self, config: PlannerConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        self.config = make_config(self.Config, config, overrides, owner=self.name)
        self.camera: PinholeCamera | None = None
        self.mount: CameraMount | None = None
        self.goal_start = np.full(2, np.nan)
        self.steps = 0

    def reset(self, camera: PinholeCamera, mount: CameraMount | None, goal_start: np.ndarray) -> None:
        """Start an episode (see :class:`Planner`)."""
        g = np.asarray(goal_start, dtype=np.float64).reshape(-1)
        if g.shape[0] < 2 or not np.isfinite(g[:2]).all():
            raise ValueError(f"goal_start must be a finite (x, y) in the start chassis frame, got {goal_start!r}")
        self.camera = camera
        self.mount = mount
        self.goal_start = g[:2].copy()
        self.steps = 0
        self._reset()

    def plan(self, frame: RGBDFrame, estimate: Estimate) -> Plan:
        """Plan from one frame and its estimate (see :class:`Planner`)."""
        import time

        t0 = time.perf_counter()
        goal, p = self._begin_step(frame, estimate)
        if p is None:
            p = self._plan(frame, estimate, goal)
            p.goal = goal
        p.seconds = time.perf_counter() - t0
        return p

    def _begin_step(self, frame: RGBDFrame, estimate: Estimate) -> tuple[np.ndarray | None, Plan | None]:
        """The start every planning step shares: the reset check, the step count, the goal in the current
        frame, and the finished Plan when there is nothing to plan (no pose: NO_POSE; within the goal
        tolerance: REACHED, after :meth:`_observe`). Returns ``(goal, plan or None)``."""
        if self.camera is None:
            raise RuntimeError(f"{type(self).__name__}.plan() called before reset(camera, mount, goal_start)")
        self.steps += 1
        goal = goal_in_current_frame(estimate, self.goal_start)
        if goal is None:
            return None, Plan(np.zeros((1, 3)), status=PlanStatus.NO_POSE,
                              info={"reason": "estimate has no planar pose"})
        if float(np.hypot(*goal)) <= self.config.goal_tolerance:
            self._observe(frame, estimate)
            return goal, Plan(np.zeros((1, 3)), goal=goal, status=PlanStatus.REACHED, cost=0.0)
        return goal, None

    def _reset(self) -> None:  # pragma: no cover - trivial
        pass

    def pose_estimate(self) -> SE2 | None:
        """The planner's own estimate of ``T_start_base`` (planar, start chassis frame) after the last
        :meth:`plan`, or None for a planner that keeps none (it plans with the localizer's estimate)."""
        return None

    def _observe(self, frame: RGBDFrame, estimate: Estimate) -> None:
        """Take in a frame without planning (e.g. a map update while the goal is reached)."""

    @abc.abstractmethod
    def _plan(self, frame: RGBDFrame, estimate: Estimate, goal: np.ndarray) -> Plan: ...

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"


# ---------------------------------------------------------------------------------- registry
REGISTRY = Registry("planner", {
    "astar": ("planners.astar:AStarPlanner", ()),
    "diffusion": ("planners.diffusion:DiffusionPlanner", ("torch",)),
    "logoplanner": ("planners.logoplanner:LoGoPlanner", ("torch",)),
})
"""Every planner by name: ``create(name, config=None, **overrides)`` makes one (see
:class:`logogeo.registry.Registry`)."""
_REGISTRY = REGISTRY.entries  # name -> ("module:Class", (optional dependency modules,))

# the module's registry functions: planners.create("astar"), planners.available(), ...
register, create, config_class = REGISTRY.register, REGISTRY.create, REGISTRY.config_class
registered, available, weights_digest = REGISTRY.registered, REGISTRY.available, REGISTRY.weights_digest


def uses_localizer(name: str) -> bool:
    """Whether the registered planner reads the localizer's estimate (False: end to end, e.g. ``logoplanner``)."""
    return bool(getattr(REGISTRY.resolve(name), "uses_localizer", True))
