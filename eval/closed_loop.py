"""The closed loop of the navigation benchmark: one planner with one localizer on one episode, at 10 Hz.

One step (``limits.rate`` = 10 Hz) of :meth:`EpisodeRunner.run`:

1. render the RGB-D frame at the robot's true pose; the frame carries the base's wheel odometry
   (``World.odometry``) and no ground truth (only a privileged localizer, the oracle or ``drifted``, is
   told the true pose, by :func:`localizers.base.feed`);
2. ``estimate = localizer.update(frame)`` (through ``feed``);
3. ``plan = planner.plan(frame, estimate)`` (the goal was given once, in the start chassis frame;
   the planner moves it into the current frame with the *estimated* pose);
4. pure pursuit (:mod:`eval.controller`) turns the plan's first waypoints into ``(v, w)`` (``(0, 0)`` when the
   plan is ``REACHED``: the planner's stop);
5. ``world.step(v, w)`` moves the robot with collision checking (a colliding move is refused);
6. the stop (:class:`eval.stop_rule.StopRule`: REACHED, or a standstill of the commands) and the judge.

Termination: under the default success rule ``"stop"`` the episode runs until the robot stops (a success
within the radius with the goal in sight, else ``"stopped"``), a collision (unless ``allow_contacts``), stuck or
the timeout; ``"oracle-stop"`` ends it as a success on entering the region (:mod:`eval.stop_rule`,
:mod:`eval.nav_metrics`). The episode row holds the outcome, the stop and the metrics (SPL, NE, PE, timings);
with an output folder the runner also writes the episode's trajectory (``trajectories/*.npz``), its
path over the map (``paths/*.png``) and, for a ``record`` job, ``episode.gif``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eval.controller import PurePursuit
from eval.episodes import (
    NO_LOCALIZER,
    EpisodeSpec,
    NavJob,
    episode_seed,
    make_episode,
    parse_localizer,
    split_scene_seed,
)
from eval.nav_metrics import judge, shortest_to_region, spl, start_outcome
from eval.nav_settings import NavSettings
from eval.stop_rule import StopRule, plan_horizon, stop_fields
from logogeo.lie.matrix import xytheta_act, xytheta_act_inverse
from logogeo.sim.config import FOV_Y_DEG
from logogeo.sim.geodesic import sight_grid
from planners.base import PlanStatus

__all__ = ["NavSettings", "EpisodeRunner", "Episode", "WorldSlot"]


@dataclass
class _Trace:
    """What one episode records step by step."""

    poses: list[np.ndarray]
    est_xy: list[np.ndarray] = field(default_factory=list)
    pe: list[float] = field(default_factory=list)
    pe_est: list[float] = field(default_factory=list)
    goal_err: list[float] = field(default_factory=list)
    pose_source: str = ""
    plan_ms: list[float] = field(default_factory=list)
    loc_ms: list[float] = field(default_factory=list)
    loop_ms: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    frames: list[dict[str, Any]] = field(default_factory=list)
    lost: int = 0
    mount: str = "none"  # the mount the localizer used at the last step: "given", "estimated" or "none"
    planner_mount: str = "none"  # the mount the planner used: "given" (reset with the true one) or the estimate's
    contacts: int = 0
    outcome: str = "timeout"
    horizon: list[float] = field(default_factory=list)  # each plan's horizon (eval.stop_rule.plan_horizon), m
    stop: str | None = None  # the stop (StopRule.update) of the step that ended the episode


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


class WorldSlot:
    """One world at a time: the (scene, world) of a spec, reused while consecutive episodes share the scene."""

    def __init__(self, settings: NavSettings) -> None:
        self.settings = settings
        self.key: tuple[str, int, int, str] | None = None
        self.scene: Any = None
        self.world: Any = None

    def close(self) -> None:
        """Free the renderer."""
        if self.world is not None:
            self.world.close()
        self.world = None
        self.key = None

    def world_for(self, spec: EpisodeSpec) -> tuple[Any, Any]:
        from logogeo.camera import PinholeCamera
        from logogeo.sim import World, make_scene

        key = (spec.family, spec.scene, spec.seed, spec.split)
        if key != self.key:
            self.close()
            self.scene = make_scene(spec.family, split_scene_seed(spec.split, spec.seed, spec.scene))
            s = self.settings
            cam = PinholeCamera.from_fov(s.width, s.height, math.radians(FOV_Y_DEG))
            self.world = World(self.scene, camera=cam, sensor=s.sensor)
            self.key = key
        return self.scene, self.world


class Episode:
    """One episode in progress: its world, localizer, planner and trace, stepped by :meth:`sense` and :meth:`act`.

    The one-at-a-time loop (:meth:`EpisodeRunner.run`) and the lockstep one (:class:`eval.batched.BatchedRunner`)
    both drive episodes through these calls; only who calls ``planner.plan`` differs (the batched runner
    plans the learned planners of all its episodes in one forward).
    """

    def __init__(self, job: NavJob, slot: WorldSlot, planner: Any, settings: NavSettings,
                 configs: dict[str, dict[str, Any]], controller: PurePursuit) -> None:
        import localizers

        spec = job.episode
        self.job, self.settings, self.planner, self.controller = job, settings, planner, controller
        scene, world = slot.world_for(spec)
        self.scene, ep, mount = make_episode(spec, scene, world)
        self.world, self.ep, self.mount = world, ep, mount
        world.set_mount(mount)
        world.rng = np.random.default_rng(episode_seed(spec))
        world.odometry_rng = np.random.default_rng([episode_seed(spec), 1])  # the wheel odometry's own stream
        name, loc_cfg, self.drift = parse_localizer(job.localizer)
        loc = localizers.create(name, **{**configs.get(name, {}), **loc_cfg})
        if hasattr(loc.config, "seed"):
            loc.config.seed = episode_seed(spec)
        self.loc = loc
        world.reset(ep.start)
        given = mount if settings.mount == "given" else None  # "estimated": from the floor
        loc.reset(world.camera, given)
        planner.reset(world.camera, given, ep.to_start_frame(ep.goal))
        self.planner_given = given is not None
        self.t_start = time.perf_counter()
        self.goal_w = np.asarray(ep.goal, float)
        self.trace = tr = _Trace(poses=[world.pose])
        self.sight = sight_grid(self.scene)
        self.max_steps = int(round(settings.max_seconds * world.limits.rate))
        # an end-to-end planner that estimates its own pose fills the pose columns with it (not the oracle's)
        self.own = job.localizer == NO_LOCALIZER and bool(getattr(planner, "estimates_pose", False))
        tr.pose_source = "planner" if self.own else f"localizer:{job.localizer}"
        self.k = 0
        self.done = False
        self.stop_rule = StopRule(settings)
        first = start_outcome(tr.poses[0], self.goal_w, settings, self.sight)  # oracle-stop only: starts in region
        if first is not None:
            tr.outcome, self.done = first, True
        elif self.max_steps <= 0:
            self.done = True
        self._t0 = self._sense_s = 0.0
        self._images: tuple[np.ndarray, np.ndarray] | None = None

    def sense(self) -> tuple[Any, Any]:
        """Render this step's frame and localize: ``(frame, estimate)`` for the planner."""
        from localizers.base import feed
        from logogeo.io import RGBDFrame

        world, tr = self.world, self.trace
        self._t0 = time.perf_counter()
        rgb, depth = world.render()
        # no ground truth on the frame: feed tells it to a privileged localizer (oracle, drifted) only
        frame = RGBDFrame(timestamp=self.k * (1.0 / world.limits.rate), rgb=rgb, depth=depth, camera=world.camera,
                          index=self.k, odometry=world.odometry)
        est = feed(self.loc, frame, truth=world.T_world_cam)
        tr.mount = "none" if est.mount is None else "estimated" if est.mount_estimated else "given"
        # a planner reset without a mount lifts depth through the estimate's (see planners.base.Planner.reset)
        tr.planner_mount = "given" if self.planner_given else tr.mount
        tr.lost += 0 if self.own else int(not est.ok)  # LOST, or any status that is not a confident estimate
        tr.loc_ms.append(est.seconds * 1e3)
        self._images = (rgb, depth)
        self._sense_s = time.perf_counter() - self._t0
        return frame, est

    def act(self, plan: Any, est: Any) -> bool:
        """Record the plan, drive it (pure pursuit; a ``REACHED`` plan: ``(0, 0)``, the planner's stop), step the
        world, take the stop (:class:`~eval.stop_rule.StopRule`) and judge; True when the episode ended.
        The step's time (``loop_ms``) is this episode's own: :meth:`sense`, ``plan.seconds`` (with its share
        of a batched forward) and this call up to the world step."""
        t_act = time.perf_counter()
        tr, world, goal_w, k = self.trace, self.world, self.goal_w, self.k
        pose = tr.poses[-1]
        tr.plan_ms.append(plan.seconds * 1e3)
        tr.statuses[plan.status] = tr.statuses.get(plan.status, 0) + 1
        end_w = xytheta_act(pose, plan.end)  # where the plan ends, placed with the true pose
        tr.pe.append(float(np.hypot(*(end_w - goal_w))))
        tr.horizon.append(plan_horizon(plan.waypoints))
        ok_goal = bool(np.isfinite(plan.goal).all())
        tr.pe_est.append(float(np.hypot(*(plan.end - plan.goal))) if ok_goal else math.nan)
        true_goal = xytheta_act_inverse(pose, goal_w)  # the true goal in the true current chassis frame
        tr.goal_err.append(float(np.hypot(*(plan.goal - true_goal))) if ok_goal else math.nan)
        planar = self.planner.pose_estimate() if self.own else est.planar
        tr.lost += int(self.own and planar is None)
        # the estimate is in the start chassis frame; a step without one repeats nothing (NaN)
        tr.est_xy.append(xytheta_act(self.ep.start, np.asarray(planar.xytheta)[:2]) if planar is not None
                         else np.full(2, np.nan))
        declared = plan.status == PlanStatus.REACHED
        v, w = (0.0, 0.0) if declared else self.controller.command(plan.waypoints)
        hit = world.step(v, w)
        tr.loop_ms.append((self._sense_s + plan.seconds + time.perf_counter() - t_act) * 1e3)
        if self.job.record and k % 3 == 0 and len(tr.frames) < 200:
            rgb, depth = self._images
            tr.frames.append({"rgb": rgb, "depth": depth, "pose": pose.copy(),
                              "plan": xytheta_act(pose, plan.waypoints[:, :2]), "status": plan.status})
        self._images = None
        tr.poses.append(world.pose)
        tr.contacts += int(hit)
        self.k = k + 1
        stop = self.stop_rule.update(v, w, declared)
        outcome = judge(tr.poses, hit, goal_w, k + 1, self.max_steps, self.settings, self.sight, stop)
        if outcome is not None:
            tr.outcome, tr.stop, self.done = outcome, stop, True
        return self.done

    def row(self, out: Path | None = None) -> dict[str, Any]:
        """The episode row (and, with ``out``, its trajectory, plot and GIF)."""
        row = _row(self.job, self.scene, self.ep, self.mount, self.drift, self.trace, self.settings,
                   1.0 / self.world.limits.rate)
        row["wall_s"] = time.perf_counter() - self.t_start
        if out is not None:
            _write(out, self.job, self.scene, self.ep, self.trace, row)
        return row


