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
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logogeo.lie.matrix import xytheta_act, xytheta_compose
from logogeo.scene_parts import SceneParts, group_lengths
from planners._learned import (
    actions_to_poses,
    clearance_label,
    pose_token_features,
    poses_to_actions,
    rotated_negatives,
)
from planners.diffusion import bev_grid, frame_points, relative_poses
from planners.train_backbone import FEATURES, Backbone, EpisodeChain, load_backbone, odometry_error
from planners.train_config import BACKBONE_OFFSETS, DATA_FORMAT, DataConfig

__all__ = ["build_data", "file_hash", "scene_profile", "data_digest", "candidate_labels",
           "expert_candidates", "save_npz", "scene_family", "true_occupancy"]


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


def data_digest(files: dict[str, Path], extra: list[Path] | None = None) -> str:
    """A cheap fingerprint of planner data: SHA-1 of ``meta.json`` (and ``backbone.json``) without the timing,
    the name, shape and dtype of every cached array, and the split/scene arrays' bytes; with ``extra`` (DAgger
    rounds, :mod:`eval.dagger`) each round's ``summary.json`` (checkpoint digest, counts) and array headers."""
    h = hashlib.sha1()
    for folder in extra or []:
        folder = Path(folder)
        h.update((folder / "summary.json").read_bytes() if (folder / "summary.json").exists() else b"")
        for name in ("geometry.npz", "backbone.npz"):
            h.update(repr(_npz_arrays(folder / name)).encode())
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
               progress: bool = True, shard: tuple[int, int] | None = None) -> dict[str, Path]:
    """Render the samples into ``folder`` (skipped when present). With ``backbone`` (a path to an
    implicit checkpoint) the backbone features are computed too. Returns the files.

    The samples do not depend on whether a backbone is given (the frames rendered and the random draws are
    the same), so ``geometry.npz`` is one file for both planners. ``shard = (k, n)`` renders only the scenes
    ``k, k + n, ...`` (of the training, then the validation scenes) into the folder's per-scene parts and
    writes no arrays: ``n`` processes with ``k = 0 .. n - 1`` share a build, and a last call without
    ``shard`` reads their parts and writes the arrays."""
    from logogeo.camera import PinholeCamera

    cfg = cfg or DataConfig()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = _data_files(folder, backbone)
    want_geo = not files["geometry"].exists()
    want_bb = backbone is not None and not files["backbone"].exists()
    if not want_geo and (folder / "meta.json").exists():
        _check_meta(folder, cfg)
    if not (want_geo or want_bb):
        return files
    t0 = time.perf_counter()
    cam = PinholeCamera.from_fov(cfg.width, cfg.height, math.radians(cfg.fovy_deg))
    bb = load_backbone(backbone, files["backbone_weights"], cam) if want_bb else None
    mem = tuple(cfg.memory)
    offsets = sorted(set(cfg.geometry.bev_offsets) | {m + o for m in mem for o in BACKBONE_OFFSETS})
    run = _Run(cfg, cam.rays, offsets, mem, bb)
    parts = SceneParts(folder / "parts", {"config": asdict(cfg), "format": DATA_FORMAT, "backbone":
                                      None if bb is None else file_hash(files["backbone_weights"])})
    scenes_meta = _render_scenes(run, cam, progress, parts, shard)
    if shard is not None:
        return files
    arrays = {k: np.stack(v) if k not in ("split", "scene", "family") else np.asarray(v) for k, v in run.D.items()}
    meta = {"config": asdict(cfg), "format": DATA_FORMAT, "samples": int(len(arrays["split"])),
            "seconds": time.perf_counter() - t0, "val_samples": int((arrays["split"] == 1).sum()),
            "sensor": cfg.sensor_rule(), "scenes": scenes_meta}
    if want_geo:
        save_npz(folder, "geometry", arrays)
        (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    if want_bb:
        feats = {k: np.stack(v) for k, v in run.B.items()}
        save_npz(folder, "backbone", {**feats, "split": arrays["split"]})
        train = arrays["split"] == 0
        err = odometry_error(feats["goal_own"][train], arrays["goal"][train], feats["travelled"][train])
        (folder / "backbone.json").write_text(json.dumps({**meta, "backbone": str(backbone), "odometry_error": err,
                                                          "backbone_sha": file_hash(files["backbone_weights"])}))
    parts.clear()
    return files


def _data_files(folder: Path, backbone: str | None) -> dict[str, Path]:
    """The files of a data folder: the geometry, and with a backbone its features and its weights' copy."""
    files = {"geometry": folder / "geometry.npz"}
    if backbone is not None:
        files["backbone"] = folder / "backbone.npz"
        files["backbone_weights"] = folder / "backbone.safetensors"
    return files


def _check_meta(folder: Path, cfg: DataConfig) -> None:
    """FileExistsError when the folder's data is of another data config or format."""
    have_meta = json.loads((folder / "meta.json").read_text())
    if have_meta.get("config") != json.loads(json.dumps(asdict(cfg))) or have_meta.get("format") != DATA_FORMAT:
        raise FileExistsError(f"{folder} holds planner data of another data config or format (format "
                              f"{have_meta.get('format', 1)}, this code writes {DATA_FORMAT}); choose another "
                              "--data folder")


def scene_family(index: int) -> str:
    """The family of training or validation scene ``index``: the families alternate, home first."""
    return ("home", "commercial")[int(index) % 2]


def true_occupancy(scene: Any) -> Any:
    """The scene's true occupancy (5 cm cells, obstacles 0.02-1.4 m high): the critic's labels come from its
    clearance."""
    return scene.grid(0.05, (0.02, 1.4))


def save_npz(folder: Path, name: str, arrays: dict[str, np.ndarray]) -> None:
    """``folder/<name>.npz``, written to a temporary file and renamed."""
    tmp = folder / f"{name}.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, folder / f"{name}.npz")


@dataclass
class _Run:
    """What every scene of a build shares: the config, the camera's rays, the frame offsets a sample reads
    (back from its frame), the memory of the backbone windows, the backbone (None without one), and the
    samples so far: ``D`` the geometry, ``B`` the backbone features."""

    cfg: DataConfig
    rays: np.ndarray
    offsets: list[int]
    mem: tuple[int, ...]
    bb: Backbone | None
    D: dict[str, list[Any]] = field(default_factory=lambda: {k: [] for k in (
        "bev", "poses", "goal", "actions", "cands", "labels", "split", "scene", "family", "pose_world")})
    B: dict[str, list[Any]] = field(default_factory=lambda: {k: [] for k in FEATURES})


def _render_scenes(run: _Run, cam: Any, progress: bool, parts: SceneParts | None = None,
                   shard: tuple[int, int] | None = None) -> list[dict[str, Any]]:
    """Every scene of the run (the training scenes, then the validation ones; with ``shard = (k, n)`` every
    ``n``-th from the ``k``-th) under one progress bar; returns each rendered scene's record for
    ``meta.json``. With ``parts``, a scene kept by an earlier, stopped build is read back instead of
    rendered, and each newly rendered scene is kept."""
    cfg = run.cfg
    jobs = [(0, i) for i in range(cfg.scenes)] + [(1, i) for i in range(cfg.val_scenes)]
    if shard is not None:
        k, n = shard
        if not 0 <= k < n:
            raise ValueError(f"shard {k}/{n}: expected 0 <= k < n")
        jobs = jobs[k::n]
    scenes_meta: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="render planner samples", unit="scene")
    for split, i in jobs:
        stores = {"D": run.D, "B": run.B}
        found, record = (False, None) if parts is None else parts.load(split, i, stores)
        if not found:
            start = group_lengths(stores)
            record = _render_scene(run, cam, split, i)
            if parts is not None:
                parts.save(split, i, record, stores, start)
        if record is None:  # a failed layout: the scene is skipped
            continue
        scenes_meta.append(record)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(samples=len(run.D["split"]))
    if bar is not None:
        bar.close()
    return scenes_meta


