"""Closed-loop navigation: every planner × localizer on held-out scenes of both families, at 10 Hz.

``logogeo navigate`` (``navigate_command``) runs a grid of planners × localizers × episodes in the
embedded MuJoCo world (:mod:`logogeo.sim`). One step of the loop (``limits.rate`` = 10 Hz):

1. render the RGB-D frame at the robot's true pose (ground truth goes with the frame, for the oracle);
2. ``estimate = localizer.update(frame)``;
3. ``plan = planner.plan(frame, estimate)`` (the goal was given once, in the start chassis frame;
   the planner moves it into the current frame with the *estimated* pose);
4. pure pursuit (:mod:`eval.controller`) turns the plan's first waypoints into ``(v, w)``;
5. ``world.step(v, w)`` moves the robot with collision checking (a colliding move is refused).

Termination: **success** when the true position is within ``success_radius`` (1.0 m) of the goal;
**collision** (a failure) at the first refused move, unless ``--allow-contacts`` (contacts are
counted and the episode goes on); **stuck** when the robot moved less than ``stuck_distance``
(0.1 m) over ``stuck_window`` (30) steps while turning less than ``stuck_turn`` (0.5 rad) net, or
moved less than ``stuck_distance`` over ``4 * stuck_window`` steps whatever it turned (turning on the
spot towards a new heading is not being stuck, spinning for 12 s is; ``stuck_turn=0`` gives the plain
rule); **timeout** after ``max_seconds`` (120 s).

Episodes: scene ``i`` of family ``f`` is ``make_scene(f, scene_seed(seed + HELDOUT_SEED_OFFSET, i))``,
a seed range that training data (``logogeo.sim.generate`` with seeds below 2^20) never uses; pair
``j`` draws its camera mount (:func:`logogeo.sim.sample_mount`) and its start/goal
(:func:`logogeo.sim.sample_episode`, 4-10 m geodesic) from
``default_rng(SeedSequence([seed, family_index, i, j]))``.

Metrics per episode (``episodes/results.json``, written atomically row by row, keyed by planner,
localizer, family, scene, pair, so a rerun resumes) and per planner × localizer × family
(``results.json`` / ``results.csv``):

- SR: success rate; SPL: ``success * shortest / max(path length, shortest)`` where ``shortest`` is
  the grid geodesic length of the shortest path from the start into the success disc (1 m round the
  goal: the goal's own geodesic ``geodesic_m`` would put every success at SPL 1, since episodes end on
  entering the disc); bootstrap 95 % intervals on both;
- NE: final distance to the goal (metres);
- PE: distance from the end of the planned trajectory to the goal, averaged over the steps; the
  plan is placed in the world with the *true* pose (``pe_m``: what the plan would reach), and in the
  planner's own frame (``pe_est_m``: against the goal as the planner saw it);
- collisions (contact events), ms per step (planning time; localizer and loop times beside it).

Outputs under ``--out``: ``table.md`` (Table I of the LoGoPlanner paper: planner rows, oracle ✓ /
estimated × localization, Home and Commercial SR and SPL, then every metric), ``results.json``,
``results.csv``, ``episodes/``, ``paths/`` (every episode's path over its map), ``episode.gif`` (one
episode: RGB, depth, map with the plan), and ``drift_sweep.png`` with ``--drift-sweep``.

The localizer name ``drifted@S`` is the oracle with a random-walk drift of ``S`` percent per metre
(:mod:`localizers.drifted`); ``--drift-sweep 0,1,2,5,10`` adds one per strength.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import typer

from eval.controller import PurePursuit, PurePursuitConfig
from eval.engines import import_ray, process_pool
from eval.options import load_name_configs, split_names
from eval.results import ResultsTable, markdown_table

__all__ = [
    "HELDOUT_SEED_OFFSET",
    "NavSettings",
    "NavJob",
    "EpisodeSpec",
    "EpisodeRunner",
    "make_episode",
    "parse_localizer",
    "summarize",
    "bootstrap_ci",
    "run_navigation",
    "navigate_command",
    "table_one",
]

HELDOUT_SEED_OFFSET = 1 << 20
"""Scene seeds of the benchmark are ``scene_seed(seed + HELDOUT_SEED_OFFSET, i)``: held out from training."""

EPISODE_KEY = ("planner", "localizer", "family", "scene", "pair", "weights")
SUMMARY_KEY = ("planner", "localizer", "family")
DEFAULT_FAMILIES = ("home", "commercial")


@dataclass(frozen=True)
class NavSettings:
    """Everything about the closed loop that is not a planner, a localizer or an episode.

    Attributes:
        success_radius: success when the true position is this close to the goal, metres. 1.0.
        max_seconds: timeout, seconds of simulated time. 120.
        stuck_window, stuck_distance, stuck_turn: stuck when the robot moved less than
            ``stuck_distance`` metres over ``stuck_window`` steps and turned less than ``stuck_turn``
            radians net, or moved less than ``stuck_distance`` over ``4 * stuck_window`` steps.
            30, 0.1, 0.5 (``stuck_turn=0``: plain "moved < 0.1 m over 30 steps").
        allow_contacts: a collision does not end the episode (contacts are counted). False.
        noise: sensor noise on depth and RGB (``logogeo.sim.NoiseSpec``). False.
        width, height: image size (fovy 58 degrees). 160, 120.
        controller: pure-pursuit gains.
    """

    success_radius: float = 1.0
    max_seconds: float = 120.0
    stuck_window: int = 30
    stuck_distance: float = 0.1
    stuck_turn: float = 0.5
    allow_contacts: bool = False
    noise: bool = False
    width: int = 160
    height: int = 120
    controller: PurePursuitConfig = field(default_factory=PurePursuitConfig)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EpisodeSpec:
    """Which episode: family, scene index, pair index and the run seed."""

    family: str
    scene: int
    pair: int
    seed: int = 0


@dataclass(frozen=True)
class NavJob:
    """One planner with one localizer on one episode."""

    planner: str
    localizer: str  # a registry name, or "drifted@S"
    episode: EpisodeSpec
    record: bool = False  # keep the frames for the GIF
    weights: str | None = None  # digests of the learned checkpoints in the loop ("diffusion:1a2b..."), else None

    @property
    def key(self) -> tuple[Any, ...]:
        """The episode-table key (a retrained checkpoint makes a new job, never a resume)."""
        e = self.episode
        return (self.planner, self.localizer, e.family, e.scene, e.pair, self.weights)


NO_LOCALIZER = "none"
"""The localizer label of an end-to-end planner's rows (``planners.uses_localizer(name)`` is False): such a
planner runs once per episode whatever ``--localizers`` and ``--drift-sweep`` say, since it never reads
the estimate; the drift-sweep plot draws it as a flat line."""


def parse_localizer(label: str) -> tuple[str, dict[str, Any], float | None]:
    """``"kiss-icp"`` -> ``("kiss-icp", {}, None)``; ``"drifted@5"`` -> ``("drifted", {"strength_pct": 5.0}, 5.0)``."""
    if "@" in label:
        name, _, s = label.partition("@")
        if name != "drifted":
            raise ValueError(f"only the 'drifted' localizer takes a strength ('drifted@5'), got {label!r}")
        try:
            strength = float(s)
        except ValueError:
            raise ValueError(f"bad drift strength in {label!r}: expected e.g. 'drifted@5' "
                             "(percent per metre)") from None
        return "drifted", {"strength_pct": strength}, strength
    if label == "drifted":
        return "drifted", {}, 1.0
    if label == NO_LOCALIZER:  # an end-to-end planner: the loop runs the oracle beside it, unread
        return "oracle", {}, None
    return label, {}, None


def _family_index(family: str) -> int:
    from logogeo.sim import FAMILIES

    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; expected one of {FAMILIES}")
    return FAMILIES.index(family)


def heldout_scene_seed(seed: int, scene: int) -> int:
    """The scene seed of benchmark scene ``scene`` for run seed ``seed`` (held out from training seeds)."""
    from logogeo.sim import scene_seed

    return scene_seed(int(seed) + HELDOUT_SEED_OFFSET, int(scene))


def make_episode(spec: EpisodeSpec, scene: Any = None, world: Any = None) -> tuple[Any, Any, Any]:
    """The ``(scene, episode, mount)`` of a spec (deterministic in the spec).

    ``scene`` may be passed when already built; ``world`` (a :class:`logogeo.sim.World` of that scene)
    lets the start/goal draw reject expert paths that collide in MuJoCo.
    """
    from logogeo.sim import EpisodeError, make_scene, navigation_grid, sample_episode, sample_mount

    if scene is None:
        scene = make_scene(spec.family, heldout_scene_seed(spec.seed, spec.scene))
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), _family_index(spec.family), int(spec.scene),
                                                        int(spec.pair)]))
    mount = sample_mount(rng)
    grid = navigation_grid(scene)
    for _ in range(10):
        ep = sample_episode(grid, rng)
        if world is None or not any(world.collides(p) for p in ep.poses[:: max(1, len(ep.poses) // 50)]):
            return scene, ep, mount
    raise EpisodeError(f"{spec}: every sampled expert path collides in MuJoCo")


def _episode_seed(spec: EpisodeSpec) -> int:
    return int(np.random.SeedSequence([int(spec.seed), _family_index(spec.family), spec.scene, spec.pair, 7])
               .generate_state(1)[0] >> 1)


def _world_from_start(start: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points ``(..., 2)`` of the start chassis frame in the world (start pose ``(x, y, theta)``)."""
    c, s = math.cos(start[2]), math.sin(start[2])
    xy = np.asarray(xy, float)
    return np.stack([start[0] + c * xy[..., 0] - s * xy[..., 1], start[1] + s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def _compose_xy(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return _world_from_start(pose, xy)


# ------------------------------------------------------------------------------------ the loop
class EpisodeRunner:
    """Runs episodes; holds the planners (made once, e.g. loading checkpoints once) and the current world.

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
        self._scene_key: tuple[str, int, int] | None = None
        self._scene: Any = None
        self._world: Any = None

    def close(self) -> None:
        """Free the renderer."""
        if self._world is not None:
            self._world.close()
        self._world = None
        self._scene_key = None

    def world_for(self, spec: EpisodeSpec) -> tuple[Any, Any]:
        """The (scene, world) of a spec, reused while consecutive jobs share the scene."""
        from logogeo.camera import PinholeCamera
        from logogeo.sim import NoiseSpec, World, make_scene

        key = (spec.family, spec.scene, spec.seed)
        if key != self._scene_key:
            self.close()
            self._scene = make_scene(spec.family, heldout_scene_seed(spec.seed, spec.scene))
            s = self.settings
            cam = PinholeCamera.from_fov(s.width, s.height, math.radians(58.0))
            self._world = World(self._scene, camera=cam, noise=NoiseSpec() if s.noise else None)
            self._scene_key = key
        return self._scene, self._world

    def run(self, job: NavJob) -> dict[str, Any]:
        """Run one job; returns its episode row (and writes its plot and, for ``record``, the GIF)."""
        import localizers
        from logogeo.io import RGBDFrame

        s = self.settings
        spec = job.episode
        scene, world = self.world_for(spec)
        scene, ep, mount = make_episode(spec, scene, world)
        world.set_mount(mount)
        world.rng = np.random.default_rng(_episode_seed(spec))
        name, loc_cfg, drift = parse_localizer(job.localizer)
        loc_cfg = {**self.configs.get(name, {}), **loc_cfg}
        loc = localizers.create(name, **loc_cfg)
        if hasattr(loc.config, "seed"):
            loc.config.seed = _episode_seed(spec)
        if job.planner not in self.planners:
            import planners

            self.planners[job.planner] = planners.create(job.planner, **self.configs.get(job.planner, {}))
        planner = self.planners[job.planner]
        goal_start = ep.to_start_frame(ep.goal)
        cam = world.camera
        world.reset(ep.start)
        loc.reset(cam, mount)
        planner.reset(cam, mount, goal_start)
        dt = 1.0 / world.limits.rate
        max_steps = int(round(s.max_seconds * world.limits.rate))
        goal_w = np.asarray(ep.goal, float)
        poses = [world.pose]
        est_xy: list[np.ndarray] = []
        pe, pe_est, plan_ms, loc_ms, loop_ms = [], [], [], [], []
        statuses: dict[str, int] = {}
        lost = 0
        outcome = "timeout"
        frames: list[dict[str, Any]] = []
        contacts = 0
        t_start = time.perf_counter()
        for k in range(max_steps):
            pose = poses[-1]
            if math.hypot(*(pose[:2] - goal_w)) <= s.success_radius:
                outcome = "success"
                break
            t0 = time.perf_counter()
            rgb, depth = world.render()
            frame = RGBDFrame(timestamp=k * dt, rgb=rgb, depth=depth, camera=cam, T_world_cam=world.T_world_cam,
                              index=k)
            est = loc.update(frame)
            lost += int(est.status.name == "LOST")
            loc_ms.append(est.seconds * 1e3)
            plan = planner.plan(frame, est)
            plan_ms.append(plan.seconds * 1e3)
            statuses[plan.status] = statuses.get(plan.status, 0) + 1
            end_w = _compose_xy(pose, plan.end)
            pe.append(float(np.hypot(*(end_w - goal_w))))
            pe_est.append(float(np.hypot(*(plan.end - plan.goal))) if np.isfinite(plan.goal).all() else math.nan)
            if est.planar is not None:
                est_xy.append(_world_from_start(ep.start, np.asarray(est.planar.xytheta)[:2]))
            v, w = self.controller.command(plan.waypoints)
            hit = world.step(v, w)
            loop_ms.append((time.perf_counter() - t0) * 1e3)
            if job.record and k % 3 == 0 and len(frames) < 200:
                frames.append({"rgb": rgb, "depth": depth, "pose": pose.copy(),
                               "plan": _compose_xy(pose, plan.waypoints[:, :2]), "status": plan.status})
            poses.append(world.pose)
            if hit:
                contacts += 1
                if not s.allow_contacts:
                    outcome = "collision"
                    break
            if _stuck(poses, s):
                outcome = "stuck"
                break
        else:
            if math.hypot(*(poses[-1][:2] - goal_w)) <= s.success_radius:
                outcome = "success"
        P = np.array(poses)
        length = float(np.linalg.norm(np.diff(P[:, :2], axis=0), axis=1).sum())
        success = outcome == "success"
        geo = float(ep.geodesic)
        shortest = _shortest_to_region(scene, ep, s.success_radius)
        final_err = None
        if est_xy:
            final_err = float(np.hypot(*(est_xy[-1] - P[len(est_xy) - 1, :2])))
        row: dict[str, Any] = {
            "planner": job.planner, "localizer": job.localizer, "family": spec.family, "scene": spec.scene,
            "pair": spec.pair, "weights": job.weights, "seed": spec.seed, "scene_seed": int(scene.seed), "layout": scene.layout,
            "drift_pct": drift, "mount_height_m": mount.height, "mount_pitch_deg": math.degrees(mount.pitch),
            "geodesic_m": geo, "euclidean_m": float(np.hypot(*(ep.start[:2] - goal_w))),
            "outcome": outcome, "success": success,
            "shortest_m": shortest, "spl": (shortest / max(length, shortest)) if success else 0.0,
            "ne_m": float(np.hypot(*(P[-1, :2] - goal_w))),
            "pe_m": float(np.mean(pe)) if pe else None,
            "pe_est_m": float(np.nanmean(pe_est)) if pe_est and np.isfinite(pe_est).any() else None,
            "path_length_m": length, "steps": len(poses) - 1, "sim_seconds": (len(poses) - 1) * dt,
            "collisions": contacts, "ms_per_step": float(np.mean(plan_ms)) if plan_ms else None,
            "loc_ms_per_step": float(np.mean(loc_ms)) if loc_ms else None,
            "loop_ms_per_step": float(np.mean(loop_ms)) if loop_ms else None,
            "lost_frames": lost, "final_pose_error_m": final_err,
            "no_path_steps": statuses.get("no_path", 0), "wall_s": time.perf_counter() - t_start,
        }
        if self.out is not None:
            stem = _stem(job)
            xy_est = np.array(est_xy) if est_xy else np.zeros((0, 2))
            try:
                _save_trajectory(self.out / "trajectories" / f"{stem}.npz", P, xy_est, ep)
                plot_episode(scene, ep, P, xy_est, self.out / "paths" / f"{stem}.png", row)
                if job.record and frames:
                    write_gif(scene, ep, frames, self.out / "episode.gif", title=f"{job.planner} / {job.localizer} / "
                              f"{spec.family} s{spec.scene} p{spec.pair}: {outcome}")
            except Exception as exc:  # a plot never loses an episode
                row["plot_error"] = f"{type(exc).__name__}: {exc}"
        return row


def _shortest_to_region(scene: Any, ep: Any, radius: float) -> float:
    """Geodesic length (metres) of the shortest path from the start into the success disc round the goal."""
    from logogeo.sim import geodesic_from, navigation_grid

    grid = navigation_grid(scene)
    D = geodesic_from(grid, ep.start[:2])
    ny, nx = grid.shape
    xs = grid.origin[0] + (np.arange(nx) + 0.5) * grid.resolution
    ys = grid.origin[1] + (np.arange(ny) + 0.5) * grid.resolution
    inside = np.hypot(xs[None, :] - ep.goal[0], ys[:, None] - ep.goal[1]) <= radius
    d = D[inside & np.isfinite(D)]
    return float(d.min()) if len(d) else float(ep.geodesic)


def _stuck(poses: list[np.ndarray], s: NavSettings) -> bool:
    """The stuck rule of :class:`NavSettings` on the true poses so far."""
    n = s.stuck_window
    if len(poses) <= n:
        return False
    a, b = poses[-1 - n], poses[-1]
    if math.hypot(*(b[:2] - a[:2])) >= s.stuck_distance:
        return False
    turned = abs(math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2])))
    if turned < s.stuck_turn or s.stuck_turn <= 0:
        return True
    m = 4 * n
    if len(poses) <= m:
        return False
    P = np.asarray(poses[-1 - m:])
    return bool(np.hypot(*(P[:, :2] - P[0, :2]).T).max() < s.stuck_distance)


def _stem(job: NavJob) -> str:
    e = job.episode
    loc = job.localizer.replace("@", "_at_")
    return f"{job.planner}__{loc}__{e.family}_s{e.scene:03d}_p{e.pair:02d}"


def _save_trajectory(path: Path, poses: np.ndarray, est_xy: np.ndarray, ep: Any) -> None:
    import io

    from logogeo.atomic import atomic_write

    buf = io.BytesIO()
    np.savez_compressed(buf, poses=poses, est_xy=est_xy, start=ep.start, goal=ep.goal, expert_path=ep.path)
    atomic_write(path, buf.getvalue())


# ------------------------------------------------------------------------------------ plots
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_episode(scene: Any, ep: Any, poses: np.ndarray, est_xy: np.ndarray, path: Path, row: dict[str, Any]) -> None:
    """The episode over its map: occupancy (inflated band grey), expert path, true path, estimated path, start, goal."""
    from logogeo.sim import navigation_grid

    plt = _plt()
    path.parent.mkdir(parents=True, exist_ok=True)
    grid = scene.grid(0.05, (0.02, 1.4))
    ny, nx = grid.shape
    fig, ax = plt.subplots(figsize=(6.0, max(2.5, 6.0 * ny / max(nx, 1)) + 0.5), dpi=100)
    grid.plot(ax, inflated=navigation_grid(scene))
    ax.plot(ep.path[:, 0], ep.path[:, 1], "--", color="tab:green", lw=1.2, label=f"shortest {ep.geodesic:.1f} m")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=1.6, label=f"robot {row['path_length_m']:.1f} m")
    if len(est_xy):
        ax.plot(est_xy[:, 0], est_xy[:, 1], "-", color="tab:orange", lw=1.0, alpha=0.8, label="estimated")
    ax.plot(*ep.start[:2], "o", color="tab:green", ms=7, zorder=4)
    ax.plot(*ep.goal[:2], "*", color="tab:red", ms=12, zorder=4)
    ax.add_patch(plt.Circle(tuple(ep.goal[:2]), 1.0, fill=False, ls=":", color="tab:red"))
    ax.legend(loc="upper right", fontsize=6)
    ax.set_title(f"{row['planner']} / {row['localizer']} / {row['family']} s{row['scene']} p{row['pair']}: "
                 f"{row['outcome']}, SPL {row['spl']:.2f}, NE {row['ne_m']:.2f} m", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_gif(scene: Any, ep: Any, frames: list[dict[str, Any]], path: Path, title: str = "") -> None:
    """An animated GIF (pillow): RGB | depth (turbo) | top-down map with the path so far and the current plan."""
    from matplotlib import colormaps
    from PIL import Image, ImageDraw

    grid = scene.grid(0.05, (0.02, 1.4))
    ny, nx = grid.shape
    H = 240
    scale = H / ny
    W = max(int(round(nx * scale)), 1)
    base = np.full((ny, nx, 3), 255, np.uint8)
    base[grid.occupied] = 40
    base_img = Image.fromarray(base[::-1]).resize((W, H), Image.NEAREST)
    x0, y0 = grid.origin

    def px(xy: np.ndarray) -> list[tuple[float, float]]:
        xy = np.atleast_2d(xy)
        return [(float((x - x0) * (W / (nx * grid.resolution))), float(H - (y - y0) * scale / grid.resolution))
                for x, y in xy]

    dmax = 6.0
    turbo = colormaps["turbo"]
    out = []
    trail: list[np.ndarray] = []
    for f in frames:
        rgb = Image.fromarray(np.asarray(f["rgb"])).resize((320, 240), Image.NEAREST)
        d = np.asarray(f["depth"])
        dc = (turbo(np.clip(d / dmax, 0, 1))[..., :3] * 255).astype(np.uint8)
        dc[d <= 0] = 0
        dimg = Image.fromarray(dc).resize((320, 240), Image.NEAREST)
        m = base_img.copy().convert("RGB")
        dr = ImageDraw.Draw(m)
        trail.append(f["pose"][:2])
        if len(trail) > 1:
            dr.line(px(np.array(trail)), fill=(30, 90, 220), width=2)
        if len(f["plan"]) > 1:
            dr.line(px(f["plan"]), fill=(240, 140, 0), width=2)
        gx, gy = px(ep.goal[:2])[0]
        dr.ellipse([gx - 4, gy - 4, gx + 4, gy + 4], fill=(220, 30, 30))
        rx, ry = px(f["pose"][:2])[0]
        dr.ellipse([rx - 3, ry - 3, rx + 3, ry + 3], fill=(30, 160, 30))
        canvas = Image.new("RGB", (640 + W + 8, 240 + 16), (20, 20, 20))
        canvas.paste(rgb, (0, 16))
        canvas.paste(dimg, (322, 16))
        canvas.paste(m, (648, 16))
        ImageDraw.Draw(canvas).text((4, 2), f"{title}  [{f['status']}]", fill=(255, 255, 255))
        out.append(canvas.convert("P", palette=Image.ADAPTIVE))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.gif")
    out[0].save(tmp, save_all=True, append_images=out[1:], duration=300, loop=0)
    tmp.replace(path)


def plot_drift_sweep(rows: list[dict[str, Any]], path: Path) -> Path | None:
    """Success rate against drift strength (percent per metre), one line per planner (and family)."""
    pts = [r for r in rows if r.get("drift_pct") is not None]
    if not pts:
        return None
    flat = [r for r in rows if r.get("localizer") == NO_LOCALIZER]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.8, 3.6), dpi=120)
    planners_ = sorted({r["planner"] for r in pts} | {r["planner"] for r in flat})
    fams = sorted({r["family"] for r in pts})
    styles = {"home": "-o", "commercial": "--s"}
    x_range = (min(r["drift_pct"] for r in pts), max(r["drift_pct"] for r in pts))
    for k, p in enumerate(planners_):
        for fam in fams:  # an end-to-end planner reads no localizer: one result, flat across the sweep
            r = next((r for r in flat if r["planner"] == p and r["family"] == fam), None)
            if r is None:
                continue
            ls = "-" if fam == "home" else "--"
            ax.hlines(100 * r["sr"], *x_range, colors=f"C{k}", linestyles=ls, lw=1.3,
                      label=f"{p} ({fam}, no localizer)")
            ax.fill_between(x_range, 100 * r["sr_lo"], 100 * r["sr_hi"], color=f"C{k}", alpha=0.08, lw=0)
        color = f"C{k}"
        for fam in fams:
            rs = sorted((r for r in pts if r["planner"] == p and r["family"] == fam), key=lambda r: r["drift_pct"])
            if not rs:
                continue
            x = [r["drift_pct"] for r in rs]
            y = [100 * r["sr"] for r in rs]
            lo = [100 * (r["sr"] - r["sr_lo"]) for r in rs]
            hi = [100 * (r["sr_hi"] - r["sr"]) for r in rs]
            ax.errorbar(x, y, yerr=[lo, hi], fmt=styles.get(fam, "-^"), color=color, capsize=2, lw=1.3,
                        label=f"{p} ({fam})")
    ax.set_xlabel("drift strength (% per metre, random walk)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Success against localization drift", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------ metrics
def bootstrap_ci(values: Sequence[float], n: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (``(nan, nan)`` when empty)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n, len(v)))].mean(axis=1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def summarize(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per planner × localizer × family from episode rows (see the module docstring)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in episodes:
        groups.setdefault((r["planner"], r["localizer"], r["family"]), []).append(r)
    out = []
    for (p, loc, fam), rs in sorted(groups.items()):
        sr = [float(bool(r["success"])) for r in rs]
        spl = [float(r["spl"]) for r in rs]
        steps = sum(int(r["steps"]) for r in rs)
        ms = sum((r["ms_per_step"] or 0.0) * int(r["steps"]) for r in rs)
        lms = sum((r.get("loc_ms_per_step") or 0.0) * int(r["steps"]) for r in rs)
        pes = [r["pe_m"] for r in rs if r.get("pe_m") is not None]
        sr_lo, sr_hi = bootstrap_ci(sr)
        spl_lo, spl_hi = bootstrap_ci(spl)
        outcomes: dict[str, int] = {}
        for r in rs:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        out.append({
            "planner": p, "localizer": loc, "family": fam, "episodes": len(rs),
            "drift_pct": rs[0].get("drift_pct"),
            "sr": float(np.mean(sr)), "sr_lo": sr_lo, "sr_hi": sr_hi,
            "spl": float(np.mean(spl)), "spl_lo": spl_lo, "spl_hi": spl_hi,
            "ne_m": float(np.mean([r["ne_m"] for r in rs])),
            "pe_m": float(np.mean(pes)) if pes else None,
            "collisions": int(sum(int(r["collisions"]) for r in rs)),
            "collision_episodes": int(sum(int(r["collisions"]) > 0 for r in rs)),
            "ms_per_step": ms / steps if steps else None,
            "loc_ms_per_step": lms / steps if steps else None,
            "outcomes": ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
        })
    return out


COLUMNS: list[tuple[str, str, str]] = [
    ("planner", "planner", ""), ("localizer", "localizer", ""), ("family", "family", ""),
    ("episodes", "episodes", "d"), ("sr_pct", "SR (%)", ".1f"), ("sr_ci", "SR 95% CI", ""),
    ("spl_pct", "SPL (%)", ".1f"), ("spl_ci", "SPL 95% CI", ""), ("ne_m", "NE (m)", ".2f"),
    ("pe_m", "PE (m)", ".2f"), ("collisions", "collisions", "d"), ("ms_per_step", "ms/step", ".1f"),
    ("loc_ms_per_step", "loc ms/step", ".1f"), ("outcomes", "outcomes", ""),
]


def _pct_row(r: dict[str, Any]) -> dict[str, Any]:
    d = dict(r)
    d["sr_pct"] = 100 * r["sr"]
    d["spl_pct"] = 100 * r["spl"]
    d["sr_ci"] = f"[{100 * r['sr_lo']:.0f}, {100 * r['sr_hi']:.0f}]"
    d["spl_ci"] = f"[{100 * r['spl_lo']:.0f}, {100 * r['spl_hi']:.0f}]"
    return d


def table_one(summary: Sequence[dict[str, Any]]) -> str:
    """The paper's Table I: planner rows, localization (oracle ✓ / estimated ×), Home and Commercial SR, SPL (%)."""
    by: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for r in summary:
        by.setdefault((r["planner"], r["localizer"]), {})[r["family"]] = r
    rows = []
    for (p, loc), fams in by.items():
        drift = next(iter(fams.values())).get("drift_pct")
        row: dict[str, Any] = {"method": p, "oracle": "✓" if loc == "oracle" else "×",
                               "localizer": "none (end to end)" if loc == NO_LOCALIZER else loc,
                               "_order": (-1.0 if drift is None else float(drift), loc)}
        for fam, tag in (("home", "home"), ("commercial", "comm")):
            r = fams.get(fam)
            for m in ("sr", "spl"):
                row[f"{tag}_{m}"] = None if r is None else \
                    f"{100 * r[m]:.1f} [{100 * r[m + '_lo']:.0f}, {100 * r[m + '_hi']:.0f}]"
        rows.append(row)
    rows.sort(key=lambda r: (r["method"], r["oracle"] != "✓", r.pop("_order")))
    cols = [("method", "Method", ""), ("oracle", "Oracle loc.", ""), ("localizer", "Localizer", ""),
            ("home_sr", "Home SR ↑ (%)", ""), ("home_spl", "Home SPL ↑ (%)", ""),
            ("comm_sr", "Commercial SR ↑ (%)", ""), ("comm_spl", "Commercial SPL ↑ (%)", "")]
    return markdown_table(rows, cols)


# ------------------------------------------------------------------------------------ engines
_RUNNER: EpisodeRunner | None = None


def _pool_init(planner_names: list[str], settings: NavSettings, configs: dict[str, Any], out: str) -> None:
    global _RUNNER
    _RUNNER = EpisodeRunner(planner_names, settings, configs, Path(out))


def _pool_run(job: NavJob) -> dict[str, Any]:
    assert _RUNNER is not None
    return _RUNNER.run(job)


def _run_local(jobs: list[NavJob], planner_names: list[str], settings: NavSettings, configs: dict[str, Any],
               out: Path, workers: int) -> Iterator[tuple[NavJob, dict[str, Any] | None, BaseException | None]]:
    if workers <= 1:
        runner = EpisodeRunner(planner_names, settings, configs, out)
        try:
            for j in jobs:
                try:
                    yield j, runner.run(j), None
                except Exception as exc:  # the failure is reported, the grid goes on
                    yield j, None, exc
        finally:
            runner.close()
        return
    yield from process_pool(_pool_run, jobs, workers, initializer=_pool_init,
                            initargs=(planner_names, settings, configs, str(out)))


def _run_ray(jobs: list[NavJob], planner_names: list[str], settings: NavSettings, configs: dict[str, Any],
             out: Path, workers: int, address: str | None
             ) -> Iterator[tuple[NavJob, dict[str, Any] | None, BaseException | None]]:
    """One actor per worker; each loads its planners (and their checkpoints) once and runs many episodes."""
    ray = import_ray()
    ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)

    @ray.remote
    class _Actor:
        def __init__(self) -> None:
            self.runner = EpisodeRunner(planner_names, settings, configs, out)

        def run(self, job: NavJob) -> dict[str, Any]:
            return self.runner.run(job)

    n = max(1, min(workers, len(jobs)))
    actors = [_Actor.remote() for _ in range(n)]
    todo = list(jobs)
    pending: dict[Any, tuple[NavJob, Any]] = {}
    for a in actors:
        if todo:
            j = todo.pop(0)
            pending[a.run.remote(j)] = (j, a)
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            j, a = pending.pop(ref)
            try:
                yield j, ray.get(ref), None
            except Exception as exc:
                yield j, None, exc
            if todo:
                nj = todo.pop(0)
                pending[a.run.remote(nj)] = (nj, a)


# ------------------------------------------------------------------------------------ the study
def _weights_of(planner: str, localizer_label: str, configs: dict[str, dict[str, Any]]) -> str | None:
    """``"planner:digest|localizer:digest"`` over the learned checkpoints a job loads (None: none)."""
    import localizers
    import planners

    parts = []
    d = planners.weights_digest(planner, configs.get(planner, {}))
    if d:
        parts.append(f"{planner}:{d}")
    if localizer_label != NO_LOCALIZER:
        name, _, _ = parse_localizer(localizer_label)
        d = localizers.weights_digest(name, configs.get(name, {}))
        if d:
            parts.append(f"{name}:{d}")
    return "|".join(parts) or None


def _check_settings(out: Path, stamp: dict[str, Any], fresh: bool) -> None:
    from logogeo.atomic import atomic_write

    path = out / "settings.json"
    if path.exists() and not fresh:
        old = json.loads(path.read_text())
        if old != stamp:
            diff = sorted(k for k in set(old) | set(stamp) if old.get(k) != stamp.get(k))
            raise typer.BadParameter(
                f"{out} holds episodes run with other settings ({', '.join(diff)} differ); "
                "use another --out, or --fresh to discard them")
    if fresh:
        for p in (out / "episodes" / "results.json", out / "episodes" / "results.csv"):
            p.unlink(missing_ok=True)
    atomic_write(path, json.dumps(stamp, indent=1, sort_keys=True) + "\n")


def run_navigation(
    planner_names: Sequence[str],
    localizer_labels: Sequence[str],
    out: Path,
    *,
    families: Sequence[str] = DEFAULT_FAMILIES,
    scenes: int = 3,
    pairs: int = 2,
    seed: int = 0,
    settings: NavSettings = NavSettings(),
    configs: dict[str, dict[str, Any]] | None = None,
    engine: str = "local",
    workers: int = 1,
    address: str | None = None,
    gif: bool = True,
    fresh: bool = False,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Run planners × localizers × episodes (resuming from ``out/episodes``); returns ``(episodes, summary)`` rows.

    The summary (``out/results.json``, ``out/results.csv``, ``out/table.md``) covers the episodes of
    this grid. Failures of single jobs are reported on stderr and leave no row (a rerun retries them).
    """
    import localizers
    import planners
    from tqdm.auto import tqdm

    configs = dict(configs or {})
    bad_p = sorted(set(planner_names) - set(planners.available()))
    if bad_p:
        raise typer.BadParameter(f"unknown or unavailable planner(s) {bad_p}; "
                                 f"available: {', '.join(planners.available())}"
                                 f" (registered: {', '.join(planners.registered())})")
    for lab in localizer_labels:
        if lab == NO_LOCALIZER:
            raise typer.BadParameter(f"{NO_LOCALIZER!r} is not a localizer: it labels the rows of end-to-end planners "
                                     "(e.g. logoplanner), which run beside no localizer whatever --localizers says")
        try:
            name, _, _ = parse_localizer(lab)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        if name not in localizers.available():
            raise typer.BadParameter(f"unknown or unavailable localizer {lab!r}; available: "
                                     f"{', '.join(localizers.available())} (and drifted@S)")
    for fam in families:
        try:
            _family_index(fam)
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
    if engine not in ("local", "ray"):
        raise typer.BadParameter(f"--engine must be 'local' or 'ray', got {engine!r}")
    if engine == "ray":
        import_ray()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = {"seed": int(seed), "settings": settings.to_dict(), "configs": configs,
             "heldout_seed_offset": HELDOUT_SEED_OFFSET}
    _check_settings(out, json.loads(json.dumps(stamp)), fresh)
    episodes = ResultsTable(out / "episodes", key=EPISODE_KEY)
    done = episodes.done()
    labels_of = {p: (list(localizer_labels) if planners.uses_localizer(p) else [NO_LOCALIZER]) for p in planner_names}
    weights = {(p, loc): _weights_of(p, loc, configs) for p in planner_names for loc in labels_of[p]}  # hashed once
    all_jobs = [NavJob(p, loc, EpisodeSpec(fam, i, j, int(seed)), weights=weights[p, loc])
                for fam in families for i in range(scenes) for j in range(pairs)
                for p in planner_names for loc in labels_of[p]]
    wanted = {j.key for j in all_jobs}
    jobs = [j for j in all_jobs if j.key not in done]
    if gif and jobs and not (out / "episode.gif").exists():
        jobs[0] = dataclasses.replace(jobs[0], record=True)
    if engine == "ray":
        results = _run_ray(jobs, list(planner_names), settings, configs, out, workers, address)
    else:
        results = _run_local(jobs, list(planner_names), settings, configs, out, workers)
    bar = tqdm(total=len(jobs), desc="navigate", unit="ep", disable=not progress or not jobs)
    failures = []
    n_ok = 0
    for job, row, exc in results:
        bar.update(1)
        if exc is not None:
            failures.append(f"{job.key}: {type(exc).__name__}: {exc}")
            continue
        episodes.add(row)
        n_ok += int(row["success"])
        bar.set_postfix_str(f"{job.planner}/{job.localizer}/{job.episode.family} {row['outcome']} "
                            f"(success {n_ok}/{bar.n})")
    bar.close()
    for f in failures:
        typer.echo(f"failed: {f}", err=True)
    rows = [r for r in episodes.rows if episodes.key_of(r) in wanted]
    summary = summarize(rows)
    table = ResultsTable(out, key=SUMMARY_KEY)
    table.rows = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                  for r in summary]
    table.write()
    from logogeo.atomic import atomic_write

    sweep_png = plot_drift_sweep(summary, out / "drift_sweep.png")
    md = ["# Closed-loop navigation", "",
          f"{len(rows)} episodes; seed {seed}; held-out scenes; success within {settings.success_radius} m, "
          f"timeout {settings.max_seconds:.0f} s, "
          f"collisions {'counted' if settings.allow_contacts else 'end the episode'}.",
          "", "## Table I (SR and SPL in %, bootstrap 95 % intervals)", "", table_one(summary), "",
          "## All metrics", "", markdown_table([_pct_row(r) for r in summary], COLUMNS), ""]
    if sweep_png is not None:
        md += [f"Drift sweep: `{sweep_png.name}`", ""]
    atomic_write(out / "table.md", "\n".join(md))
    return rows, summary


def navigate_command(
    planners_: str = typer.Option("astar", "--planners", "-p", help="Comma-separated planner names "
                                  "(see planners.available(); learned ones plug in by name)."),
    localizers_: str = typer.Option("oracle,kiss-icp", "--localizers", "-l", help="Comma-separated localizer "
                                    "names; 'drifted@S' is the oracle with S % per metre of random-walk drift."),
    scenes: int = typer.Option(3, help="Held-out scenes per family."),
    pairs: int = typer.Option(2, help="Start/goal pairs (episodes) per scene."),
    families: str = typer.Option("home,commercial", help="Scene families."),
    seed: int = typer.Option(0, help="Run seed (scenes, mounts, start/goal pairs, noise)."),
    out: Path = typer.Option(Path("out/navigate"), "--out", "-o", help="Output folder (resumable)."),
    engine: str = typer.Option("local", help="local (in this process, or a process pool with --workers) or ray "
                               "(one actor per worker, planners loaded once per actor)."),
    workers: int = typer.Option(1, help="Parallel workers (processes for local, actors for ray)."),
    address: str = typer.Option(None, help="Ray cluster address for --engine ray (default: a local instance)."),
    drift_sweep: str = typer.Option("", "--drift-sweep", help="Comma-separated drift strengths in % per metre "
                                    "(e.g. 0,1,2,5,10): adds the 'drifted' localizer at each and plots SR "
                                    "against drift."),
    allow_contacts: bool = typer.Option(False, "--allow-contacts", help="Count collisions and go on "
                                        "(default: a collision ends the episode as a failure)."),
    noise: bool = typer.Option(False, "--noise", help="Sensor noise on depth and RGB."),
    max_seconds: float = typer.Option(120.0, help="Timeout per episode, simulated seconds."),
    stuck_turn: float = typer.Option(0.5, help="A robot that moved < 0.1 m over 30 steps is not stuck while it "
                                     "turned more than this (radians) on the spot, for up to 120 steps; "
                                     "0: plain rule."),
    config: str = typer.Option(None, "--config", help="JSON (or a JSON file) of per-name options, e.g. "
                               "'{\"astar\": {\"history\": 30}, \"kiss-icp\": {\"voxel_size\": 0.05}}'."),
    gif: bool = typer.Option(True, "--gif/--no-gif", help="Write episode.gif for the first episode run."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard the episodes already in --out."),
) -> None:
    """Closed-loop navigation benchmark: SR, SPL, NE, PE, collisions, ms/step per planner × localizer × family."""
    t0 = time.perf_counter()
    locs = split_names(localizers_)
    for s in split_names(drift_sweep):
        try:
            v = float(s)
        except ValueError:
            raise typer.BadParameter(f"--drift-sweep takes numbers (percent per metre), got {s!r}") from None
        locs.append(f"drifted@{v:g}")
    names = split_names(planners_)
    import planners

    if not names or (not locs and any(planners.uses_localizer(n) for n in names if n in planners.available())):
        raise typer.BadParameter("need at least one planner, and one localizer for each planner that reads one")
    settings = NavSettings(allow_contacts=allow_contacts, noise=noise, max_seconds=max_seconds,
                           stuck_turn=stuck_turn)
    rows, summary = run_navigation(names, list(dict.fromkeys(locs)), out, families=split_names(families), scenes=scenes,
                                   pairs=pairs, seed=seed, settings=settings, configs=load_name_configs(config),
                                   engine=engine, workers=workers, address=address, gif=gif, fresh=fresh)
    typer.echo(table_one(summary))
    typer.echo("")
    typer.echo(markdown_table([_pct_row(r) for r in summary], COLUMNS))
    typer.echo(f"\n{len(rows)} episodes; results: {out / 'results.json'}, {out / 'table.md'}, "
               f"episodes: {out / 'episodes'}, paths: {out / 'paths'} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":  # pragma: no cover
    typer.run(navigate_command)
