"""The navigation benchmark's closed loop as a ``gymnasium.Env``: RL and other policies plug in the usual way.

``import eval.gym_env`` registers ``"logogeo/Nav-v0"``::

    import gymnasium
    import eval.gym_env  # noqa: F401  (registers the id)

    env = gymnasium.make("logogeo/Nav-v0", width=64, height=48)    # the training scenes (split="train")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0.3, 0.1, 0.0])   # (v, w, stop)

:class:`NavEnv` steps the *same* world as :class:`eval.closed_loop.EpisodeRunner` and judges it by the same
rules, so a policy trained here is judged like the benchmark's planners:

- **episodes**: ``reset(seed=s)`` draws a family, a scene index and a pair index from the env's
  ``np_random`` and builds the episode of that :class:`~eval.episodes.EpisodeSpec` with
  :func:`eval.episodes.make_episode` (seeded mount and start/goal) on the env's ``split``: ``"train"`` by
  default, the learned planners' training scenes (``scene_seed(run_seed + planners.train_config.TRAIN_SEED,
  i)``, :data:`eval.episodes.TRAIN_SPLIT`), ``"val"`` or ``"test"`` (the benchmark's, for evaluation);
  ``reset(options={"episode": EpisodeSpec(...)})`` runs a given episode (a dict without ``"split"`` takes the
  env's). The world is the runner's (:meth:`EpisodeRunner.world_for`: same camera, same sensor profile; images
  and wheel odometry seeded with :func:`eval.episodes.episode_seed` as the benchmark loop seeds them).
- **observation** (``spaces.Dict``): ``"rgb"`` ``(H, W, 3)`` uint8; ``"depth"`` ``(H, W)`` float32 metres,
  0 = invalid; ``"intrinsics"`` ``(4,)`` float32 ``(fx, fy, cx, cy)`` in pixels; ``"goal"`` ``(2,)`` float32, the
  goal in the *start* chassis frame (x forward, y left), given once and constant over the episode, as the
  planners get it; ``"odometry"`` ``(3,)`` float64, the base's wheel odometry ``(x, y, theta)`` since the
  episode's start (metres, radians; noisy and, with the default ``kinect-v1`` profile, uncalibrated), what the
  benchmark's frames carry as :attr:`logogeo.io.RGBDFrame.odometry` (:attr:`logogeo.sim.World.odometry`).
  There is **no ground-truth pose** in the observation nor in ``info``: a policy must localize itself (from
  the images, the wheel odometry, or by dead reckoning of its own commands).
- **action** (``spaces.Box`` ``(3,)`` float32): ``(v, w, stop)``, forward speed in m/s in ``[0, v_max]`` (no
  reversing), turning rate in rad/s in ``[-w_max, w_max]``, the limits :meth:`logogeo.sim.World.step`
  enforces (:class:`logogeo.sim.config.Limits`; the benchmark's controller keeps ``|w|`` within
  ``Limits.w_eff``, about 0.52 rad/s, since photometric odometry breaks beyond a few degrees per frame), and
  ``stop`` in ``[0, 1]``: ``stop >= 0.5`` is the agent's stop (the planners' ``REACHED``): the robot stands
  (``(v, w)`` are ignored, ``(0, 0)`` is applied for the step) and, under the default success rule, the episode
  ends there (:mod:`eval.stop_rule`). Out-of-range finite actions are clipped to the box. An action that is not
  a ``(3,)`` array of real numbers (int or float; a list or tuple of three is fine), or holds a NaN or an
  infinity, is refused with a ValueError naming the component, the value and the expected shape, before the
  env's state changes (the episode goes on from where it was). One step applies the command for one control
  period, ``1 / Limits.rate`` = 0.1 s, with the world's collision checking (a colliding move is refused).
- **termination**, by the benchmark loop's own per-step stop and judge (:class:`eval.stop_rule.StopRule`,
  :func:`eval.nav_metrics.judge`, used by :class:`~eval.closed_loop.EpisodeRunner` too; :class:`NavSettings`),
  in its order: a refused move ends the episode as ``"collision"`` (unless ``allow_contacts``); else a **stop**
  (the stop action, or ``standstill_steps`` steps of ``|v| < standstill_v`` and ``|w| < standstill_w``) ends
  it as ``"success"`` when the robot is within the radius with the goal in sight
  (:func:`eval.nav_metrics.succeeded`), else as ``"stopped"``; else the stuck rule ends it as ``"stuck"``;
  else after ``max_seconds * rate`` steps it ends as ``"timeout"``. Success needs the stop: driving through
  the region is not a success. (``success_rule="oracle-stop"``: the old rule, success on entering the region;
  the stop action then only stands the robot for a step.) ``terminated`` is True for success, stopped and
  collision, ``truncated`` for stuck and timeout (neither is a state of the task, so value bootstrapping may
  continue). ``info["outcome"]`` is ``"running"`` until then.
- **reward** (for RL convenience only; the benchmark's metrics -- SR, SPL, NE -- never read it), per step::

      progress_scale * (d_prev - d_now) - step_penalty
      + success_bonus   (on success)
      - collision_penalty (on a collision, also with allow_contacts)

  where ``d`` is the geodesic distance from the robot's true position to the goal on the benchmark's
  navigation grid (``reward_distance="geodesic"``; a position on an inflated-obstacle cell keeps the last
  finite distance) or the straight-line distance (``"euclidean"``). The true pose is used for the reward
  only; it does not leave the env.

``info`` holds ``"outcome"``, ``"episode"`` (the spec's fields: family, scene, pair, seed, split), ``"steps"``,
``"contacts"`` and ``"stop_reason"`` (the benchmark row's: None, or at the stop that ended the episode
``"reached"`` for the stop action, ``"standstill"``, or ``"oracle"`` for an oracle-stop success); no pose.

:func:`make_vector_env` builds ``n`` of them as a ``gymnasium.vector.SyncVectorEnv`` (or
``AsyncVectorEnv``, one process each).

``import eval.gym_env`` needs gymnasium (the ``gym`` extra) and mujoco; nothing else in the package imports
this module.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from eval.closed_loop import EpisodeRunner, NavSettings
from eval.episodes import (
    ALL_SPLITS,
    DEFAULT_FAMILIES,
    TRAIN_SPLIT,
    EpisodeSpec,
    check_split,
    episode_seed,
    family_index,
    make_episode,
)
from eval.nav_metrics import judge
from eval.stop_rule import StopRule, stop_fields
from logogeo.config import ConfigError
from logogeo.sim.config import FOV_Y_DEG, Limits
from logogeo.sim.geodesic import sight_grid

__all__ = ["ENV_ID", "NavEnv", "make_vector_env"]

ENV_ID = "logogeo/Nav-v0"

_ACTION_NAMES = ("v, forward speed in m/s", "w, turning rate in rad/s", "stop, >= 0.5 to stop here")
"""The components of an action, as :meth:`NavEnv.step`'s errors name them."""