class EpisodeRunner:
    """Runs episodes one at a time; holds the planners (made once, e.g. loading checkpoints once) and the
    current world.

    Args:
        planner_names: the planners to hold (made with :func:`planners.create`).
        settings: the closed-loop settings.
        configs: per-name config overrides, ``{"astar": {...}, "kiss-icp": {...}}``.
        out: output folder for the per-episode plots, trajectories and the GIF (None: none written).
    """

    def __init__(self, planner_names: Sequence[str], settings: NavSettings = NavSettings(),
                 configs: dict[str, dict[str, Any]] | None = None, out: Path | None = None) -> None:
        import planners

        self.settings = settings
        self.configs = dict(configs or {})
        self.planners = {n: planners.create(n, **self.configs.get(n, {})) for n in planner_names}
        self.out = Path(out) if out is not None else None
        self.controller = PurePursuit(settings.controller)
        self._slot = WorldSlot(settings)

    def close(self) -> None:
        """Free the renderer."""
        self._slot.close()

    def world_for(self, spec: EpisodeSpec) -> tuple[Any, Any]:
        """The (scene, world) of a spec, reused while consecutive jobs share the scene."""
        return self._slot.world_for(spec)

    def planner(self, name: str) -> Any:
        """The held planner ``name`` (made on first use when not among ``planner_names``)."""
        if name not in self.planners:
            import planners

            self.planners[name] = planners.create(name, **self.configs.get(name, {}))
        return self.planners[name]

    def start(self, job: NavJob) -> Episode:
        """Set up one job's episode in this runner's world with its held planner."""
        return Episode(job, self._slot, self.planner(job.planner), self.settings, self.configs, self.controller)

    def run(self, job: NavJob) -> dict[str, Any]:
        """Run one job; returns its episode row (and writes its plot and, for ``record``, the GIF)."""
        e = self.start(job)
        while not e.done:
            frame, est = e.sense()
            e.act(e.planner.plan(frame, est), est)
        return e.row(self.out)


