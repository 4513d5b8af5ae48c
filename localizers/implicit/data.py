"""Training data for the implicit model: windows rendered in the embedded world, cached on disk once.

Cache layout (one folder, written atomically by renaming a temporary folder)::

    meta.json     the data config, the cache format, the camera (at model resolution), counts, timing,
                  and ``scenes``: per rendered scene its split, index, family and sensor profile (the draw)
    rgb.npy       (F, H, W, 3) uint8   frames at the model's input size (through the scene's sensor profile)
    depth.npy     (F, H, W)    float16 metres (0 = invalid), through the scene's sensor profile: the input
    target_depth.npy (F, H, W) float16 metres, the exact depth of the rigid, calibrated camera: the targets
    pose.npy      (F, 3)       float64 chassis pose (x, y, yaw) in the scene's world frame
    mount.npy     (F, 2)       float64 camera mount (height m, pitch rad) of the frame's episode
    goal.npy      (F, 2)       float64 the episode's goal (world frame)
    episode.npy   (F,)         int32   global episode index
    split.npy     (F,)         int8    0 = train scene, 1 = held-out (validation) scene

Frames are rendered at 160x120 (the world's default, as the drift sequences are) and resampled to
the model size with :func:`localizers.implicit.preprocess.resize_rgbd`, the same function the
localizer applies at inference. Scenes alternate between the two families (home, commercial);
every episode draws its own mount (height 0.25-1.25 m, pitch 0-30 degrees). Every scene is rendered
through its own sensor profile, drawn around the base profile (``kinect-v1``, the benchmark's default)
by :func:`logogeo.sim.sensor_random.randomized_profile` with ``DataConfig.sensor_spread`` (+-50 %: noise,
quantisation, holes, rolling shutter, RGB-depth offset, calibration errors, shake); the draw is recorded
in ``meta.json``. The inputs are those images; the targets are the true poses and the clean geometry
(``target_depth.npy``: the same view rendered exactly, by a second, noise-free world).

Targets are derived on the fly (:func:`make_batch`), all in the last frame's chassis ``L``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from localizers.implicit.preprocess import ray_grid, resize_rgbd
from logogeo.lie.matrix import act_points, planar_matrix, xytheta_between
from logogeo.mount import mount_matrix
from logogeo.scene_parts import SceneParts
from logogeo.sim.config import FOV_Y_DEG
from logogeo.sim.sensor import DEFAULT_SENSOR

__all__ = ["DataConfig", "WindowCache", "build_cache", "make_batch", "mount_matrix", "TRAIN_SEED", "CACHE_FORMAT",
           "cache_digest", "scene_profile"]

CACHE_FORMAT = 2
"""Version of the cache's content rule, part of :meth:`DataConfig.key` and of ``meta.json`` (1: the old
``NoiseSpec`` on part of the scenes, targets from the noisy depth; 2: a sensor profile drawn per scene,
clean depth targets). A cache of another format is never reused."""

TRAIN_SEED = 50_505
"""Run seed of the training scenes (``logogeo.sim.scene_seed(TRAIN_SEED, i)``), away from the small
seeds that the drift and demo sequences use."""


@dataclass(frozen=True)
class DataConfig:
    """What the cache holds.

    Attributes:
        scenes: training scenes (families alternate: home, commercial, ...).
        val_scenes: held-out scenes for validation (a different run seed).
        episodes: start-goal episodes per scene (each with its own random mount).
        max_frames: frames kept per start-goal episode (the first ``max_frames`` of the expert path).
        loop_episodes: loop episodes per scene (``sample_episode(kind="loop")``: out to two waypoints
            and back, with the turns on the spot at the waypoints that start-goal paths rarely have).
        loop_max_frames: frames kept per loop episode.
        mount_margin: the mounts are drawn from the benchmark's range (height 0.25-1.25 m, pitch
            0-30 degrees) widened by this fraction of its span at both ends, so that the range's
            extremes are not at the edge of what the model saw (a regressor pulls those inwards).
        width, height: model input size; render_width, render_height: render size.
        fovy_deg: vertical field of view.
        sensor: the base sensor profile (a name of :data:`logogeo.sim.sensor.PROFILES`) every scene's profile is
            drawn around.
        sensor_spread: each randomized field of the profile is the base's times a factor drawn uniformly in
            ``[1 - spread, 1 + spread]``, per scene (:func:`logogeo.sim.sensor_random.randomized_profile`; 0: the base
            profile itself on every scene).
        seed: run seed of the training scenes (validation uses ``seed + 1``).
    """

    scenes: int = field(default=108, metadata={"help": "Training scenes (both families)."})
    val_scenes: int = field(default=4, metadata={"help": "Held-out validation scenes."})
    episodes: int = field(default=3, metadata={"help": "Start-goal episodes per scene, each with a random mount."})
    max_frames: int = field(default=120, metadata={"help": "Frames per start-goal episode."})
    loop_episodes: int = field(default=1, metadata={
        "help": "Loop episodes per scene (out and back, with turns on the spot)."})
    loop_max_frames: int = field(default=240, metadata={"help": "Frames per loop episode."})
    mount_margin: float = field(default=0.1, metadata={
        "help": "Widen the mount range (height 0.25-1.25 m, pitch 0-30 deg) by this fraction of its span at "
                "both ends."})
    width: int = 80
    height: int = 60
    render_width: int = 160
    render_height: int = 120
    fovy_deg: float = FOV_Y_DEG
    sensor: str = field(default=DEFAULT_SENSOR, metadata={
        "help": "Base sensor profile of the training data; each scene draws its own profile around it."})
    sensor_spread: float = field(default=0.5, metadata={
        "help": "Per-scene sensor draw: each noise, hole, timing, calibration and shake parameter of the base "
                "profile times a factor in [1 - spread, 1 + spread] (0: the base profile on every scene)."})
    seed: int = TRAIN_SEED

    def __post_init__(self) -> None:
        from logogeo.sim.sensor import PROFILES
        from logogeo.sim.sensor_random import randomized_ranges

        if self.sensor not in PROFILES:
            from logogeo.config import ConfigError

            raise ConfigError(f"--sensor {self.sensor!r}: expected one of {', '.join(PROFILES)}")
        randomized_ranges(self.sensor, self.sensor_spread)  # ConfigError for a spread outside [0, 1]

    def key(self) -> str:
        import hashlib

        return hashlib.sha1(json.dumps({"format": CACHE_FORMAT, **asdict(self)}, sort_keys=True).encode()
                            ).hexdigest()[:10]

    def sensor_rule(self) -> dict[str, Any]:
        """The sensor rule of the data, as recorded in checkpoints: base profile and spread."""
        return {"base": self.sensor, "spread": self.sensor_spread, "per": "scene"}


def scene_profile(cfg: DataConfig, split: int, index: int) -> Any:
    """The sensor profile of scene ``index`` of ``split`` (0 train, 1 validation): a draw around ``cfg.sensor``
    from its own stream ``(run seed, index, 7)``, apart from the scene's episode and mount draws."""
    from logogeo.sim.sensor_random import randomized_profile

    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed + split, index, 7]))
    return randomized_profile(cfg.sensor, rng, cfg.sensor_spread)


