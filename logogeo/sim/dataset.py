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

The sensor (:class:`logogeo.sim.sensor.SensorProfile`, default ``kinect-v1``) is applied by the world when
rendering; its ``wheel`` corrupts the recorded odometry. The sidecar records the profile (``sensor``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logogeo.sim.config import FOV_Y_DEG, Limits, MountRange, NoiseSpec, RobotSpec, sample_mount
from logogeo.sim.episode import Episode, EpisodeError, navigation_grid, sample_episode
from logogeo.sim.noise import noisy_odometry
from logogeo.sim.scene import FAMILIES, LAYOUTS, Scene, make_scene
from logogeo.sim.sensor import DEFAULT_SENSOR, SensorProfile, get_profile

__all__ = ["GenerateConfig", "generate", "scene_seed", "render_episode", "episode_meta", "contact_sheet",
           "plot_episode_map"]

GENERATOR_VERSION = 3


def scene_seed(seed: int, index: int) -> int:
    """Seed of scene ``index`` of a run with ``seed`` (a 31-bit int)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] >> 1)


@dataclass(frozen=True)
class GenerateConfig:
    """Everything :func:`generate` needs besides the output folder (see its arguments)."""

    family: str = "home"
    scenes: int = 3
    episodes: int = 2
    seed: int = 0
    width: int = 160
    height: int = 120
    fovy_deg: float = FOV_Y_DEG
    noise: bool = False
    loop: bool = False
    low_texture: bool = False
    layout: str | None = None
    max_frames: int | None = None
    robot: RobotSpec = RobotSpec()
    limits: Limits = Limits()
    mount_range: MountRange = MountRange()
    noise_spec: NoiseSpec = field(default_factory=NoiseSpec)
    sensor: SensorProfile = field(default_factory=lambda: get_profile(DEFAULT_SENSOR))
    znear: float = 0.05
    zfar: float = 30.0
    previews: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ConfigError naming the first option out of range (checked before anything is rendered)."""
        from logogeo.config import ConfigError, check_min

        if self.family not in FAMILIES:
            raise ConfigError(f"unknown scene family {self.family!r}; expected one of {FAMILIES}")
        if self.layout is not None and self.layout not in LAYOUTS[self.family]:
            raise ConfigError(f"unknown {self.family} layout {self.layout!r}; expected one of "
                              f"{', '.join(LAYOUTS[self.family])}")
        check_min(self, 1, "scenes", "episodes")
        check_min(self, 0, "seed")
        check_min(self, 8, "width", "height")
        if self.max_frames is not None:
            check_min(self, 1, "max_frames")
        if not (0.0 < self.fovy_deg < 180.0):
            raise ConfigError(f"fovy_deg must be in (0, 180) degrees, got {self.fovy_deg}")
        rate = self.limits.rate
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f"limits.rate (the frame rate) must be > 0 Hz, got {rate}")
        if not (0 < self.znear < self.zfar):
            raise ConfigError(f"need 0 < znear < zfar, got znear={self.znear}, zfar={self.zfar}")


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