class NavEnv(gymnasium.Env):
    """The benchmark's closed loop as a gymnasium environment (see the module docstring).

    Args:
        families: the scene families to draw from (default the benchmark's, home and commercial).
        scenes, pairs: draw the scene index from ``range(scenes)`` and the pair from ``range(pairs)``.
        run_seed: the benchmark's run seed (``--seed``) of the drawn episodes' specs.
        split: the scene split of the drawn specs (:data:`eval.episodes.ALL_SPLITS`): ``"train"`` (the
            default: the learned planners' training scenes), ``"val"`` or ``"test"`` (the benchmark's held-out
            scenes).
        settings: the closed-loop settings (success radius, timeout, stuck rule, sensor, image size); the
            benchmark's defaults.
        width, height, max_seconds, sensor, mount: shortcuts that override those fields of ``settings``
            (``sensor``: a profile name of :data:`logogeo.sim.sensor.PROFILES`, e.g. "clean").
        reward_distance: ``"geodesic"`` or ``"euclidean"`` (progress term of the reward).
        progress_scale, step_penalty, success_bonus, collision_penalty: reward shaping.
        render_mode: None or ``"rgb_array"`` (:meth:`render` returns the last RGB frame).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(Limits().rate)}

    def __init__(self, families: Sequence[str] = DEFAULT_FAMILIES, scenes: int = 3, pairs: int = 2,
                 run_seed: int = 0, settings: NavSettings | None = None, *, split: str = TRAIN_SPLIT,
                 width: int | None = None, height: int | None = None, max_seconds: float | None = None,
                 sensor: str | None = None, mount: str | None = None,
                 reward_distance: str = "geodesic", progress_scale: float = 1.0, step_penalty: float = 0.01,
                 success_bonus: float = 10.0, collision_penalty: float = 10.0,
                 render_mode: str | None = None) -> None:
        s = settings if settings is not None else NavSettings()
        over = {k: v for k, v in (("width", width), ("height", height), ("max_seconds", max_seconds),
                                  ("sensor", sensor), ("mount", mount)) if v is not None}
        self.settings = dataclasses.replace(s, **over) if over else s
        self.families = tuple(families)
        for f in self.families:
            family_index(f)  # ConfigError for an unknown family
        if not self.families or scenes < 1 or pairs < 1:
            raise ConfigError(f"NavEnv needs a family, scenes >= 1 and pairs >= 1 "
                              f"(got {self.families}, {scenes}, {pairs})")
        if reward_distance not in ("geodesic", "euclidean"):
            raise ConfigError(f"reward_distance must be 'geodesic' or 'euclidean', got {reward_distance!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.scenes, self.pairs, self.run_seed = int(scenes), int(pairs), int(run_seed)
        self.split = check_split(split, ALL_SPLITS)
        self.reward_distance = reward_distance
        self.progress_scale, self.step_penalty = float(progress_scale), float(step_penalty)
        self.success_bonus, self.collision_penalty = float(success_bonus), float(collision_penalty)
        self.render_mode = render_mode
        self.limits = Limits()  # what World.step enforces (EpisodeRunner's worlds use the defaults)
        self._runner = EpisodeRunner([], self.settings)  # holds no planner: only its world cache is used
        self._max_steps = int(round(self.settings.max_seconds * self.limits.rate))

        from logogeo.camera import PinholeCamera

        h, w = self.settings.height, self.settings.width
        cam = PinholeCamera.from_fov(w, h, math.radians(FOV_Y_DEG))  # as EpisodeRunner.world_for makes it
        self._intrinsics = np.array([cam.fx, cam.fy, cam.cx, cam.cy], dtype=np.float32)
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": spaces.Box(0.0, np.inf, (h, w), np.float32),
            "intrinsics": spaces.Box(0.0, np.inf, (4,), np.float32),
            "goal": spaces.Box(-np.inf, np.inf, (2,), np.float32),
            "odometry": spaces.Box(-np.inf, np.inf, (3,), np.float64),
        })
        self.action_space = spaces.Box(np.array([0.0, -self.limits.w_max, 0.0], np.float32),
                                       np.array([self.limits.v_max, self.limits.w_max, 1.0], np.float32),
                                       dtype=np.float32)
        self._world: Any = None
        self._ep: Any = None
        self._spec: EpisodeSpec | None = None
        self._rgb: np.ndarray | None = None
        self._goal_start = np.zeros(2, np.float32)

    # ------------------------------------------------------------------ episode
    def _draw_spec(self) -> EpisodeSpec:
        r = self.np_random
        return EpisodeSpec(self.families[int(r.integers(len(self.families)))], int(r.integers(self.scenes)),
                           int(r.integers(self.pairs)), self.run_seed, self.split)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Start an episode: ``options={"episode": EpisodeSpec | dict}`` runs that one, else one is drawn."""
        super().reset(seed=seed)
        given = (options or {}).get("episode")
        if given is not None:
            spec = given if isinstance(given, EpisodeSpec) else EpisodeSpec(**{"split": self.split, **given})
            family_index(spec.family)
        else:
            spec = self._draw_spec()
        scene, world = self._runner.world_for(spec)
        scene, ep, mount = make_episode(spec, scene, world)
        # the episode set-up of EpisodeRunner.run
        world.set_mount(mount)
        world.rng = np.random.default_rng(episode_seed(spec))
        world.odometry_rng = np.random.default_rng([episode_seed(spec), 1])  # as the benchmark loop (Episode)
        world.reset(ep.start)
        self._world, self._ep, self._spec = world, ep, spec
        self._goal_w = np.asarray(ep.goal, float)
        self._goal_start = np.asarray(ep.to_start_frame(ep.goal), np.float32).reshape(2)
        self._poses = [world.pose]
        self._steps = 0
        self._contacts = 0
        self._outcome = "running"
        self._stop_rule = StopRule(self.settings)
        self._stop: str | None = None
        self._sight = sight_grid(scene)  # the success rule's line of sight (eval.nav_metrics.succeeded)
        self._geo: np.ndarray | None = None
        if self.reward_distance == "geodesic":
            from logogeo.sim import geodesic_from, navigation_grid

            self._grid = navigation_grid(scene)
            self._geo = geodesic_from(self._grid, self._goal_w)
        self._dist = self._distance(self._poses[-1])
        if not math.isfinite(self._dist):
            self._dist = float(ep.geodesic)
        return self._observe(), self._info()

    def _distance(self, pose: np.ndarray) -> float:
        """Distance to the goal for the reward (true position; never returned)."""
        if self._geo is None:
            return float(np.hypot(*(pose[:2] - self._goal_w)))
        ix, iy = self._grid.world_to_cell(pose[:2])
        ny, nx = self._geo.shape
        if 0 <= ix < nx and 0 <= iy < ny and math.isfinite(self._geo[iy, ix]):
            return float(self._geo[iy, ix])
        return math.nan

    def _observe(self) -> dict[str, np.ndarray]:
        rgb, depth = self._world.render()
        self._rgb = rgb
        return {"rgb": rgb, "depth": depth.astype(np.float32, copy=False), "intrinsics": self._intrinsics.copy(),
                "goal": self._goal_start.copy(), "odometry": np.asarray(self._world.odometry, np.float64)}

    def _info(self) -> dict[str, Any]:
        assert self._spec is not None
        return {"outcome": self._outcome, "episode": dataclasses.asdict(self._spec), "steps": self._steps,
                "contacts": self._contacts, "stop_reason": self._stop}

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Apply ``(v, w)`` for one control period, or stand for it at a stop (``stop >= 0.5``); the rules of the
        benchmark loop (its stop and judge) decide the end.

        Out-of-range finite values are clipped to :attr:`action_space`; ValueError, before anything changes,
        for an action that is not of shape ``(3,)``, not real numbers (dtype kind other than int or float), or
        holds a NaN or an infinity (naming the component, its value and the expected shape)."""
        if self._world is None:
            raise RuntimeError("NavEnv.step before reset")
        if self._outcome != "running":
            raise RuntimeError(f"NavEnv.step after the episode ended ({self._outcome}); call reset")
        a = np.clip(self._check_action(action), self.action_space.low, self.action_space.high)
        s = self.settings
        declared = bool(a[2] >= 0.5)
        v, w = (0.0, 0.0) if declared else (float(a[0]), float(a[1]))  # the stop: the robot stands (REACHED)
        hit = self._world.step(v, w)
        self._steps += 1
        self._poses.append(self._world.pose)
        pose = self._poses[-1]
        if hit:
            self._contacts += 1
        # the benchmark loop's own stop and judge (Episode.act): collision, the stop (success / stopped), stuck, timeout
        stop = self._stop_rule.update(v, w, declared)
        self._outcome = judge(self._poses, hit, self._goal_w, self._steps, self._max_steps, s, self._sight,
                              stop) or "running"
        if self._outcome != "running":  # the benchmark row's stop_reason
            self._stop = stop_fields(self._outcome, stop, pose, self._steps, self._goal_w, s)["stop_reason"]
        d = self._distance(pose)
        if not math.isfinite(d):
            d = self._dist
        reward = self.progress_scale * (self._dist - d) - self.step_penalty
        self._dist = d
        if self._outcome == "success":
            reward += self.success_bonus
        if hit:
            reward -= self.collision_penalty
        terminated = self._outcome in ("success", "stopped", "collision")
        truncated = self._outcome in ("stuck", "timeout")
        return self._observe(), float(reward), terminated, truncated, self._info()

    def _check_action(self, action: Any) -> np.ndarray:
        """``action`` as a float64 ``(3,)`` array ``(v, w, stop)``, or ValueError (nothing has changed yet) when it is
        not one of real numbers, or a component is NaN or infinite (naming the component and its value)."""
        shape = self.action_space.shape
        try:
            a = np.asarray(action)
        except (TypeError, ValueError) as exc:  # ragged nesting and the like
            raise ValueError(f"NavEnv.step: the action must be an array of shape {shape} (v, w, stop), got "
                             f"{action!r} ({exc})") from None
        if a.shape != shape:
            raise ValueError(f"NavEnv.step: the action must have shape {shape} (v, w, stop): forward speed in m/s, "
                             f"turning rate in rad/s, stop (>= 0.5: stop here); got shape {a.shape}: {action!r}")
        if a.dtype.kind not in "iuf":
            raise ValueError(f"NavEnv.step: the action must be real numbers (an int or float array of shape "
                             f"{shape}), got dtype {a.dtype} (kind {a.dtype.kind!r}): {action!r}")
        a = a.astype(np.float64)
        for i, name in enumerate(_ACTION_NAMES):
            if not math.isfinite(a[i]):
                raise ValueError(f"NavEnv.step: action component {i} ({name}) is {a[i]}, must be finite "
                                 f"(action {action!r}, shape {shape}); the env's state is unchanged")
        return a

    def render(self) -> np.ndarray | None:
        """The last RGB frame for ``render_mode="rgb_array"`` (None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        return None if self._rgb is None else self._rgb.copy()

    def close(self) -> None:
        """Free the renderer."""
        self._runner.close()
        self._world = None
        super().close()


def make_vector_env(n: int, *, asynchronous: bool = False, **kwargs: Any) -> gymnasium.vector.VectorEnv:
    """``n`` :class:`NavEnv` (made with ``kwargs``) as a ``SyncVectorEnv``, or an ``AsyncVectorEnv`` (a process
    each) with ``asynchronous=True``. ``reset(seed=s)`` seeds env ``i`` with ``s + i``."""
    if n < 1:
        raise ConfigError(f"make_vector_env needs n >= 1, got {n}")

    def make() -> NavEnv:
        return NavEnv(**kwargs)

    fns = [make] * int(n)
    return gymnasium.vector.AsyncVectorEnv(fns) if asynchronous else gymnasium.vector.SyncVectorEnv(fns)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="eval.gym_env:NavEnv")