def default_cache_dir() -> Path:
    return Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo")) / "implicit"


def build_cache(folder: str | os.PathLike[str], cfg: DataConfig = DataConfig(), progress: bool = True) -> Path:
    """Render the windows' frames into ``folder`` (skipped when a complete cache with this config and format
    exists; FileExistsError for a cache of another config or format)."""
    from logogeo.camera import PinholeCamera

    folder = Path(folder)
    if _cache_present(folder, cfg):
        return folder
    t0 = time.perf_counter()
    cam = PinholeCamera.from_fov(cfg.render_width, cfg.render_height, math.radians(cfg.fovy_deg))
    frames = _Frames()
    jobs = [(0, i) for i in range(cfg.scenes)] + [(1, i) for i in range(cfg.val_scenes)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="render training scenes", unit="scene")
    mount_range = _mount_range(cfg)
    parts = SceneParts(folder.with_name(folder.name + ".parts"), {"config": asdict(cfg), "format": CACHE_FORMAT})
    for split, i in jobs:
        if _scene_frames(cfg, split, i, cam, mount_range, frames, parts) and bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    _write_cache(folder, cfg, frames, cam.resized(cfg.width, cfg.height), t0)
    parts.clear()
    return folder


_LISTS = ("rgbs", "depths", "targets", "poses", "mounts", "goals", "eps", "splits")


