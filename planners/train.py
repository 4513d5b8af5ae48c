"""Training of the learned planners (``diffusion``, ``logoplanner``) from the world's expert episodes.

``logogeo train planner --variant diffusion|logoplanner`` (the command function :func:`train_planner`),
``python -m planners.train --variant ...`` or, data-parallel, ``torchrun --nproc_per_node 2 -m
planners.train --variant ...`` (gloo on CPU, nccl on GPU: the same script).

Data (:func:`build_data`, cached once under ``--data``)
--------------------------------------------------------
Scenes ``make_scene(family, scene_seed(seed, i))`` with run seed ``70707`` (training) and ``70708``
(validation), families alternating; both are far below the navigation benchmark's held-out seeds
(``>= 2**20``). Per scene ``episodes`` expert episodes (``logogeo.sim.sample_episode``: 4-10 m
geodesic, spline-smoothed, time-parameterised at 10 Hz), each with its own random camera mount
(``logogeo.sim.sample_mount``), 160x120 RGB-D rendered by ``logogeo.sim.World`` (no sensor noise).
Every ``sample_every``-th frame is a sample: the window of frames ``(0, 1, 2, 3, 6, 9)`` back;
the goal in the current chassis frame; the next ``T`` action tokens of the expert (``stride``
frames each; zero motion after the episode's end). With probability ``perturb`` the sample is taken
off the expert path: the window's poses are composed with a random offset (``+-0.1`` m forward,
``+-0.3`` m sideways, ``+-0.6`` rad), re-rendered, and the target is a fresh expert plan from the
offset pose (``plan_path`` + ``time_parameterize`` starting with the offset heading): the
planner sees and learns to recover from states the expert never visits. ``negatives`` rotated
and re-smoothed copies of each target are labelled, with the target itself, by their clearance
in the scene's true occupancy grid (:func:`planners._learned.clearance_label`).

- ``geometry.npz``: the diffusion planner's inputs (bird's-eye grid, pose tokens), targets, candidates,
  labels, split;
- ``backbone.npz`` + ``backbone.safetensors`` (logoplanner): the frozen backbone's pose features,
  last-frame point features and patch points of every sample's window (80x60, last 4 frames), and a
  copy of the backbone used.

Training (:func:`train`)
------------------------
AdamW, warm-up then cosine, batch 64, ``loss = diffusion MSE + critic_weight * critic BCE``; the
diffusion planner's batches are mirrored (y -> -y) half of the time. ``logoplanner`` has two stages,
as in the paper: stage 1 is the geometry backbone (the implicit localizer's training,
:mod:`localizers.implicit.train`; by default the shipped ``localizers/implicit/default.safetensors``
is stage 1; ``--no-odometry``, ``--no-goal``, ``--no-points`` or ``--stage1-minutes`` retrain it
with those auxiliary tasks switched off), stage 2 trains the query encoders, the diffusion head and
the critic with the backbone frozen (its features are computed once).
Outputs in ``--out``: ``model.safetensors`` (weights + JSON metadata), ``last.pt`` (resume state,
``torch.load(weights_only=True)``), ``metrics.jsonl``, ``curves.png``. A rerun with the same ``--out``
resumes. Batches are drawn from ``default_rng([seed, step, rank])``; the model is initialised from
``seed``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import typer

from planners._learned import (
    CHECKPOINTS,
    actions_to_poses,
    HeadConfig,
    clearance_label,
    goal_token_features,
    pose_token_features,
    poses_to_actions,
    rotated_negatives,
    save_checkpoint,
)
from planners._learned import _chain
from planners.diffusion import DiffusionModel, GeometryConfig, bev_grid, frame_points, relative_poses

__all__ = ["DataConfig", "TrainConfig", "build_data", "train", "train_planner", "TRAIN_SEED", "VARIANTS"]

TRAIN_SEED = 70_707
"""Run seed of the planners' training scenes (validation: 70708); held-out benchmark scenes use >= 2**20."""
VARIANTS = ("diffusion", "logoplanner")
BACKBONE_OFFSETS = (3, 2, 1, 0)
LOGO_MEMORY = (0, 4, 8)
"""logoplanner's geometry memory: the backbone windows ending 0, 4 and 8 frames back (1.1 s of views),
their point features and patch points moved into the current chassis frame."""


