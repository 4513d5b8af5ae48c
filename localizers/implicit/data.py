"""Training data for the implicit model: windows rendered in the embedded world, cached on disk once.

Cache layout (one folder, written atomically by renaming a temporary folder)::

    meta.json     the data config, the camera (at model resolution), counts, timing
    rgb.npy       (F, H, W, 3) uint8   frames at the model's input size
    depth.npy     (F, H, W)    float16 metres (0 = invalid)
    pose.npy      (F, 3)       float64 chassis pose (x, y, yaw) in the scene's world frame
    mount.npy     (F, 2)       float64 camera mount (height m, pitch rad) of the frame's episode
    goal.npy      (F, 2)       float64 the episode's goal (world frame)
    episode.npy   (F,)         int32   global episode index
    split.npy     (F,)         int8    0 = train scene, 1 = held-out (validation) scene

Frames are rendered at 160x120 (the world's default, as the drift sequences are) and resampled to
the model size with :func:`localizers.implicit.preprocess.resize_rgbd`, the same function the
localizer applies at inference. Scenes alternate between the two families (home, commercial);
every episode draws its own mount (height 0.25-1.25 m, pitch 0-30 degrees); half of the scenes
are rendered with sensor noise.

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

import numpy as np

from localizers.implicit.preprocess import ray_grid, resize_rgbd
from logogeo.lie.matrix import planar_matrix, xytheta_between

__all__ = ["DataConfig", "WindowCache", "build_cache", "make_batch", "mount_matrix", "TRAIN_SEED"]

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
        noisy_fraction: fraction of scenes rendered with sensor noise.
        seed: run seed of the training scenes (validation uses ``seed + 1``).
    """

    scenes: int = field(default=36, metadata={"help": "Training scenes (both families)."})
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
    fovy_deg: float = 58.0
    noisy_fraction: float = 0.5
    seed: int = TRAIN_SEED

    def key(self) -> str:
        import hashlib

        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


def default_cache_dir() -> Path:
    return Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo")) / "implicit"