def _scene_frames(cfg: DataConfig, split: int, i: int, cam: Any, mount_range: Any, frames: _Frames,
                  parts: SceneParts) -> bool:
    """Append scene ``i`` of ``split`` to ``frames``: read back from ``parts`` where an earlier, stopped build
    kept it, else rendered (and kept). Episode indices are kept per scene and offset on the way in, so a
    resumed build gives the same arrays as one in a single sitting. False where the layout failed."""
    local = _Frames()
    stores = {"f": {k: getattr(local, k) for k in _LISTS}}
    found, record = parts.load(split, i, stores)
    if not found:
        record = local.scenes[0] if _render_scene(cfg, split, i, cam, mount_range, local) else None
        parts.save(split, i, record, stores, {"f": 0})
    if record is None:
        return False
    for k in _LISTS:
        getattr(frames, k).extend(getattr(local, k) if k != "eps" else [e + frames.episodes for e in local.eps])
    frames.episodes += len(set(local.eps))
    frames.scenes.append(record)
    return True


def _cache_present(folder: Path, cfg: DataConfig) -> bool:
    """Whether ``folder`` holds a complete cache of this config and format; FileExistsError for one of another."""
    if not (folder / "meta.json").exists():
        return False
    meta = json.loads((folder / "meta.json").read_text())
    if meta.get("config") == json.loads(json.dumps(asdict(cfg))) and meta.get("format") == CACHE_FORMAT:
        return True
    raise FileExistsError(f"{folder} holds a cache with another data config or format (format "
                          f"{meta.get('format', 1)}, this code writes {CACHE_FORMAT}); choose another --data "
                          "folder")


def _mount_range(cfg: DataConfig) -> Any:
    """The benchmark's mount range widened by ``cfg.mount_margin`` of its span at both ends."""
    from logogeo.sim.config import MountRange

    base = MountRange()
    dh, dp = (base.height[1] - base.height[0]) * cfg.mount_margin, (base.pitch[1] - base.pitch[0]) * cfg.mount_margin
    return MountRange(height=(base.height[0] - dh, base.height[1] + dh), pitch=(base.pitch[0] - dp, base.pitch[1] + dp))


@dataclass
class _Frames:
    """The cache's frames as they are rendered (one entry per frame in each list), the episodes so far and
    each rendered scene's record for ``meta.json``."""

    rgbs: list[np.ndarray] = field(default_factory=list)
    depths: list[np.ndarray] = field(default_factory=list)
    targets: list[np.ndarray] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    mounts: list[tuple[float, float]] = field(default_factory=list)
    goals: list[Any] = field(default_factory=list)
    eps: list[int] = field(default_factory=list)
    splits: list[int] = field(default_factory=list)
    episodes: int = 0
    scenes: list[dict[str, Any]] = field(default_factory=list)