@dataclass(frozen=True)
class DataConfig:
    """What the data cache holds (see the module docstring)."""

    scenes: int = 80
    val_scenes: int = 6
    episodes: int = 3
    sample_every: int = 4
    perturb: float = 0.5
    negatives: int = 5
    width: int = 160
    height: int = 120
    fovy_deg: float = 58.0
    seed: int = TRAIN_SEED
    head: HeadConfig = field(default_factory=HeadConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    memory: tuple[int, ...] = LOGO_MEMORY

    def key(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings."""

    variant: str = "diffusion"
    minutes: float = 12.0
    steps: int = 0
    seed: int = 0
    batch: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup: int = 200
    critic_weight: float = 0.5
    threads: int = 1
    eval_every: int = 250
    checkpoint_every_s: float = 60.0
    goal_noise: float = 0.05  # logoplanner: relative goal noise (odometry drift) at training
    data: DataConfig = field(default_factory=DataConfig)


def _file_hash(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:12]


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]])


def _to_world(pose: np.ndarray, P: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack([pose[0] + c * P[..., 0] - s * P[..., 1], pose[1] + s * P[..., 0] + c * P[..., 1]], -1)


# ==================================================================================== data
def build_data(folder: str | os.PathLike[str], cfg: DataConfig = DataConfig(), backbone: str | None = None,
               progress: bool = True) -> dict[str, Path]:
    """Render the samples into ``folder`` (skipped when present). With ``backbone`` (a path to an
    implicit checkpoint) the backbone features are computed too. Returns the files."""
    from logogeo.camera import PinholeCamera
    from logogeo.sim import World, make_scene, navigation_grid, plan_path, sample_episode, sample_mount, scene_seed
    from logogeo.sim.planning import time_parameterize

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
        have = json.loads((folder / "meta.json").read_text()).get("config")
        if have != json.loads(json.dumps(asdict(cfg))):
            raise FileExistsError(f"{folder} holds planner data of another data config; choose another --data folder")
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
    mem = tuple(cfg.memory)
    offsets = sorted(set(g.bev_offsets) | {m + o for m in (mem if want_bb else (0,)) for o in BACKBONE_OFFSETS})
    K = h.horizon
    keys = ["bev", "poses", "goal", "actions", "cands", "labels", "split", "scene", "family"]
    D: dict[str, list[Any]] = {k: [] for k in keys}
    B: dict[str, list[Any]] = {k: [] for k in ("pose_features", "point_features", "patch_points")}
    jobs = [(0, i) for i in range(cfg.scenes)] + [(1, i) for i in range(cfg.val_scenes)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="render planner samples", unit="scene")
    for split, i in jobs:
        run_seed = cfg.seed + split
        family = ("home", "commercial")[i % 2]
        rng = np.random.default_rng(np.random.SeedSequence([run_seed, i, 11]))
        try:
            scene = make_scene(family, scene_seed(run_seed, i))
        except Exception:  # pragma: no cover - a failed layout: skip the scene
            continue
        world = World(scene, camera=cam)
        nav = navigation_grid(scene)
        raw = scene.grid(0.05, (0.02, 1.4))
        windows: list[tuple[np.ndarray, np.ndarray]] = []
        D_rel: list[np.ndarray] = []
        for _ in range(cfg.episodes):
            mount = sample_mount(rng)
            world.set_mount(mount)
            try:
                ep = sample_episode(nav, rng)
            except Exception:
                continue
            T_base_cam = np.asarray(mount.matrix_base_cam)
            P = ep.poses
            n = len(P)
            cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

            def render(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
                world.reset(pose)
                return world.render()

            for t in range(0, n - 1, cfg.sample_every):
                idx = [max(t - o, 0) for o in offsets]
                delta = np.zeros(3)
                target = None
                if rng.random() < cfg.perturb:
                    d = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(-0.6, 0.6)])
                    wp = np.stack([_compose(P[j], d) for j in idx])
                    if nav.is_free(wp[:, :2]).all():
                        pp = plan_path(nav, wp[offsets.index(0), :2], ep.goal)
                        if pp is not None and len(pp.xy) >= 2:
                            tp = time_parameterize(pp.xy, heading0=float(wp[offsets.index(0), 2]))
                            target = tp.poses
                            delta = d
                if target is None:
                    target = P[t:]
                cur = _compose(P[t], delta)
                frames: dict[int, tuple[np.ndarray, np.ndarray]] = {}
                for o, j in zip(offsets, idx):
                    if not delta.any():
                        if j not in cache:
                            cache[j] = render(P[j])
                        frames[o] = cache[j]
                    else:
                        frames[o] = render(_compose(P[j], delta))
                # geometry tokens and state tokens
                pose_of = lambda o: _compose(P[max(t - o, 0)], delta)  # noqa: E731
                pts = [frame_points(frames[o][1], rays, T_base_cam, g) for o in g.bev_offsets]
                rel = relative_poses(cur, np.stack([pose_of(o) for o in g.bev_offsets]))
                D["bev"].append(bev_grid(pts, rel, g).astype(np.float16))
                D["poses"].append(pose_token_features(relative_poses(cur, np.stack([pose_of(o) for o in g.pose_offsets]))))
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
                clear = raw.clearance_at(_to_world(cur, xy)).min(axis=1)
                D["cands"].append(cands.astype(np.float32))
                D["labels"].append(clearance_label(clear).astype(np.float32))
                D["actions"].append(acts.astype(np.float32))
                D["split"].append(split)
                D["scene"].append(i)
                D["family"].append(i % 2)
                if want_bb:  # the windows ending mem[k] frames back, and where their chassis is now
                    for m in mem:
                        ims = [resize_rgbd(frames[m + o][0], frames[m + o][1], bcfg.width, bcfg.height)
                               for o in BACKBONE_OFFSETS]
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
        if bar is not None:
            bar.update(1)
            bar.set_postfix(samples=len(D["split"]))
    if bar is not None:
        bar.close()
    arrays = {k: np.stack(v) if k not in ("split", "scene", "family") else np.asarray(v) for k, v in D.items()}
    meta = {"config": asdict(cfg), "samples": int(len(arrays["split"])), "seconds": time.perf_counter() - t0,
            "val_samples": int((arrays["split"] == 1).sum())}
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
                                                          "backbone_sha": _file_hash(files["backbone_weights"])}))
    return files


# ==================================================================================== batches
class _Data:
    """The cached arrays as torch tensors, split into train and validation."""

    def __init__(self, files: dict[str, Path], variant: str) -> None:
        z = np.load(files["geometry"])
        split = z["split"]
        self.arrays: dict[str, torch.Tensor] = {}
        for k in ("bev", "poses", "goal", "actions", "cands", "labels"):
            self.arrays[k] = torch.from_numpy(z[k].astype(np.float32))
        if variant == "logoplanner":
            b = np.load(files["backbone"])
            if not np.array_equal(b["split"], split):
                raise ValueError("backbone features do not match the geometry cache; delete the --data folder")
            for k in ("pose_features", "point_features", "patch_points"):  # float16 in memory, float32 per batch
                self.arrays[k] = torch.from_numpy(np.ascontiguousarray(b[k]))
        self.train_idx = np.flatnonzero(split == 0)
        self.val_idx = np.flatnonzero(split == 1)
        if len(self.val_idx) == 0:
            self.val_idx = self.train_idx[:256]

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        t = torch.from_numpy(idx)
        return {k: v[t].float() for k, v in self.arrays.items()}


def _mirror(b: dict[str, torch.Tensor], m: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mirror the samples ``m`` (bool (B,)) about the chassis x axis (y -> -y, yaw -> -yaw)."""
    b = dict(b)
    s3 = torch.tensor([1.0, -1.0, -1.0])
    f = m.float()
    b["bev"] = torch.where(m[:, None, None, None], b["bev"].flip(2), b["bev"])
    sign = 1 - 2 * f
    b["poses"] = b["poses"] * torch.stack([torch.ones_like(f), sign, torch.ones_like(f), sign], -1)[:, None]
    b["goal"] = b["goal"] * torch.stack([torch.ones_like(f), sign], -1)
    b["actions"] = torch.where(m[:, None, None], b["actions"] * s3, b["actions"])
    b["cands"] = torch.where(m[:, None, None, None], b["cands"] * s3, b["cands"])
    return b


class _Step(torch.nn.Module):
    """The training forward (a module so that DistributedDataParallel can wrap it)."""

    def __init__(self, model: torch.nn.Module, variant: str) -> None:
        super().__init__()
        self.model = model
        self.variant = variant

    def forward(self, b: dict[str, torch.Tensor], gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        m = self.model
        hc = m.head.cfg
        scale = torch.tensor(hc.action_scale)
        gf = torch.from_numpy(goal_token_features(b["goal"].numpy(), hc.goal_scale))
        if self.variant == "diffusion":
            ctx = m.context(b["bev"], b["poses"], gf)
        else:
            ctx = m.context(b["pose_features"], b["point_features"], b["patch_points"], gf)
        a = (b["actions"] / scale).clamp(-1, 1)
        c = (b["cands"] / scale).clamp(-1, 1)
        return m.head.losses(ctx, a, c, b["labels"], generator=gen)


def _make_model(variant: str, head: HeadConfig, geometry: GeometryConfig, backbone_path: Path | None,
                memory: tuple[int, ...] = LOGO_MEMORY) -> torch.nn.Module:
    if variant == "diffusion":
        return DiffusionModel(head, geometry)
    from localizers.implicit.checkpoint import load_model
    from planners.logoplanner import LoGoModel

    bb, _ = load_model(backbone_path)
    model = LoGoModel(head, bb.config, memory=memory)
    model.backbone.load_state_dict(bb.state_dict())
    for p in model.backbone.parameters():
        p.requires_grad_(False)
    model.backbone.eval()
    return model


@torch.no_grad()
def _validate(step_mod: _Step, data: _Data, rng_seed: int) -> dict[str, float]:
    m = step_mod.model
    m.eval()
    idx = data.val_idx[:512]
    b = data.batch(idx)
    g = torch.Generator().manual_seed(rng_seed)
    losses = step_mod(b, g)
    out = {f"val_{k}": float(v) for k, v in losses.items()}
    # closed-form checks: ADE/FDE of one DDIM sample per validation sample, critic ranking accuracy
    hc = m.head.cfg
    scale = torch.tensor(hc.action_scale)
    gf = torch.from_numpy(goal_token_features(b["goal"].numpy(), hc.goal_scale))
    sub = slice(0, min(128, len(idx)))
    if step_mod.variant == "diffusion":
        ctx = m.context(b["bev"][sub], b["poses"][sub], gf[sub])
    else:
        ctx = m.context(b["pose_features"][sub], b["point_features"][sub], b["patch_points"][sub], gf[sub])
    a = m.head.sample(ctx, ctx.shape[0], generator=g) * scale
    pa, pe = _chain(a)[..., :2], _chain(b["actions"][sub])[..., :2]
    err = (pa - pe).norm(dim=-1)
    out["val_ade_m"] = float(err.mean())
    out["val_fde_m"] = float(err[:, -1].mean())
    lab = b["labels"][sub]
    M = lab.shape[1]
    cands = (b["cands"][sub] / scale).clamp(-1, 1)
    logits = m.head.critic(cands.reshape(-1, *cands.shape[2:]), ctx.repeat_interleave(M, 0)).view(-1, M)
    best = logits.argmax(1)
    out["val_critic_pick_label"] = float(lab.gather(1, best[:, None]).mean())
    out["val_best_label"] = float(lab.max(1).values.mean())
    m.train()
    if step_mod.variant == "logoplanner":
        m.backbone.eval()
    return out


def _plot(history: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [h for h in history if "diffusion" in h]
    va = [h for h in history if "val_diffusion" in h]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    if tr:
        s = [h["step"] for h in tr]
        for k in ("diffusion", "critic"):
            y = np.array([h.get(k, np.nan) for h in tr])
            w = max(1, len(y) // 50)
            ys = np.convolve(y, np.ones(w) / w, mode="valid")
            ax[0].plot(s[w - 1:], ys, label=f"train {k}")
    for k in ("val_diffusion", "val_critic"):
        ax[0].plot([h["step"] for h in va], [h[k] for h in va], "o-", ms=3, label=k)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].legend(fontsize=7)
    ax[0].set_title("losses")
    ax[1].plot([h["step"] for h in va], [h["val_ade_m"] for h in va], "o-", ms=3, label="ADE")
    ax[1].plot([h["step"] for h in va], [h["val_fde_m"] for h in va], "o-", ms=3, label="FDE")
    ax[1].set_ylabel("m")
    ax[1].set_xlabel("step")
    ax[1].legend(fontsize=7)
    ax[1].set_title("held-out plan error (1 DDIM sample)")
    ax[2].plot([h["step"] for h in va], [h["val_critic_pick_label"] for h in va], "o-", ms=3, label="critic's pick")
    ax[2].plot([h["step"] for h in va], [h["val_best_label"] for h in va], "--", label="best candidate")
    ax[2].set_xlabel("step")
    ax[2].set_title("held-out clearance label of the critic's pick")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train(cfg: TrainConfig, out: str | os.PathLike[str], data_dir: str | os.PathLike[str] | None = None,
          backbone: str | os.PathLike[str] | None = None, backbone_heads: dict[str, bool] | None = None,
          progress: bool = True, resume: bool = True) -> dict[str, Any]:
    """Train one variant (stage 2 for ``logoplanner``); returns the summary (also in the checkpoint)."""
    import torch.distributed as dist

    if cfg.variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {cfg.variant!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device("cpu")
    if world_size > 1:
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    data_dir = Path(data_dir) if data_dir else Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo")) \
        / "planners" / cfg.data.key()
    bb_src = None
    if cfg.variant == "logoplanner":
        from localizers.implicit.checkpoint import DEFAULT_CHECKPOINT

        bb_src = str(backbone or DEFAULT_CHECKPOINT)
    t_data = time.perf_counter()
    if rank == 0:
        files = build_data(data_dir, cfg.data, bb_src, progress=progress)
    if world_size > 1:
        dist.barrier()
    files = build_data(data_dir, cfg.data, bb_src, progress=False)
    data_seconds = time.perf_counter() - t_data
    data = _Data(files, cfg.variant)
    torch.manual_seed(cfg.seed)
    model = _make_model(cfg.variant, cfg.data.head, cfg.data.geometry, files.get("backbone_weights"), cfg.data.memory)
    step_mod = _Step(model, cfg.variant)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    step, total, train_seconds, history = 0, cfg.steps, 0.0, []
    last_pt = out / "last.pt"
    if resume and last_pt.exists():
        st = torch.load(last_pt, map_location=device, weights_only=True)
        model.load_state_dict(st["model"])
        opt.load_state_dict(st["opt"])
        step, total, train_seconds = int(st["step"]), int(st["total"]), float(st["train_seconds"])
        history = json.loads(st["history"])
        if cfg.steps:  # an explicit step count wins (extends a finished run)
            total = cfg.steps
    ddp = step_mod
    if world_size > 1:
        from torch.nn.parallel import DistributedDataParallel

        ddp = DistributedDataParallel(step_mod)
    per_rank = max(cfg.batch // world_size, 1)

    def lr_at(s: int, n: int) -> float:
        if s < cfg.warmup:
            return cfg.lr * (s + 1) / cfg.warmup
        return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, (s - cfg.warmup) / max(n - cfg.warmup, 1))))

    def save_state() -> None:
        if rank != 0:
            return
        st = {"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "total": total,
              "train_seconds": train_seconds, "history": json.dumps(history)}
        tmp = out / "last.pt.tmp"
        torch.save(st, tmp)
        os.replace(tmp, last_pt)

    bar = None
    if progress and rank == 0:
        from tqdm.auto import tqdm

        bar = tqdm(total=total or None, initial=step, desc=f"train {cfg.variant}", unit="step")
    model.train()
    if cfg.variant == "logoplanner":
        model.backbone.eval()
    t_ckpt = time.perf_counter()
    probe: list[float] = []
    while total == 0 or step < total:
        t0 = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, step, rank])
        idx = rng.choice(data.train_idx, per_rank, replace=len(data.train_idx) < per_rank)
        b = data.batch(idx)
        if cfg.variant == "diffusion":
            b = _mirror(b, torch.from_numpy(rng.random(per_rank) < 0.5))
        else:  # the planner's own odometry drifts: noise on the goal in proportion to its distance
            d = b["goal"].norm(dim=-1, keepdim=True)
            b["goal"] = b["goal"] + torch.from_numpy(rng.normal(0, 1, (per_rank, 2)).astype(np.float32)) * d * cfg.goal_noise
        for gr in opt.param_groups:
            gr["lr"] = lr_at(step, total or 10**6)
        gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
        losses = ddp(b, gen)
        loss = losses["diffusion"] + cfg.critic_weight * losses.get("critic", 0.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        step += 1
        dt = time.perf_counter() - t0
        train_seconds += dt
        history.append({"step": step, **{k: float(v.detach()) for k, v in losses.items()}})
        if total == 0:  # fix the step count from the speed of the first steps
            probe.append(dt)
            if len(probe) == 30:
                rate = float(np.median(probe[5:]))
                total = max(int(cfg.minutes * 60.0 / (rate * 1.12)), step + 1)
                if world_size > 1:
                    tt = torch.tensor([total])
                    dist.broadcast(tt, 0)
                    total = int(tt)
                if bar is not None:
                    bar.total = total
                    bar.refresh()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(diff=f"{float(losses['diffusion']):.3f}", critic=f"{float(losses.get('critic', 0)):.3f}")
        done = total > 0 and step >= total
        if rank == 0 and (step % cfg.eval_every == 0 or done):
            v = _validate(step_mod, data, cfg.seed)
            history.append({"step": step, **v})
            with open(out / "metrics.jsonl", "a") as f:
                f.write(json.dumps({"step": step, "train_seconds": train_seconds, **v}) + "\n")
            _plot(history, out / "curves.png")
        if rank == 0 and (time.perf_counter() - t_ckpt > cfg.checkpoint_every_s or done):
            save_state()
            t_ckpt = time.perf_counter()
    if bar is not None:
        bar.close()
    val = [h for h in history if "val_diffusion" in h]
    summary = {"variant": cfg.variant, "step": step, "total_steps": total, "train_seconds": train_seconds,
               "data_seconds": data_seconds, "world_size": world_size, "data_dir": str(data_dir),
               "samples": int(len(data.train_idx)), "val_samples": int(len(data.val_idx)),
               "validation": val[-1] if val else {}}
    if rank == 0:
        meta: dict[str, Any] = {"variant": cfg.variant, "head": asdict(cfg.data.head), "train_config": asdict(cfg),
                                "summary": summary}
        if cfg.variant == "diffusion":
            meta["geometry"] = asdict(cfg.data.geometry)
        else:
            meta["backbone_config"] = asdict(model.backbone.config)
            meta["memory"] = list(cfg.data.memory)
            from localizers.implicit.checkpoint import read_metadata as backbone_metadata

            heads = backbone_metadata(files["backbone_weights"]).get("heads") or backbone_heads
            meta["backbone_heads"] = heads or {"odometry": True, "goal": True, "points": True}
            meta["backbone_sha"] = _file_hash(files["backbone_weights"])
        save_checkpoint(model, out / "model.safetensors", meta)
        _plot(history, out / "curves.png")
    if world_size > 1:
        dist.barrier()
        dist.destroy_process_group()
    return summary


# ==================================================================================== the command
def train_planner(
    variant: str = typer.Option("diffusion", help="diffusion (explicit localizer) or logoplanner (end to end)."),
    minutes: float = typer.Option(12.0, help="Training time budget (stage 2 for logoplanner), minutes; the step "
                                  "count is fixed from the speed of the first steps unless --steps is given."),
    out: Path = typer.Option(None, help="Output folder (default runs/planner_<variant>): model.safetensors, "
                             "last.pt (resume), metrics.jsonl, curves.png."),
    seed: int = typer.Option(0, help="Seed of the initialisation and of the batch order."),
    no_odometry: bool = typer.Option(False, "--no-odometry", help="logoplanner ablation: stage 1 without the "
                                     "odometry task."),
    no_goal: bool = typer.Option(False, "--no-goal", help="logoplanner ablation: stage 1 without the goal task."),
    no_points: bool = typer.Option(False, "--no-points", help="logoplanner ablation: stage 1 without the point-cloud "
                                   "tasks."),
    stage1_minutes: float = typer.Option(0.0, help="logoplanner: retrain the geometry backbone (stage 1) for this "
                                         "long (0: use --backbone, or the shipped implicit checkpoint, unless an "
                                         "ablation switch is given, then 15.5 min)."),
    backbone: Path = typer.Option(None, help="logoplanner: stage-1 backbone checkpoint (default: the shipped "
                                  "localizers/implicit/default.safetensors)."),
    steps: int = typer.Option(0, help="Fixed number of steps (0: as many as fit in --minutes)."),
    data: Path = typer.Option(None, help="Data cache folder (default $LOGOGEO_CACHE/planners/<key>; built once; "
                              "a stage-1 retrain uses <out>/data)."),
    batch: int = typer.Option(64, help="Global batch size (split across torchrun processes)."),
    lr: float = typer.Option(1e-3, help="Peak learning rate (AdamW, warm-up then cosine)."),
    critic_weight: float = typer.Option(0.5, help="Weight of the critic's loss beside the diffusion loss."),
    threads: int = typer.Option(1, help="torch CPU threads per process."),
    scenes: int = typer.Option(80, help="Training scenes (families alternate)."),
    val_scenes: int = typer.Option(6, help="Validation scenes."),
    episodes: int = typer.Option(3, help="Expert episodes per scene."),
    ship: bool = typer.Option(False, "--ship", help="Copy the result to planners/checkpoints/<variant>.safetensors."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bars."),
) -> None:
    """Train a learned planner (diffusion or logoplanner) on expert episodes of the embedded world.

    Resumable (rerun with the same --out), seeded, data-parallel with
    ``torchrun --nproc_per_node K -m planners.train --variant ...``.
    """
    if variant not in VARIANTS:
        raise typer.BadParameter(f"--variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    ablate = no_odometry or no_goal or no_points
    if variant == "diffusion" and (ablate or stage1_minutes or backbone):
        raise typer.BadParameter("--no-odometry/--no-goal/--no-points/--stage1-minutes/--backbone apply to "
                                 "--variant logoplanner (the diffusion planner has no backbone)")
    out = Path(out) if out else Path(f"runs/planner_{variant}")
    dcfg = DataConfig(scenes=scenes, val_scenes=val_scenes, episodes=episodes)
    cfg = TrainConfig(variant=variant, minutes=minutes, steps=steps, seed=seed, batch=batch, lr=lr, threads=threads,
                      critic_weight=critic_weight, data=dcfg)
    heads = {"odometry": not no_odometry, "goal": not no_goal, "points": not no_points}
    bb = backbone
    t0 = time.perf_counter()
    if variant == "logoplanner" and (stage1_minutes > 0 or ablate) and bb is None:
        from localizers.implicit.train import config_from
        from localizers.implicit.train import train as train_backbone

        s1 = stage1_minutes or 15.5
        typer.echo(f"stage 1: geometry backbone, {s1:g} min, heads {heads}")
        train_backbone(config_from(minutes=s1, seed=seed, threads=threads, no_points=no_points, no_goal=no_goal,
                                   no_odometry=no_odometry), out / "stage1", None, progress=not quiet)
        bb = out / "stage1" / "model.safetensors"
        data = data or out / "data"
    res = train(cfg, out, data, bb, heads, progress=not quiet)
    v = res["validation"]
    typer.echo(f"trained {res['step']} steps in {res['train_seconds'] / 60:.1f} min (data {res['data_seconds']:.0f} s, "
               f"total {(time.perf_counter() - t0) / 60:.1f} min): "
               + ", ".join(f"{k} {x:.4g}" for k, x in v.items() if isinstance(x, float)))
    typer.echo(f"weights: {out / 'model.safetensors'}; curves: {out / 'curves.png'}")
    if ship and int(os.environ.get("RANK", "0")) == 0:
        CHECKPOINTS.mkdir(parents=True, exist_ok=True)
        dst = CHECKPOINTS / f"{variant}.safetensors"
        shutil.copyfile(out / "model.safetensors", dst)
        typer.echo(f"shipped as {dst}")


def main() -> None:  # pragma: no cover - the torchrun / python -m entry point
    typer.run(train_planner)


if __name__ == "__main__":  # pragma: no cover
    main()