def build_cache(folder: str | os.PathLike[str], cfg: DataConfig = DataConfig(), progress: bool = True) -> Path:
    """Render the windows' frames into ``folder`` (skipped when a complete cache with this config exists)."""
    from logogeo.camera import PinholeCamera
    from logogeo.sim import World, make_scene, navigation_grid, sample_episode, sample_mount, scene_seed
    from logogeo.sim.config import MountRange, NoiseSpec

    folder = Path(folder)
    if (folder / "meta.json").exists():
        meta = json.loads((folder / "meta.json").read_text())
        if meta.get("config") == asdict(cfg):
            return folder
        raise FileExistsError(f"{folder} holds a cache with another data config; choose another --data folder")
    t0 = time.perf_counter()
    cam = PinholeCamera.from_fov(cfg.render_width, cfg.render_height, math.radians(cfg.fovy_deg))
    small = cam.resized(cfg.width, cfg.height)
    base = MountRange()
    dh, dp = (base.height[1] - base.height[0]) * cfg.mount_margin, (base.pitch[1] - base.pitch[0]) * cfg.mount_margin
    mount_range = MountRange(height=(base.height[0] - dh, base.height[1] + dh),
                             pitch=(base.pitch[0] - dp, base.pitch[1] + dp))
    rgbs, depths, poses, mounts, goals, eps, splits = [], [], [], [], [], [], []
    jobs = [(0, i) for i in range(cfg.scenes)] + [(1, i) for i in range(cfg.val_scenes)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="render training scenes", unit="scene")
    n_ep = 0
    families = ("home", "commercial")
    for split, i in jobs:
        run_seed = cfg.seed + split
        family = families[i % 2]
        noisy = (i % 4) >= 4 * (1 - cfg.noisy_fraction) if cfg.noisy_fraction < 1 else True
        rng = np.random.default_rng(np.random.SeedSequence([run_seed, i]))
        try:
            scene = make_scene(family, scene_seed(run_seed, i))
        except Exception:  # pragma: no cover - a failed layout: skip the scene
            continue
        world = World(scene, camera=cam, noise=NoiseSpec() if noisy else None, seed=int(rng.integers(2**31)))
        grid = navigation_grid(scene)
        try:
            kinds = [("goal", cfg.max_frames)] * cfg.episodes + [("loop", cfg.loop_max_frames)] * cfg.loop_episodes
            for kind, max_frames in kinds:
                mount = sample_mount(rng, mount_range)
                world.set_mount(mount)
                ep = None
                for _try in range(5):
                    try:
                        cand = sample_episode(grid, rng, kind=kind)
                    except Exception:
                        break
                    if not any(world.collides(p) for p in cand.poses[:max_frames]):
                        ep = cand
                        break
                if ep is None:
                    continue
                K = min(len(ep), max_frames)
                for k in range(K):
                    world.set_pose(ep.poses[k])
                    rgb, depth = world.render()
                    r, d = resize_rgbd(rgb, depth, cfg.width, cfg.height)
                    rgbs.append(r)
                    depths.append(d.astype(np.float16))
                    poses.append(ep.poses[k])
                    mounts.append((mount.height, mount.pitch))
                    goals.append(ep.goal)
                    eps.append(n_ep)
                    splits.append(split)
                n_ep += 1
        finally:
            world.close()
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    tmp = folder.with_name(folder.name + f".tmp{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    np.save(tmp / "rgb.npy", np.stack(rgbs))
    np.save(tmp / "depth.npy", np.stack(depths))
    np.save(tmp / "pose.npy", np.asarray(poses, np.float64))
    np.save(tmp / "mount.npy", np.asarray(mounts, np.float64))
    np.save(tmp / "goal.npy", np.asarray(goals, np.float64))
    np.save(tmp / "episode.npy", np.asarray(eps, np.int32))
    np.save(tmp / "split.npy", np.asarray(splits, np.int8))
    meta = {"config": asdict(cfg), "frames": len(rgbs), "episodes": n_ep,
            "camera": {"fx": small.fx, "fy": small.fy, "cx": small.cx, "cy": small.cy,
                       "width": small.width, "height": small.height},
            "seconds": time.perf_counter() - t0}
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
    return folder


# ------------------------------------------------------------------------------ geometry helpers
def mount_matrix(height: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """``T_base_cam`` ``(..., 4, 4)`` of yaw-free mounts (see ``logogeo.mount``)."""
    sp, cp = np.sin(pitch), np.cos(pitch)
    M = np.zeros(np.shape(height) + (4, 4))
    # columns: x_c = (0,-1,0), y_c = (-sin, 0, -cos), z_c = (cos, 0, -sin)
    M[..., 1, 0] = -1.0
    M[..., 0, 1], M[..., 2, 1] = -sp, -cp
    M[..., 0, 2], M[..., 2, 2] = cp, -sp
    M[..., 2, 3] = height
    M[..., 3, 3] = 1.0
    return M


# ------------------------------------------------------------------------------ the cache
class WindowCache:
    """The cached frames (memory-mapped) and the valid windows of a split."""

    def __init__(self, folder: str | os.PathLike[str], window: int) -> None:
        folder = Path(folder)
        self.folder = folder
        self.meta = json.loads((folder / "meta.json").read_text())
        self.rgb = np.load(folder / "rgb.npy", mmap_mode="r")
        self.depth = np.load(folder / "depth.npy", mmap_mode="r")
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
    if flip.any():
        rgb[flip] = rgb[flip][:, :, :, ::-1]
        depth[flip] = depth[flip][:, :, :, ::-1]
    if rng is not None:
        gain = rng.uniform(0.8, 1.2, (B, 1, 1, 1, 1)).astype(np.float32)
        bias = rng.uniform(-0.08, 0.08, (B, 1, 1, 1, 1)).astype(np.float32)
        rgb = np.clip(rgb * gain + bias, 0.0, 1.0)
    rays = cache.rays  # symmetric about the centre: a mirrored image has the same rays
    local = np.concatenate([depth[..., None] * rays, depth[..., None]], axis=-1)  # (B,N,H,W,3)
    R, t = T_L_cam[:, :, None, None, :3, :3], T_L_cam[:, :, None, None, :3, 3]
    world = (R @ local[..., None])[..., 0] + t
    out.update({"rgb": np.ascontiguousarray(rgb), "depth": np.ascontiguousarray(depth), "rays": rays,
                "local_points": local.astype(np.float32), "world_points": world.astype(np.float32),
                "valid": depth > 0})
    return out