def _render_scene(cfg: DataConfig, split: int, i: int, cam: Any, mount_range: Any, frames: _Frames) -> bool:
    """Render scene ``i`` of ``split`` (0 train, 1 validation): its episodes, each with its own mount, through
    the scene's sensor profile and exactly; False where the layout failed (the scene is skipped)."""
    from logogeo.sim import World, make_scene, navigation_grid, sample_mount, scene_seed

    run_seed = cfg.seed + split
    family = ("home", "commercial")[i % 2]
    profile = scene_profile(cfg, split, i)
    rng = np.random.default_rng(np.random.SeedSequence([run_seed, i]))
    try:
        scene = make_scene(family, scene_seed(run_seed, i))
    except Exception:  # pragma: no cover - a failed layout: skip the scene
        return False
    world = World(scene, camera=cam, sensor=profile, seed=int(rng.integers(2**31)))
    exact = World(scene, camera=cam)  # the clean view of the same pose and mount: the targets' depth
    grid = navigation_grid(scene)
    f0 = len(frames.rgbs)
    try:
        kinds = [("goal", cfg.max_frames)] * cfg.episodes + [("loop", cfg.loop_max_frames)] * cfg.loop_episodes
        for kind, max_frames in kinds:
            mount = sample_mount(rng, mount_range)
            world.set_mount(mount)
            exact.set_mount(mount)
            ep = _free_episode(grid, rng, kind, world, max_frames)
            if ep is None:
                continue
            _render_episode(cfg, world, exact, ep, min(len(ep), max_frames), mount, split, frames)
            frames.episodes += 1
    finally:
        world.close()
        exact.close()
    frames.scenes.append({"split": split, "index": i, "family": family, "frames": len(frames.rgbs) - f0,
                          "sensor": profile.to_dict()})
    return True


def _free_episode(grid: Any, rng: np.random.Generator, kind: str, world: Any, max_frames: int) -> Any:
    """An episode of ``kind`` whose first ``max_frames`` poses are free of collisions (5 tries), or None."""
    from logogeo.sim import sample_episode

    for _try in range(5):
        try:
            cand = sample_episode(grid, rng, kind=kind)
        except Exception:
            return None
        if not any(world.collides(p) for p in cand.poses[:max_frames]):
            return cand
    return None


def _render_episode(cfg: DataConfig, world: Any, exact: Any, ep: Any, K: int, mount: Any, split: int,
                    frames: _Frames) -> None:
    """The first ``K`` frames of an episode at the model's size: the input through the sensor, the target
    depth exact."""
    world.reset(ep.poses[0])  # a new episode: no motion from the last frame of the previous one
    for k in range(K):
        world.set_pose(ep.poses[k])
        rgb, depth = world.render()
        exact.set_pose(ep.poses[k])
        rgb_true, depth_true = exact.render()
        r, d = resize_rgbd(rgb, depth, cfg.width, cfg.height)
        _, dt = resize_rgbd(rgb_true, depth_true, cfg.width, cfg.height)
        frames.rgbs.append(r)
        frames.depths.append(d.astype(np.float16))
        frames.targets.append(dt.astype(np.float16))
        frames.poses.append(ep.poses[k])
        frames.mounts.append((mount.height, mount.pitch))
        frames.goals.append(ep.goal)
        frames.eps.append(frames.episodes)
        frames.splits.append(split)


def _write_cache(folder: Path, cfg: DataConfig, frames: _Frames, small: Any, t0: float) -> None:
    """Write the arrays and ``meta.json`` into a temporary folder, then rename it to ``folder``."""
    tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name, images in (("rgb", frames.rgbs), ("depth", frames.depths), ("target_depth", frames.targets)):
        np.save(tmp / f"{name}.npy", np.stack(images))
        images.clear()  # the frames are in the stacked copy on disk: free them before the next stack
    np.save(tmp / "pose.npy", np.asarray(frames.poses, np.float64))
    np.save(tmp / "mount.npy", np.asarray(frames.mounts, np.float64))
    np.save(tmp / "goal.npy", np.asarray(frames.goals, np.float64))
    np.save(tmp / "episode.npy", np.asarray(frames.eps, np.int32))
    np.save(tmp / "split.npy", np.asarray(frames.splits, np.int8))
    meta = {"config": asdict(cfg), "format": CACHE_FORMAT, "frames": len(frames.poses), "episodes": frames.episodes,
            "camera": {"fx": small.fx, "fy": small.fy, "cx": small.cx, "cy": small.cy,
                       "width": small.width, "height": small.height},
            "sensor": cfg.sensor_rule(), "scenes": frames.scenes,
            "seconds": time.perf_counter() - t0}
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)


