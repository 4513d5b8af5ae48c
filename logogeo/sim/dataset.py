"""Generate episodes as sequences on disk (TUM RGB-D layout + ``logogeo.json`` sidecar), with previews.

:func:`generate` makes ``scenes`` scenes of a family and ``episodes`` episodes in each; every episode is
rendered at the frame rate and written with :func:`logogeo.io.write_sequence` to
``out/<family>_s<scene>_e<episode>/``, together with ``contact_sheet.png`` (frames: RGB above, depth
colour map below) and ``map.png`` (occupancy grid, inflated band, expert path, chassis poses, start and
goal). Everything is a pure function of the arguments: the same seed gives the same MJCF and frames.

Seeds: scene ``i`` of a run with seed ``s`` is ``make_scene(family, scene_seed(s, i))``; episode ``j``
of it draws its mount, path and wheel slip from ``numpy.random.default_rng(SeedSequence([s, i, j, f]))``
(``f`` = 0 for home, 1 for commercial) and its image noise and camera shake from
``SeedSequence([s, i, j, f, 1])``.

The sensor (:class:`logogeo.sim.sensor.SensorProfile`, default :data:`~logogeo.sim.sensor.DEFAULT_SENSOR`) is
applied by the world when rendering; its ``wheel`` corrupts the recorded odometry. The sidecar records the
profile (``sensor``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from logogeo.sim.config import RobotSpec, sample_mount
from logogeo.sim.episode import Episode, EpisodeError, navigation_grid, sample_episode
from logogeo.sim.generate_config import GenerateConfig
from logogeo.sim.noise import noisy_odometry
from logogeo.sim.scene import FAMILIES, Scene, make_scene
from logogeo.sim.sensor import get_profile

__all__ = ["GenerateConfig", "generate", "scene_seed", "render_episode", "episode_meta", "contact_sheet",
           "plot_episode_map"]

GENERATOR_VERSION = 3


def scene_seed(seed: int, index: int) -> int:
    """Seed of scene ``index`` of a run with ``seed`` (a 31-bit int)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] >> 1)


def render_episode(world: Any, episode: Episode, max_frames: int | None = None) -> Iterator[Any]:
    """Yield the episode's frames (``logogeo.io.RGBDFrame``) rendered in ``world``, in time order."""
    from logogeo.io import RGBDFrame

    n = len(episode) if max_frames is None else min(len(episode), max_frames)
    for k in range(n):
        world.set_pose(episode.poses[k])
        rgb, depth = world.render()
        yield RGBDFrame(timestamp=float(episode.timestamps[k]), rgb=rgb, depth=depth, camera=world.camera,
                        T_world_cam=world.T_world_cam, index=k)


def episode_meta(scene: Scene, episode: Episode, mount: Any, cfg: GenerateConfig, *, name: str, scene_index: int,
                 episode_index: int, odometry: np.ndarray, n_frames: int) -> dict[str, Any]:
    """The sidecar metadata of an episode (flat dict for ``logogeo.io.write_sequence``)."""
    path5 = episode.path[:: max(1, int(round(0.05 / 0.02)))]
    if len(path5) == 0 or not np.allclose(path5[-1], episode.path[-1]):
        path5 = np.concatenate([path5, episode.path[-1:]])
    K = n_frames
    return {
        "name": name,
        "mount": mount,
        "scene_family": scene.family,
        "seed": scene.seed,
        "goal": episode.to_start_frame(episode.goal),
        "expert_path": episode.to_start_frame(path5),
        "chassis_poses": episode.poses[:K],
        # extras
        "source": "logogeo.sim",
        "generator": {"version": GENERATOR_VERSION, "seed": cfg.seed, "scene_index": scene_index,
                      "episode_index": episode_index},
        "scene": {**scene.describe(), "mjcf": scene.mjcf},
        "episode": {"kind": episode.kind, "geodesic_m": episode.geodesic,
                    "path_length_m": float(np.linalg.norm(np.diff(episode.path, axis=0), axis=1).sum()),
                    "duration_s": float(episode.timestamps[-1]), "num_expert_frames": len(episode),
                    "truncated": K < len(episode)},
        "start_world": episode.start,
        "goal_world": episode.goal,
        "waypoints_world": episode.waypoints,
        "expert_path_world": path5,
        "actions": episode.increments[: K - 1],
        "controls": np.stack([episode.v, episode.w], axis=-1)[: K - 1],
        "odometry": odometry[: K - 1],
        "robot": cfg.robot.to_dict(),
        "limits": cfg.limits.to_dict(),
        "rate_hz": cfg.limits.rate,
        "render": {"width": cfg.width, "height": cfg.height, "fovy_deg": cfg.fovy_deg, "znear": cfg.znear,
                   "zfar": cfg.zfar, "shadows": False, "antialias": False},
        "noise": cfg.noise_spec.to_dict() if cfg.noise else None,
        "sensor": cfg.sensor.to_dict(),
        "odometry_noise": cfg.sensor.wheel.to_dict(),
    }


