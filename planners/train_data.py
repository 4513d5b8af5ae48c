"""The planners' training data: expert samples rendered in the embedded world, cached once (:func:`build_data`).

See :mod:`planners.train` for what a sample holds; :class:`planners.train_config.DataConfig` for
the options. Every scene is rendered through its own sensor profile, drawn around
``DataConfig.sensor`` (:func:`scene_profile`; recorded in ``meta.json``), with its frames in time
order (an episode's frames one after the other; an off-path window's frames each after the frame
before it), so the rolling shutter, the RGB-depth offset and the motion blur see the camera's motion.
:func:`data_digest` fingerprints a data folder for the checkpoints and the resume check.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from logogeo.lie.matrix import xytheta_act, xytheta_compose
from planners._learned import (
    actions_to_poses,
    clearance_label,
    pose_token_features,
    poses_to_actions,
    rotated_negatives,
)
from planners.diffusion import bev_grid, frame_points, relative_poses
from planners.train_config import BACKBONE_OFFSETS, DATA_FORMAT, DataConfig

__all__ = ["build_data", "file_hash", "scene_profile", "data_digest"]


def scene_profile(cfg: DataConfig, split: int, index: int) -> Any:
    """The sensor profile of scene ``index`` of ``split`` (0 train, 1 validation): a draw around ``cfg.sensor``
    from its own stream ``(run seed, index, 7)``, apart from the scene's episode draws."""
    from logogeo.sim.sensor_random import randomized_profile

    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed + split, index, 7]))
    return randomized_profile(cfg.sensor, rng, cfg.sensor_spread)


def _npz_arrays(path: Path) -> list[tuple[str, tuple[int, ...], str]]:
    """``(name, shape, dtype)`` of each array of an ``.npz`` (headers only, nothing loaded)."""
    import zipfile

    out = []
    with zipfile.ZipFile(path) as z:
        for name in sorted(z.namelist()):
            with z.open(name) as f:
                version = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = read(f)
            out.append((name, tuple(shape), np.dtype(dtype).str))
    return out


def data_digest(files: dict[str, Path]) -> str:
    """A cheap fingerprint of planner data: SHA-1 of ``meta.json`` (and ``backbone.json``) without the timing,
    the name, shape and dtype of every cached array, and the split/scene arrays' bytes."""
    h = hashlib.sha1()
    folder = Path(files["geometry"]).parent
    for side in ("meta.json", "backbone.json"):
        if (folder / side).exists() and (side == "meta.json" or "backbone" in files):
            m = json.loads((folder / side).read_text())
            m.pop("seconds", None)
            m.pop("backbone", None)  # the path it was copied from; its hash stays
            h.update(json.dumps(m, sort_keys=True).encode())
    for key in ("geometry", "backbone"):
        if key in files and Path(files[key]).exists():
            h.update(repr(_npz_arrays(Path(files[key]))).encode())
    with np.load(files["geometry"]) as z:
        for k in ("split", "scene"):
            h.update(np.ascontiguousarray(z[k]).tobytes())
    return h.hexdigest()[:16]