def _row(job: NavJob, scene: Any, ep: Any, mount: Any, drift: float | None, tr: _Trace, settings: NavSettings,
         dt: float) -> dict[str, Any]:
    """The episode row (``wall_s`` is added by :meth:`Episode.row`). ``mount``: what the localizer used ("given",
    "estimated" from the floor, "none"); ``planner_mount``: what the planner lifted depth with ("given": the
    true mount at reset; otherwise the estimate's); an end-to-end planner reads no mount (its backbone
    predicts the camera pose): "estimated" in both."""
    goal_w = np.asarray(ep.goal, float)
    P = np.array(tr.poses)
    length = float(np.linalg.norm(np.diff(P[:, :2], axis=0), axis=1).sum())
    success = tr.outcome == "success"
    stopped = stop_fields(tr.outcome, tr.stop, P[-1], len(P) - 1, goal_w, settings)  # the episode ends at the stop
    shortest = shortest_to_region(scene, ep, settings.success_radius)
    final_err = drift_pct = None
    have = [i for i, e in enumerate(tr.est_xy) if np.isfinite(e).all()]
    if have:  # the last step with an estimate: its error and that error per metre driven so far
        i = have[-1]
        final_err = float(np.hypot(*(tr.est_xy[i] - P[i, :2])))
        driven = float(np.linalg.norm(np.diff(P[:i + 1, :2], axis=0), axis=1).sum())
        drift_pct = 100.0 * final_err / driven if driven > 0 else None
    last = lambda v: float(v[-1]) if v and math.isfinite(v[-1]) else None  # noqa: E731  (the final step)
    # PE and its horizon: the last plan that goes somewhere (a stop's plan, REACHED, has horizon 0)
    moving = next((i + 1 for i in range(len(tr.horizon) - 1, -1, -1) if tr.horizon[i] > 0), len(tr.horizon))
    return {
        **job.fields(), "status": "ok", "scene_seed": int(scene.seed),
        "layout": scene.layout,
        "drift_pct": drift, "mount": tr.mount if job.localizer != NO_LOCALIZER else "estimated",
        "planner_mount": "estimated" if job.localizer == NO_LOCALIZER else tr.planner_mount,
        "mount_height_m": mount.height, "mount_pitch_deg": math.degrees(mount.pitch),
        "geodesic_m": float(ep.geodesic), "euclidean_m": float(np.hypot(*(ep.start[:2] - goal_w))),
        "outcome": tr.outcome, "success": success, "success_rule": settings.success_rule, **stopped,
        "shortest_m": shortest, "spl": spl(success, shortest, length),
        "ne_m": float(np.hypot(*(P[-1, :2] - goal_w))),  # at the stop (the final pose), or the end without one
        "pe_m": last(tr.pe[:moving]), "plan_horizon_m": last(tr.horizon[:moving]), "pe_est_m": last(tr.pe_est[:moving]),
        "goal_err_m": last(tr.goal_err),
        "goal_err_mean_m": float(np.nanmean(tr.goal_err)) if np.isfinite(tr.goal_err).any() else None,
        "path_length_m": length, "steps": len(tr.poses) - 1, "sim_seconds": (len(tr.poses) - 1) * dt,
        "collisions": tr.contacts, "ms_per_step": _mean(tr.plan_ms),
        "loc_ms_per_step": _mean(tr.loc_ms),
        "loop_ms_per_step": _mean(tr.loop_ms),
        "lost_frames": tr.lost, "final_pose_error_m": final_err, "pose_drift_pct": drift_pct,
        "pose_source": tr.pose_source,
        "no_path_steps": tr.statuses.get("no_path", 0),
    }