def _depth_colors(depth: np.ndarray, dmax: float) -> np.ndarray:
    from matplotlib import colormaps

    cm = colormaps["turbo"]
    img = (cm(np.clip(depth / dmax, 0.0, 1.0))[..., :3] * 255).astype(np.uint8)
    img[depth <= 0] = 0
    return img


def contact_sheet(frames: list[Any], path: str | Path, *, columns: int = 4, scale: int = 2,
                  title: str | None = None) -> None:
    """Save a PNG grid of frames: each tile is the RGB image above a depth colour map (turbo, black = no depth)."""
    from PIL import Image, ImageDraw

    if not frames:
        return
    dmax = max(float(np.percentile(np.concatenate([f.depth[f.depth > 0] for f in frames] or [np.ones(1)]), 99)), 1.0)
    tiles = []
    for f in frames:
        tile = np.concatenate([f.rgb, _depth_colors(np.asarray(f.depth), dmax)], axis=0)
        im = Image.fromarray(tile).resize((tile.shape[1] * scale, tile.shape[0] * scale), Image.NEAREST)
        ImageDraw.Draw(im).text((4, 2), f"#{f.index} t={f.timestamp:.1f}s", fill=(255, 255, 255))
        tiles.append(im)
    w, h = tiles[0].size
    rows = int(math.ceil(len(tiles) / columns))
    top = 16 if title else 0
    sheet = Image.new("RGB", (columns * w + (columns - 1) * 2, top + rows * h + (rows - 1) * 2), (40, 40, 40))
    for k, im in enumerate(tiles):
        sheet.paste(im, ((k % columns) * (w + 2), top + (k // columns) * (h + 2)))
    if title:
        ImageDraw.Draw(sheet).text((4, 2), f"{title}   (depth 0-{dmax:.1f} m, turbo)", fill=(255, 255, 255))
    sheet.save(path)


def plot_episode_map(scene: Scene, episode: Episode, path: str | Path, *, robot: RobotSpec = RobotSpec(),
                     title: str | None = None, n_frames: int | None = None) -> None:
    """Save a top-down PNG: footprint grid, inflated band, expert path, chassis poses, start and goal."""
    grid = scene.grid(0.05, (0.02, robot.height))
    poses = episode.poses if n_frames is None else episode.poses[:n_frames]
    grid.plot(inflated=navigation_grid(scene, robot), paths=[episode.path], poses=poses, start=episode.start,
              goal=episode.goal, title=title, path_png=str(path))


def _frame_indices(n: int, k: int = 8) -> list[int]:
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, min(k, n))})


def generate(out: str | Path, config: GenerateConfig | None = None, *, overwrite: bool = False,
             progress: bool = True, **fields: Any) -> list[Path]:
    """Generate ``scenes`` x ``episodes`` sequences under ``out`` (created) and return their folders.

    ``config`` (default :class:`GenerateConfig`'s defaults) says what to render; keyword ``fields`` replace
    its fields (``generate(out, family="commercial", scenes=1)``; ``sensor`` may be a profile name,
    ``noise_spec=None`` is the default one). ``overwrite`` replaces existing sequence folders (else
    FileExistsError, before anything is rendered); ``progress`` shows a tqdm progress bar.
    """
    if "sensor" in fields:
        fields["sensor"] = get_profile(fields["sensor"])
    if "noise_spec" in fields and fields["noise_spec"] is None:
        del fields["noise_spec"]
    cfg = replace(config or GenerateConfig(), **fields)  # checks every field (GenerateConfig.validate)
    out = Path(out)
    if not overwrite:  # before rendering anything, not after the first scene
        _check_free(out, cfg)
    out.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.scenes * cfg.episodes, desc=f"generate {cfg.family}", unit="seq")
    written: list[Path] = []
    try:
        for i in range(cfg.scenes):
            written += _write_scene(out, cfg, i, overwrite, bar)
    finally:
        if bar is not None:
            bar.close()
    return written