@dataclass
class _Scene:
    """One scene being rendered: its split and index, the two worlds (``world`` renders the expert paths in
    time order, ``side`` the off-path windows), its navigation and raw grids and its random stream."""

    split: int
    index: int
    world: Any
    side: Any
    nav: Any
    raw: Any
    rng: np.random.Generator


def _render_scene(run: _Run, cam: Any, split: int, i: int) -> dict[str, Any] | None:
    """The samples of scene ``i`` of ``split`` (0 train, 1 validation) and their backbone features, through
    the scene's own sensor profile; returns the scene's record, or None where its layout failed."""
    from logogeo.sim import World, make_scene, navigation_grid, sample_episode, sample_mount, scene_seed

    cfg = run.cfg
    run_seed = cfg.seed + split
    family = scene_family(i)
    rng = np.random.default_rng(np.random.SeedSequence([run_seed, i, 11]))
    profile = scene_profile(cfg, split, i)
    try:
        scene = make_scene(family, scene_seed(run_seed, i))
    except Exception:  # pragma: no cover - a failed layout: skip the scene
        return None
    seeds = np.random.SeedSequence([run_seed, i, 13]).generate_state(2)
    world = World(scene, camera=cam, sensor=profile, seed=int(seeds[0]))  # the expert path, in time order
    side = World(scene, camera=cam, sensor=profile, seed=int(seeds[1]))  # the off-path windows
    nav = navigation_grid(scene)
    n_before = len(run.D["split"])
    sc = _Scene(split, i, world, side, nav, true_occupancy(scene), rng)
    for _ in range(cfg.episodes):
        mount = sample_mount(rng)
        world.set_mount(mount)
        side.set_mount(mount)
        try:
            ep = sample_episode(sc.nav, rng)
        except Exception:
            continue
        _episode_samples(run, sc, ep, np.asarray(mount.matrix_base_cam))
    world.close()
    side.close()
    return {"split": split, "index": i, "family": family, "samples": len(run.D["split"]) - n_before,
            "sensor": profile.to_dict()}