def _write(out: Path, job: NavJob, scene: Any, ep: Any, tr: _Trace, row: dict[str, Any]) -> None:
    """The episode's trajectory, its plot and (for a ``record`` job) the GIF; a plot never loses an episode."""
    from eval.plots import plot_episode, write_gif

    spec = job.episode
    P = np.array(tr.poses)
    xy_est = np.array(tr.est_xy).reshape(-1, 2)
    xy_est = xy_est[np.isfinite(xy_est).all(axis=1)]
    try:
        _save_trajectory(out / "trajectories" / f"{job.stem}.npz", P, xy_est, ep)
        plot_episode(scene, ep, P, xy_est, out / "paths" / f"{job.stem}.png", row)
        if job.record and tr.frames:
            write_gif(scene, ep, tr.frames, out / "episode.gif", title=f"{job.planner} / {job.localizer} / "
                      f"{spec.family} s{spec.scene} p{spec.pair}: {tr.outcome}")
    except Exception as exc:
        row["plot_error"] = f"{type(exc).__name__}: {exc}"


def _save_trajectory(path: Path, poses: np.ndarray, est_xy: np.ndarray, ep: Any) -> None:
    import io

    from logogeo.atomic import atomic_write

    buf = io.BytesIO()
    np.savez_compressed(buf, poses=poses, est_xy=est_xy, start=ep.start, goal=ep.goal, expert_path=ep.path)
    atomic_write(path, buf.getvalue())