def _check_free(out: Path, cfg: GenerateConfig) -> None:
    """FileExistsError naming the sequence folders of this run that already exist under ``out``."""
    existing = [out / _name(cfg.family, i, j) for i in range(cfg.scenes) for j in range(cfg.episodes)]
    existing = [p for p in existing if p.exists()]
    if existing:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise FileExistsError(f"{existing[0]}{more} already exist(s): pass overwrite=True (--overwrite) "
                              "to replace, or choose another output folder")


def _name(family: str, scene: int, episode: int) -> str:
    return f"{family}_s{scene:03d}_e{episode:02d}"


def _write_scene(out: Path, cfg: GenerateConfig, i: int, overwrite: bool, bar: Any) -> list[Path]:
    """Make scene ``i`` and write its episodes; returns their folders."""
    from logogeo.camera import PinholeCamera
    from logogeo.sim.world import World

    camera = PinholeCamera.from_fov(cfg.width, cfg.height, math.radians(cfg.fovy_deg))
    scene = make_scene(cfg.family, scene_seed(cfg.seed, i), low_texture=cfg.low_texture, layout=cfg.layout)
    world = World(scene, camera=camera, robot=cfg.robot, limits=cfg.limits, znear=cfg.znear, zfar=cfg.zfar,
                  noise=cfg.noise_spec if cfg.noise else None, sensor=cfg.sensor)
    grid = navigation_grid(scene, cfg.robot)
    written: list[Path] = []
    try:
        for j in range(cfg.episodes):
            written.append(_write_episode(out, cfg, scene, world, grid, i, j, overwrite))
            if bar is not None:
                bar.update(1)
    finally:
        world.close()
    return written


def _expert_episode(world: Any, grid: Any, rng: np.random.Generator, cfg: GenerateConfig, i: int) -> Episode:
    """An expert episode whose poses are collision free in MuJoCo too (EpisodeError after 10 draws)."""
    for _ in range(10):
        cand = sample_episode(grid, rng, kind="loop" if cfg.loop else "goal", robot=cfg.robot, limits=cfg.limits)
        if not any(world.collides(p) for p in cand.poses):
            return cand
    raise EpisodeError(f"scene {i}: every sampled expert path collides in MuJoCo")


def _write_episode(out: Path, cfg: GenerateConfig, scene: Scene, world: Any, grid: Any, i: int, j: int,
                   overwrite: bool) -> Path:
    """Draw episode ``j`` of scene ``i`` (mount, expert path, odometry), render and write it, with previews."""
    from logogeo.io import write_sequence

    fam = FAMILIES.index(cfg.family)
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), i, j, fam]))
    mount = sample_mount(rng, cfg.mount_range)
    world.set_mount(mount)
    world.rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), i, j, fam, 1]))
    ep = _expert_episode(world, grid, rng, cfg, i)
    K = len(ep) if cfg.max_frames is None else min(len(ep), cfg.max_frames)
    odo = noisy_odometry(ep.increments, rng, cfg.sensor.wheel)
    name = _name(cfg.family, i, j)
    meta = episode_meta(scene, ep, mount, cfg, name=name, scene_index=i, episode_index=j, odometry=odo, n_frames=K)
    world.reset(ep.poses[0])
    keep = set(_frame_indices(K)) if cfg.previews else set()
    kept: list[Any] = []

    def frames() -> Iterator[Any]:
        for f in render_episode(world, ep, K):
            if f.index in keep:
                kept.append(f)
            yield f

    seq = write_sequence(out / name, frames(), meta, depth_scale=5000.0, overwrite=overwrite, depth_overflow="invalid")
    if cfg.previews:
        info = (f"{name}: {cfg.family}/{scene.layout} seed {scene.seed}, {ep.kind}, {ep.geodesic:.1f} m, "
                f"{K} frames, cam h={mount.height:.2f} m pitch={math.degrees(mount.pitch):.0f} deg")
        contact_sheet(kept, seq / "contact_sheet.png", title=info)
        plot_episode_map(scene, ep, seq / "map.png", robot=cfg.robot, title=info, n_frames=K)
    return Path(seq)