# ------------------------------------------------------------------------------ the cache
def cache_digest(folder: str | os.PathLike[str]) -> str:
    """A cheap fingerprint of a window cache: SHA-1 of its ``meta.json`` (without the timing), the shape and
    dtype of every array, and the bytes of the small ones (poses, mounts, goals, episodes, splits). A copy of
    the folder has the same digest; a cache of another config, format or scene draw has another."""
    import hashlib

    folder = Path(folder)
    meta = json.loads((folder / "meta.json").read_text())
    meta.pop("seconds", None)
    h = hashlib.sha1(json.dumps(meta, sort_keys=True).encode())
    for f in sorted(folder.glob("*.npy")):
        a = np.load(f, mmap_mode="r")
        h.update(f"{f.name}:{a.shape}:{a.dtype.str}".encode())
        if f.stem in ("pose", "mount", "goal", "episode", "split"):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


class WindowCache:
    """The cached frames (memory-mapped) and the valid windows of a split.

    ``target_depth`` is the exact depth the targets are made of (a cache of format 1 has none: its depth
    stands in)."""

    def __init__(self, folder: str | os.PathLike[str], window: int) -> None:
        folder = Path(folder)
        self.folder = folder
        self.meta = json.loads((folder / "meta.json").read_text())
        self.rgb = np.load(folder / "rgb.npy", mmap_mode="r")
        self.depth = np.load(folder / "depth.npy", mmap_mode="r")
        td = folder / "target_depth.npy"
        self.target_depth = np.load(td, mmap_mode="r") if td.exists() else self.depth
        self.pose = np.load(folder / "pose.npy")
        self.mount = np.load(folder / "mount.npy")
        self.goal = np.load(folder / "goal.npy")
        self.episode = np.load(folder / "episode.npy")
        self.split = np.load(folder / "split.npy")
        self.window = window
        c = self.meta["camera"]
        from logogeo.camera import PinholeCamera

        self.camera = PinholeCamera(c["fx"], c["fy"], c["cx"], c["cy"], c["width"], c["height"])
        self.rays = ray_grid(self.camera)
        F = len(self.episode)
        starts = np.arange(max(0, F - window + 1))
        same = self.episode[starts] == self.episode[starts + window - 1]
        self.starts = {s: starts[same & (self.split[starts] == s)] for s in (0, 1)}

    def windows(self, split: int) -> np.ndarray:
        return self.starts[split]

    @property
    def digest(self) -> str:
        """:func:`cache_digest` of the folder (computed once)."""
        if not hasattr(self, "_digest"):
            self._digest = cache_digest(self.folder)
        return self._digest

    def statistics(self, n: int = 4000, seed: int = 0) -> dict[str, np.ndarray]:
        """Per-index mean/std of the chassis and camera-translation targets over training windows."""
        rng = np.random.default_rng(seed)
        st = self.windows(0)
        pick = st[rng.integers(len(st), size=min(n, len(st)))]
        b = make_batch(self, pick, rng=rng, with_images=False)  # with mirroring: y and yaw centred
        ch, ct = b["chassis"].astype(np.float64), b["T_L_cam"][..., :3, 3].astype(np.float64)
        floor = np.array([0.005, 0.005, math.radians(0.2)])
        cs = np.maximum(ch.std(0), floor)
        cs[-1] = 1.0
        return {"chassis_mean": ch.mean(0) * np.array([1, 0, 0]), "chassis_std": cs,
                "cam_t_mean": ct.mean(0) * np.array([1, 0, 1]), "cam_t_std": np.maximum(ct.std(0), 0.005)}