def generate(out: str | Path, family: str = "home", scenes: int = 3, episodes: int = 2, seed: int = 0, *,
             width: int = 160, height: int = 120, noise: bool = False, loop: bool = False,
             low_texture: bool = False, layout: str | None = None, max_frames: int | None = None,
             fovy_deg: float = FOV_Y_DEG, robot: RobotSpec = RobotSpec(), limits: Limits = Limits(),
             mount_range: MountRange = MountRange(), noise_spec: NoiseSpec | None = None, previews: bool = True,
             overwrite: bool = False, progress: bool = True,
             sensor: str | SensorProfile = DEFAULT_SENSOR) -> list[Path]:
    """Generate ``scenes`` x ``episodes`` sequences under ``out`` and return their folders.

    Args:
        out: output folder (created).
        family: ``"home"`` or ``"commercial"``.
        scenes, episodes: number of scenes, episodes per scene.
        seed: run seed (scene seeds derive from it, see :func:`scene_seed`).
        width, height: image size; fovy_deg: vertical field of view (square pixels, centred principal point).
        noise: legacy: also add the old :class:`NoiseSpec` depth and RGB noise (on top of ``sensor``).
        loop: loop episodes (back to the start through two waypoints) instead of start-goal episodes.
        low_texture: flat, unmarked textures.
        layout: commercial layout (office, supermarket, hospital, library); None draws one per scene.
        max_frames: cap on frames per sequence (None: the whole expert episode).
        robot, limits, mount_range: robot size, motion limits and frame rate, camera mount ranges.
        noise_spec: the legacy noise model used with ``noise`` (default :class:`NoiseSpec`).
        sensor: the sensor profile or its name (``kinect-v1``, the default, or ``clean``: exact images and
            exact wheel odometry); its ``wheel`` corrupts the recorded odometry (sidecar ``odometry``).
        previews: also write ``contact_sheet.png`` and ``map.png`` in each sequence folder.
        overwrite: replace existing sequence folders.
        progress: show a tqdm progress bar.
    """
    from logogeo.camera import PinholeCamera
    from logogeo.io import write_sequence
    from logogeo.sim.world import World

    cfg = GenerateConfig(family=family, scenes=scenes, episodes=episodes, seed=seed, width=width, height=height,
                         fovy_deg=fovy_deg, noise=noise, loop=loop, low_texture=low_texture, layout=layout,
                         max_frames=max_frames, robot=robot, limits=limits, mount_range=mount_range,
                         noise_spec=noise_spec or NoiseSpec(), previews=previews, sensor=get_profile(sensor))
    fam = FAMILIES.index(family)
    out = Path(out)
    if not overwrite:  # before rendering anything, not after the first scene
        existing = [out / f"{family}_s{i:03d}_e{j:02d}" for i in range(scenes) for j in range(episodes)]
        existing = [p for p in existing if p.exists()]
        if existing:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise FileExistsError(f"{existing[0]}{more} already exist(s): pass overwrite=True (--overwrite) "
                                  "to replace, or choose another output folder")
    out.mkdir(parents=True, exist_ok=True)
    camera = PinholeCamera.from_fov(width, height, math.radians(fovy_deg))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=scenes * episodes, desc=f"generate {family}", unit="seq")
    written: list[Path] = []
    try:
        for i in range(scenes):
            scene = make_scene(family, scene_seed(seed, i), low_texture=low_texture, layout=layout)
            world = World(scene, camera=camera, robot=robot, limits=limits, znear=cfg.znear, zfar=cfg.zfar,
                          noise=cfg.noise_spec if noise else None, sensor=cfg.sensor)
            grid = navigation_grid(scene, robot)
            try:
                for j in range(episodes):
                    rng = np.random.default_rng(np.random.SeedSequence([int(seed), i, j, fam]))
                    mount = sample_mount(rng, mount_range)
                    world.set_mount(mount)
                    world.rng = np.random.default_rng(np.random.SeedSequence([int(seed), i, j, fam, 1]))
                    ep = None
                    for _ in range(10):  # expert poses must be collision free in MuJoCo too
                        cand = sample_episode(grid, rng, kind="loop" if loop else "goal", robot=robot,
                                              limits=limits)
                        if not any(world.collides(p) for p in cand.poses):
                            ep = cand
                            break
                    if ep is None:
                        raise EpisodeError(f"scene {i}: every sampled expert path collides in MuJoCo")
                    K = len(ep) if max_frames is None else min(len(ep), max_frames)
                    odo = noisy_odometry(ep.increments, rng, cfg.sensor.wheel)
                    name = f"{family}_s{i:03d}_e{j:02d}"
                    meta = episode_meta(scene, ep, mount, cfg, name=name, scene_index=i, episode_index=j,
                                        odometry=odo, n_frames=K)
                    world.reset(ep.poses[0])
                    keep = set(_frame_indices(K)) if previews else set()
                    kept: list[Any] = []

                    def frames() -> Iterator[Any]:
                        for f in render_episode(world, ep, K):
                            if f.index in keep:
                                kept.append(f)
                            yield f

                    seq = write_sequence(out / name, frames(), meta, depth_scale=5000.0, overwrite=overwrite,
                                         depth_overflow="invalid")
                    if previews:
                        lay = scene.layout
                        info = (f"{name}: {family}/{lay} seed {scene.seed}, {ep.kind}, {ep.geodesic:.1f} m, "
                                f"{K} frames, cam h={mount.height:.2f} m pitch={math.degrees(mount.pitch):.0f} deg")
                        contact_sheet(kept, seq / "contact_sheet.png", title=info)
                        plot_episode_map(scene, ep, seq / "map.png", robot=robot, title=info, n_frames=K)
                    written.append(Path(seq))
                    if bar is not None:
                        bar.update(1)
            finally:
                world.close()
    finally:
        if bar is not None:
            bar.close()
    return written