def file_hash(path: Path) -> str:
    """The first 12 hex digits of a file's SHA-1."""
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def build_data(folder: str | os.PathLike[str], cfg: DataConfig | None = None, backbone: str | None = None,
               progress: bool = True) -> dict[str, Path]:
    """Render the samples into ``folder`` (skipped when present). With ``backbone`` (a path to an
    implicit checkpoint) the backbone features are computed too. Returns the files."""
    from logogeo.camera import PinholeCamera
    from logogeo.sim import World, make_scene, navigation_grid, plan_path, sample_episode, sample_mount, scene_seed
    from logogeo.sim.planning import time_parameterize

    cfg = cfg or DataConfig()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    geo_file, bb_file = folder / "geometry.npz", folder / "backbone.npz"
    want_geo = not geo_file.exists()
    want_bb = backbone is not None and not bb_file.exists()
    files = {"geometry": geo_file}
    if backbone is not None:
        files["backbone"] = bb_file
        files["backbone_weights"] = folder / "backbone.safetensors"
    if not want_geo and (folder / "meta.json").exists():
        have_meta = json.loads((folder / "meta.json").read_text())
        if have_meta.get("config") != json.loads(json.dumps(asdict(cfg))) or have_meta.get("format") != DATA_FORMAT:
            raise FileExistsError(f"{folder} holds planner data of another data config or format (format "
                                  f"{have_meta.get('format', 1)}, this code writes {DATA_FORMAT}); choose another "
                                  "--data folder")
    if not (want_geo or want_bb):
        return files
    t0 = time.perf_counter()
    h, g = cfg.head, cfg.geometry
    cam = PinholeCamera.from_fov(cfg.width, cfg.height, math.radians(cfg.fovy_deg))
    rays = cam.rays
    bb_model = None
    if want_bb:
        from localizers.implicit.checkpoint import load_model
        from localizers.implicit.preprocess import ray_grid, resize_rgbd
        from planners.logoplanner import backbone_features, move_planar

        shutil.copyfile(backbone, files["backbone_weights"])
        bb_model, bb_meta = load_model(files["backbone_weights"])
        bcfg = bb_model.config
        bb_rays = torch.from_numpy(ray_grid(cam.resized(bcfg.width, bcfg.height)))
        bb_odo = bool(bb_meta.get("heads", {}).get("odometry", True))
        if not 1 <= bcfg.window <= len(BACKBONE_OFFSETS):
            raise ValueError(f"backbone window {bcfg.window}: the planner data renders windows of 1 to "
                             f"{len(BACKBONE_OFFSETS)} frames")
        bb_offsets = BACKBONE_OFFSETS[len(BACKBONE_OFFSETS) - bcfg.window:]  # the last `window` frames
    mem = tuple(cfg.memory)
    offsets = sorted(set(g.bev_offsets) | {m + o for m in (mem if want_bb else (0,)) for o in BACKBONE_OFFSETS})
    K = h.horizon
    keys = ["bev", "poses", "goal", "actions", "cands", "labels", "split", "scene", "family"]
    D: dict[str, list[Any]] = {k: [] for k in keys}
    B: dict[str, list[Any]] = {k: [] for k in ("pose_features", "point_features", "patch_points")}
    jobs = [(0, i) for i in range(cfg.scenes)] + [(1, i) for i in range(cfg.val_scenes)]
    scenes_meta: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="render planner samples", unit="scene")
    for split, i in jobs:
        run_seed = cfg.seed + split
        family = ("home", "commercial")[i % 2]
        rng = np.random.default_rng(np.random.SeedSequence([run_seed, i, 11]))
        profile = scene_profile(cfg, split, i)
        try:
            scene = make_scene(family, scene_seed(run_seed, i))
        except Exception:  # pragma: no cover - a failed layout: skip the scene
            continue
        seeds = np.random.SeedSequence([run_seed, i, 13]).generate_state(2)
        world = World(scene, camera=cam, sensor=profile, seed=int(seeds[0]))  # the expert path, in time order
        side = World(scene, camera=cam, sensor=profile, seed=int(seeds[1]))  # the off-path windows
        nav = navigation_grid(scene)
        n_before = len(D["split"])
        raw = scene.grid(0.05, (0.02, 1.4))
        windows: list[tuple[np.ndarray, np.ndarray]] = []
        D_rel: list[np.ndarray] = []
        for _ in range(cfg.episodes):
            mount = sample_mount(rng)
            world.set_mount(mount)
            side.set_mount(mount)
            try:
                ep = sample_episode(nav, rng)
            except Exception:
                continue
            T_base_cam = np.asarray(mount.matrix_base_cam)
            P = ep.poses
            n = len(P)
            cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
            rendered = [-1]  # the last expert frame rendered (they are rendered in order, each once)

            def expert_frame(j: int) -> tuple[np.ndarray, np.ndarray]:
                while rendered[0] < j:
                    k = rendered[0] = rendered[0] + 1
                    if k == 0:
                        world.reset(P[0])
                    else:
                        world.set_pose(P[k])
                    cache[k] = world.render()
                return cache[j]

            def offset_frames(js: list[int], delta: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
                """The frames ``P[j] o delta`` of ``js``, each rendered right after the frame before it."""
                got: dict[int, tuple[np.ndarray, np.ndarray]] = {}
                last = None
                for j in sorted(set(js)):
                    if last != j - 1:
                        side.reset(xytheta_compose(P[max(j - 1, 0)], delta))
                        if j > 0:
                            side.render()  # the previous frame: the motion effects of frame j need it
                    side.set_pose(xytheta_compose(P[j], delta))
                    got[j] = side.render()
                    last = j
                return got

            for t in range(0, n - 1, cfg.sample_every):
                idx = [max(t - o, 0) for o in offsets]
                delta = np.zeros(3)
                target = None
                if rng.random() < cfg.perturb:
                    d = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(-0.6, 0.6)])
                    wp = xytheta_compose(P[idx], d)
                    if nav.is_free(wp[:, :2]).all():
                        pp = plan_path(nav, wp[offsets.index(0), :2], ep.goal)
                        if pp is not None and len(pp.xy) >= 2:
                            tp = time_parameterize(pp.xy, heading0=float(wp[offsets.index(0), 2]))
                            target = tp.poses
                            delta = d
                if target is None:
                    target = P[t:]
                cur = xytheta_compose(P[t], delta)
                frames: dict[int, tuple[np.ndarray, np.ndarray]] = {}
                if delta.any():
                    off = offset_frames(idx, delta)
                    for o, j in zip(offsets, idx):
                        frames[o] = off[j]
                else:
                    for o, j in zip(offsets, idx):
                        frames[o] = expert_frame(j)
                    for k in [k for k in cache if k < t - max(offsets)]:  # no later window reaches them
                        del cache[k]
                # geometry tokens and state tokens
                pose_of = lambda o: xytheta_compose(P[max(t - o, 0)], delta)  # noqa: E731
                pts = [frame_points(frames[o][1], rays, T_base_cam, g) for o in g.bev_offsets]
                rel = relative_poses(cur, np.stack([pose_of(o) for o in g.bev_offsets]))
                D["bev"].append(bev_grid(pts, rel, g).astype(np.float16))
                state = relative_poses(cur, np.stack([pose_of(o) for o in g.pose_offsets]))
                D["poses"].append(pose_token_features(state))
                D["goal"].append(relative_poses(cur, np.array([ep.goal[0], ep.goal[1], 0.0]))[:2].astype(np.float32))
                # target: the next K tokens (stride frames each), held at the end
                sel = np.minimum(np.arange(K + 1) * h.stride, len(target) - 1)
                fut = relative_poses(cur, target[sel])
                fut[0] = 0.0
                acts = poses_to_actions(fut)
                negs = rotated_negatives(acts, rng, cfg.negatives)
                cands = np.concatenate([acts[None], negs])  # (M+1, K, 3)
                wps = actions_to_poses(cands)  # (M+1, K+1, 3) current frame
                mid = 0.5 * (wps[:, 1:, :2] + wps[:, :-1, :2])
                xy = np.concatenate([wps[:, 1:, :2], mid], 1)
                clear = raw.clearance_at(xytheta_act(cur, xy)).min(axis=1)
                D["cands"].append(cands.astype(np.float32))
                D["labels"].append(clearance_label(clear).astype(np.float32))
                D["actions"].append(acts.astype(np.float32))
                D["split"].append(split)
                D["scene"].append(i)
                D["family"].append(i % 2)
                if want_bb:  # the windows ending mem[k] frames back, and where their chassis is now
                    for m in mem:
                        ims = [resize_rgbd(frames[m + o][0], frames[m + o][1], bcfg.width, bcfg.height)
                               for o in bb_offsets]
                        windows.append((np.stack([q[0] for q in ims]), np.stack([q[1] for q in ims])))
                    D_rel.append(relative_poses(cur, np.stack([pose_of(m) for m in mem])))
        if want_bb and windows:
            M = len(mem)
            with torch.inference_mode():
                feats: dict[str, list[np.ndarray]] = {k: [] for k in B}
                for s in range(0, len(windows), 32):
                    chunk = windows[s:s + 32]
                    r = torch.from_numpy(np.stack([c[0] for c in chunk])).float().div_(255.0)
                    d = torch.from_numpy(np.stack([c[1] for c in chunk]))
                    f = backbone_features(bb_model, r, d, bb_rays, bb_odo)
                    for k in B:
                        feats[k].append(f[k].numpy())
            f = {k: np.concatenate(v) for k, v in feats.items()}
            n_s = len(windows) // M
            rel = np.stack(D_rel[-n_s:])  # (S, M, 3)
            B["pose_features"].append(f["pose_features"].reshape(n_s, M, *f["pose_features"].shape[1:])[:, 0]
                                      .astype(np.float16))
            B["point_features"].append(f["point_features"].reshape(n_s, M, *f["point_features"].shape[1:])
                                       .astype(np.float16))
            B["patch_points"].append(move_planar(f["patch_points"].reshape(n_s, M, -1, 3), rel).astype(np.float16))
        world.close()
        side.close()
        scenes_meta.append({"split": split, "index": i, "family": family, "samples": len(D["split"]) - n_before,
                            "sensor": profile.to_dict()})
        if bar is not None:
            bar.update(1)
            bar.set_postfix(samples=len(D["split"]))
    if bar is not None:
        bar.close()
    arrays = {k: np.stack(v) if k not in ("split", "scene", "family") else np.asarray(v) for k, v in D.items()}
    meta = {"config": asdict(cfg), "format": DATA_FORMAT, "samples": int(len(arrays["split"])),
            "seconds": time.perf_counter() - t0, "val_samples": int((arrays["split"] == 1).sum()),
            "sensor": cfg.sensor_rule(), "scenes": scenes_meta}
    if want_geo:
        tmp = folder / "geometry.tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, geo_file)
        (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    if want_bb:
        bb = {k: np.concatenate(v) for k, v in B.items()}
        tmp = folder / "backbone.tmp.npz"
        np.savez(tmp, **bb, split=arrays["split"])
        os.replace(tmp, bb_file)
        (folder / "backbone.json").write_text(json.dumps({**meta, "backbone": str(backbone),
                                                          "backbone_sha": file_hash(files["backbone_weights"])}))
    return files