class _EpisodeFrames:
    """The frames of an episode's expert path ``P``: rendered in order, each once (:meth:`expert`; each new
    one also goes to ``on_frame(j, rgb, depth)`` where given), or shifted off the path by ``delta``
    (:meth:`offset`)."""

    def __init__(self, world: Any, side: Any, P: np.ndarray, on_frame: Any = None) -> None:
        self.world, self.side, self.P, self.on_frame = world, side, P, on_frame
        self.cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.rendered = -1  # the last expert frame rendered

    def expert(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """The frame ``P[j]``, rendering the expert frames up to it in order."""
        while self.rendered < j:
            k = self.rendered = self.rendered + 1
            if k == 0:
                self.world.reset(self.P[0])
            else:
                self.world.set_pose(self.P[k])
            self.cache[k] = self.world.render()
            if self.on_frame is not None:
                self.on_frame(k, *self.cache[k])
        return self.cache[j]

    def forget_before(self, j: int) -> None:
        """Drop the cached expert frames before ``j`` (no later window reaches them)."""
        for k in [k for k in self.cache if k < j]:
            del self.cache[k]

    def offset(self, js: list[int], delta: np.ndarray) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The frames ``P[j] o delta`` of ``js``, each rendered right after the frame before it."""
        got: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        last = None
        for j in sorted(set(js)):
            if last != j - 1:
                self.side.reset(xytheta_compose(self.P[max(j - 1, 0)], delta))
                if j > 0:
                    self.side.render()  # the previous frame: the motion effects of frame j need it
            self.side.set_pose(xytheta_compose(self.P[j], delta))
            got[j] = self.side.render()
            last = j
        return got


def _episode_samples(run: _Run, sc: _Scene, ep: Any, T_base_cam: np.ndarray) -> None:
    """A sample every ``sample_every`` frames of the episode's expert path, some of them off the path (then
    the target is a path planned back to the goal); their geometry and targets, and with a backbone its
    features along the episode and its own odometry (:class:`planners.train_backbone.EpisodeChain`)."""
    cfg, offsets, P = run.cfg, run.offsets, ep.poses
    chain = None if run.bb is None else EpisodeChain(run.bb, run.mem, P, np.asarray(ep.goal, float))
    # the same frames and draws with or without a backbone: geometry.npz does not depend on it
    frames = _EpisodeFrames(sc.world, sc.side, P, None if chain is None else chain.frame)
    ts = list(range(0, len(P) - 1, cfg.sample_every))
    for t in ts:
        idx = [max(t - o, 0) for o in offsets]
        delta, target = _perturbation(run, sc, ep, t, idx)
        cur = xytheta_compose(P[t], delta)
        if delta.any():
            off = frames.offset(idx, delta)
            window = {o: off[j] for o, j in zip(offsets, idx)}
        else:
            window = {o: frames.expert(j) for o, j in zip(offsets, idx)}
            frames.forget_before(t - max(offsets))
        pose_of = lambda o: xytheta_compose(P[max(t - o, 0)], delta)  # noqa: E731
        _add_tokens(run, window, cur, pose_of, ep.goal, T_base_cam)
        _add_candidates(run, sc, cur, target)
        run.D["split"].append(sc.split)
        run.D["scene"].append(sc.index)
        run.D["family"].append(sc.index % 2)
        run.D["pose_world"].append(cur.astype(np.float64))  # where the sample is: its candidates' clearance
        if chain is not None:
            chain.sample(t, delta, window if delta.any() else None)
    if ts:
        frames.expert(ts[-1])  # every path frame up to the last sample: the own odometry runs through them
    if chain is not None:
        chain.finish(run.B)


def _perturbation(run: _Run, sc: _Scene, ep: Any, t: int, idx: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """``(delta, target)`` of the sample at frame ``t``: with probability ``perturb`` a random shift off the
    path whose window is free and from which a path to the goal is planned (its poses the target);
    otherwise no shift and the rest of the expert path."""
    from logogeo.sim import plan_path
    from logogeo.sim.planning import time_parameterize

    rng, nav, P, offsets = sc.rng, sc.nav, ep.poses, run.offsets
    delta = np.zeros(3)
    target = None
    if rng.random() < run.cfg.perturb:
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
    return delta, target


def _add_tokens(run: _Run, window: dict[int, tuple[np.ndarray, np.ndarray]], cur: np.ndarray,
                pose_of: Any, goal: np.ndarray, T_base_cam: np.ndarray) -> None:
    """The sample's geometry tokens (the bird's-eye grid of its frames' points) and state tokens (its past
    poses and the goal), all in the current chassis frame."""
    g, D = run.cfg.geometry, run.D
    pts = [frame_points(window[o][1], run.rays, T_base_cam, g) for o in g.bev_offsets]
    rel = relative_poses(cur, np.stack([pose_of(o) for o in g.bev_offsets]))
    D["bev"].append(bev_grid(pts, rel, g).astype(np.float16))
    state = relative_poses(cur, np.stack([pose_of(o) for o in g.pose_offsets]))
    D["poses"].append(pose_token_features(state))
    D["goal"].append(relative_poses(cur, np.array([goal[0], goal[1], 0.0]))[:2].astype(np.float32))


def candidate_labels(raw: Any, cur: np.ndarray, cands: np.ndarray) -> np.ndarray:
    """The critic's labels ``(..., M)`` of candidate plans ``(..., M, K, 3)`` (actions in the chassis frame
    ``cur (..., 3)``, world x, y, yaw): :func:`planners._learned.clearance_label` of the smallest clearance
    in the true occupancy ``raw`` at their waypoints and the midpoints between them."""
    wps = actions_to_poses(cands)  # (..., M, K+1, 3) current frame
    mid = 0.5 * (wps[..., 1:, :2] + wps[..., :-1, :2])
    xy = np.concatenate([wps[..., 1:, :2], mid], -2)
    c = np.asarray(cur, np.float64)[..., None, None, :]
    return clearance_label(raw.clearance_at(xytheta_act(c, xy)).min(axis=-1))


def expert_candidates(head: Any, negatives: int, rng: np.random.Generator, raw: Any, cur: np.ndarray,
                      target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(actions (K, 3), candidates (M + 1, K, 3), labels (M + 1,))`` of a sample at the world pose ``cur``
    whose expert continues along the world poses ``target`` (10 Hz): the next ``head.horizon`` tokens
    (``head.stride`` frames each, held at the end), ``negatives`` rotated copies beside them, and each
    candidate's clearance label in the true occupancy ``raw`` (:func:`candidate_labels`)."""
    sel = np.minimum(np.arange(head.horizon + 1) * head.stride, len(target) - 1)
    fut = relative_poses(cur, target[sel])
    fut[0] = 0.0
    acts = poses_to_actions(fut)
    cands = np.concatenate([acts[None], rotated_negatives(acts, rng, negatives)])  # (M+1, K, 3)
    return acts, cands, candidate_labels(raw, cur, cands)


def _add_candidates(run: _Run, sc: _Scene, cur: np.ndarray, target: np.ndarray) -> None:
    """The sample's target, rotated negatives and labels (:func:`expert_candidates`)."""
    acts, cands, labels = expert_candidates(run.cfg.head, run.cfg.negatives, sc.rng, sc.raw, cur, target)
    run.D["cands"].append(cands.astype(np.float32))
    run.D["labels"].append(labels.astype(np.float32))
    run.D["actions"].append(acts.astype(np.float32))