def make_batch(cache: WindowCache, starts: np.ndarray, rng: np.random.Generator | None,
               with_images: bool = True) -> dict[str, np.ndarray]:
    """Inputs and targets for windows starting at ``starts`` (numpy, float32 images).

    Inputs: ``rgb``, ``depth`` (the sensor's images), ``rays``, ``goal_in``. Targets: the poses
    (``chassis``, ``T_L_cam``, ``mount``, ``goal``) and the clean geometry: ``target_depth`` (the exact
    depth of the same view), ``local_points`` / ``world_points`` unprojected from it and ``valid``
    (``target_depth > 0``), so holes and noise of the input do not reach the targets.

    With ``rng`` (training) the windows are augmented: a horizontal mirror (the chassis y and yaw
    change sign), a brightness/contrast jitter, and now and then a "start of run" window whose
    first frames repeat (as the localizer pads its first windows).
    """
    N = cache.window
    B = len(starts)
    idx = starts[:, None] + np.arange(N)[None, :]
    flip = np.zeros(B, bool)
    if rng is not None:
        pad = rng.random(B) < (0.05 if N > 1 else 0.0)  # a single frame has nothing to repeat
        for b in np.nonzero(pad)[0]:
            k = int(rng.integers(1, N))
            idx[b, :k] = idx[b, k]
        flip = rng.random(B) < 0.5
    P = cache.pose[idx]  # (B, N, 3)
    rel = xytheta_between(P[:, -1:], P)  # (B, N, 3) pose of frame i in L
    rel[flip, :, 1:] *= -1.0
    h, pitch = cache.mount[idx[:, 0], 0], cache.mount[idx[:, 0], 1]
    T_base_cam = mount_matrix(h, pitch)  # (B, 4, 4)
    T_L_cam = planar_matrix(rel) @ T_base_cam[:, None]
    g_world = cache.goal[idx[:, 0]]
    if rng is not None:
        g_world = g_world + rng.normal(0.0, 1.0, g_world.shape)
    g0 = xytheta_between(P[:, 0], np.concatenate([g_world, np.zeros((B, 1))], -1))[:, :2]
    gL = xytheta_between(P[:, -1], np.concatenate([g_world, np.zeros((B, 1))], -1))[:, :2]
    g0[flip, 1] *= -1
    gL[flip, 1] *= -1
    out: dict[str, np.ndarray] = {"chassis": rel.astype(np.float32), "T_L_cam": T_L_cam.astype(np.float32),
                                  "goal_in": g0.astype(np.float32), "goal": gL.astype(np.float32),
                                  "mount": np.stack([h, pitch], -1).astype(np.float32)}
    if not with_images:
        return out
    rgb = cache.rgb[idx.reshape(-1)].reshape(B, N, *cache.rgb.shape[1:]).astype(np.float32) / 255.0
    depth = cache.depth[idx.reshape(-1)].reshape(B, N, *cache.depth.shape[1:]).astype(np.float32)
    tdepth = depth if cache.target_depth is cache.depth else \
        cache.target_depth[idx.reshape(-1)].reshape(B, N, *cache.depth.shape[1:]).astype(np.float32)
    if flip.any():
        rgb[flip] = rgb[flip][:, :, :, ::-1]
        depth[flip] = depth[flip][:, :, :, ::-1]
        if tdepth is not depth:
            tdepth[flip] = tdepth[flip][:, :, :, ::-1]
    if rng is not None:
        gain = rng.uniform(0.8, 1.2, (B, 1, 1, 1, 1)).astype(np.float32)
        bias = rng.uniform(-0.08, 0.08, (B, 1, 1, 1, 1)).astype(np.float32)
        rgb = np.clip(rgb * gain + bias, 0.0, 1.0)
    rays = cache.rays  # symmetric about the centre: a mirrored image has the same rays
    local = np.concatenate([tdepth[..., None] * rays, tdepth[..., None]], axis=-1)  # (B,N,H,W,3)
    world = act_points(T_L_cam[:, :, None, None], local)
    out.update({"rgb": np.ascontiguousarray(rgb), "depth": np.ascontiguousarray(depth), "rays": rays,
                "target_depth": np.ascontiguousarray(tdepth),
                "local_points": local.astype(np.float32), "world_points": world.astype(np.float32),
                "valid": tdepth > 0})
    return out
