"""Training of the implicit geometry model on windows from the embedded world (CPU or GPU, DDP).

Run it as ``logogeo train localizer`` (see ``eval/train.py``), ``python -m localizers.implicit.train``
or, data-parallel, ``torchrun --nproc_per_node 2 -m localizers.implicit.train`` (gloo on CPU,
nccl on GPU: the same script). Outputs in ``--out``:

- ``model.safetensors``: the weights (+ normalisation statistics) with the model config and the
  training summary as JSON metadata; ``last.pt``: the resume state (tensors and plain numbers,
  read with ``torch.load(weights_only=True)``); a rerun with the same ``--out`` resumes from it.
- ``metrics.jsonl``: one line per validation; ``curves.png``: loss and validation curves.

Determinism: batches are drawn from ``numpy.random.default_rng([seed, step, rank])`` and the model
is initialised from ``seed``, so a run with a fixed ``steps`` is reproducible (and a resumed run
continues the same sequence). With only ``minutes`` the step count is fixed from the speed of the
first steps (written into the checkpoint), so the schedule depends on the machine's speed.

Losses (all targets in the last frame's chassis, normalised): chassis poses (smooth L1 on the
normalised (x, y, yaw) of frames 0..N-2, the last increment weighted 2x; weight 4), camera poses
(normalised translation + rotation matrix), local points (L1 relative to depth), world points
(L1 in the ``sign(z) log(1+|z|)`` space), goal (normalised). The dense point losses and the goal
are down-weighted (``point_weight``, ``goal_weight``) so that they do not drown the pose loss;
``--no-points``, ``--no-goal`` and ``--no-odometry`` switch the auxiliary tasks off.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from localizers.implicit.checkpoint import save_weights
from localizers.implicit.data import DataConfig, WindowCache, build_cache, default_cache_dir, make_batch, planar_between
from localizers.implicit.model import ImplicitGeometryModel, ModelConfig, inverse_world_point_transform

__all__ = ["TrainConfig", "train", "losses", "evaluate", "main"]


@dataclass
class TrainConfig:
    """Options of a training run (stored in the checkpoint metadata)."""

    minutes: float = 15.5
    steps: int = 0  # 0: as many as fit in ``minutes`` (fixed from the first steps' speed); > 0: exactly these
    batch: int = 16  # global batch (split across ranks)
    lr: float = 1.5e-3
    weight_decay: float = 0.05
    warmup: int = 100
    seed: int = 0
    points: bool = True
    goal: bool = True
    odometry: bool = True
    point_weight: float = 0.1
    goal_weight: float = 0.1
    turn_weight: float = 2.0  # windows whose last step is a turn on the spot are drawn this much more often
    eval_every: int = 200
    eval_windows: int = 192
    checkpoint_every_s: float = 60.0
    threads: int = 1
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return d


# ------------------------------------------------------------------------------- losses
def _to_torch(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


def losses(model: Any, out: dict[str, torch.Tensor], b: dict[str, torch.Tensor], cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """The loss terms of a batch (see the module docstring); ``total`` is their weighted sum."""
    m = model.module if hasattr(model, "module") else model
    N = m.config.window
    L: dict[str, torch.Tensor] = {}
    # camera poses (always on: the localizer's camera pose and mount come from them)
    tn = (b["T_L_cam"][..., :3, 3] - m.cam_t_mean) / m.cam_t_std
    L["camera"] = F.smooth_l1_loss(out["cam_t_norm"], tn, beta=0.5) + \
        (out["T_L_cam"][..., :3, :3] - b["T_L_cam"][..., :3, :3]).pow(2).sum((-1, -2)).mean() * 2.0
    total = L["camera"]
    if cfg.odometry:
        cn = (b["chassis"] - m.chassis_mean) / m.chassis_std
        w = torch.ones(N - 1, device=cn.device)
        w[-1] = 2.0
        e = F.smooth_l1_loss(out["chassis_norm"][:, :-1], cn[:, :-1], beta=0.5, reduction="none")
        L["chassis"] = (e.mean((0, 2)) * w).sum() / w.sum()
        total = total + 4.0 * L["chassis"]
    if cfg.points:
        valid = b["valid"].unsqueeze(-1).to(out["local_points"].dtype)
        nv = valid.sum().clamp_min(1.0)
        z = b["depth"].unsqueeze(-1).clamp_min(0.1)
        L["local_points"] = ((out["local_points"] - b["local_points"]).abs() / z * valid).sum() / (3 * nv)
        tgt = inverse_world_point_transform(b["world_points"])
        L["world_points"] = ((out["world_points_raw"] - tgt).abs() * valid).sum() / (3 * nv)
        total = total + cfg.point_weight * (L["local_points"] + L["world_points"])
    if cfg.goal:
        gs = m.config.goal_scale
        L["goal"] = F.smooth_l1_loss(out["goal_norm"], b["goal"] / gs, beta=0.1)
        total = total + cfg.goal_weight * L["goal"]
    L["total"] = total
    return L


def _forward(model: Any, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return model(b["rgb"], b["depth"], b["rays"], b["goal_in"])


def chassis_from_camera(T_L_cam: torch.Tensor) -> torch.Tensor:
    """Planar chassis poses ``(..., N, 3)`` from camera poses in ``L`` with the mount taken from the last frame.

    ``T_L_base_i = T_L_cam_i @ inverse(T_L_cam_last)`` (the last frame's camera pose in its own
    chassis is the mount), then x, y and yaw: the odometry when the chassis head is not trained.
    """
    M = T_L_cam[..., -1:, :, :]
    T = T_L_cam @ torch.linalg.inv(M)
    return torch.stack([T[..., 0, 3], T[..., 1, 3], torch.atan2(T[..., 1, 0], T[..., 0, 0])], dim=-1)


@torch.no_grad()
def evaluate(model: Any, cache: WindowCache, starts: np.ndarray, cfg: TrainConfig, device: torch.device,
             batch: int = 32) -> dict[str, float]:
    """Validation figures on held-out windows.

    ``inc_trans_mm`` / ``inc_yaw_deg``: mean error of the chained increment (frame N-2 in the last
    chassis frame); ``inc_scale_pct``: mean |error| over mean |motion| of that increment;
    ``window_trans_mm``: mean chassis error over the window; ``mount_height_cm`` /
    ``mount_pitch_deg``: the mount read off the last frame's camera pose; ``world_points_median_m``:
    median world-point error over valid pixels; ``goal_m``: goal error.
    """
    m = model.module if hasattr(model, "module") else model
    was = m.training
    m.eval()
    acc: dict[str, list[np.ndarray]] = {k: [] for k in ("inc_t", "inc_r", "inc_norm", "win_t", "mh", "mp", "wp",
                                                         "goal", "loss")}
    for i in range(0, len(starts), batch):
        nb = make_batch(cache, starts[i:i + batch], rng=None)
        b = _to_torch(nb, device)
        out = _forward(m, b)
        acc["loss"].append(np.array([float(losses(m, out, b, cfg)["total"])]))
        ch = out["chassis"] if cfg.odometry else chassis_from_camera(out["T_L_cam"])
        e = (ch - b["chassis"]).cpu().numpy()
        acc["inc_t"].append(np.linalg.norm(e[:, -2, :2], axis=-1))
        acc["inc_r"].append(np.abs(np.degrees(e[:, -2, 2])))
        acc["inc_norm"].append(np.linalg.norm(nb["chassis"][:, -2, :2], axis=-1))
        acc["win_t"].append(np.linalg.norm(e[:, :-1, :2], axis=-1).mean(1))
        Tl = out["T_L_cam"][:, -1].cpu().numpy()
        acc["mh"].append(np.abs(Tl[:, 2, 3] - nb["mount"][:, 0]))
        pitch = np.arcsin(np.clip(-Tl[:, 2, 2], -1, 1))  # z_c = (cos p, 0, -sin p)
        acc["mp"].append(np.abs(np.degrees(pitch - nb["mount"][:, 1])))
        v = nb["valid"]
        err = np.linalg.norm(out["world_points"].cpu().numpy() - nb["world_points"], axis=-1)
        acc["wp"].append(err[v])
        acc["goal"].append(np.linalg.norm(out["goal"].cpu().numpy() - nb["goal"], axis=-1))
    cat = {k: np.concatenate(v) for k, v in acc.items()}
    m.train(was)
    return {
        "val_loss": float(cat["loss"].mean()),
        "inc_trans_mm": 1000 * float(cat["inc_t"].mean()),
        "inc_yaw_deg": float(cat["inc_r"].mean()),
        "inc_scale_pct": 100 * float(cat["inc_t"].mean() / max(cat["inc_norm"].mean(), 1e-9)),
        "window_trans_mm": 1000 * float(cat["win_t"].mean()),
        "mount_height_cm": 100 * float(cat["mh"].mean()),
        "mount_pitch_deg": float(cat["mp"].mean()),
        "world_points_median_m": float(np.median(cat["wp"])),
        "goal_m": float(cat["goal"].mean()),
    }


# ------------------------------------------------------------------------------- schedule
def _lr(step: int, total: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = min(1.0, (step - cfg.warmup) / max(1, total - cfg.warmup))
    return cfg.lr * (0.03 + 0.97 * 0.5 * (1 + math.cos(math.pi * t)))


def _plot(history: list[dict[str, Any]], vals: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
    steps = np.array([h["step"] for h in history])
    for k in ("total", "chassis", "camera", "local_points", "world_points", "goal"):
        y = np.array([h.get(k, np.nan) for h in history], float)
        if np.isfinite(y).any():
            w = max(1, len(y) // 50)
            ys = np.convolve(np.nan_to_num(y), np.ones(w) / w, mode="valid")
            ax[0].plot(steps[w - 1:], ys, label=k)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].set_title("training losses (smoothed)")
    ax[0].legend(fontsize=7)
    if vals:
        vs = [v["step"] for v in vals]
        for k in ("inc_trans_mm", "window_trans_mm", "mount_height_cm"):
            ax[1].plot(vs, [v[k] for v in vals], marker=".", label=k)
        ax[1].set_title("validation (held-out scenes)")
        ax[1].legend(fontsize=7)
        ax[1].set_xlabel("step")
        for k in ("inc_yaw_deg", "mount_pitch_deg", "world_points_median_m", "inc_scale_pct"):
            ax[2].plot(vs, [v[k] for v in vals], marker=".", label=k)
        ax[2].set_yscale("log")
        ax[2].legend(fontsize=7)
        ax[2].set_xlabel("step")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)


def _params_digest(model: Any) -> str:
    import hashlib

    m = model.module if hasattr(model, "module") else model
    h = hashlib.sha1()
    for k, v in sorted(m.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def window_weights(cache: WindowCache, starts: np.ndarray, turn_weight: float) -> np.ndarray | None:
    """Drawing probabilities of the training windows: those whose last step is a turn on the spot
    (under 1 cm of travel, over 1 degree of yaw) weigh ``turn_weight``, the others 1 (None: uniform).

    Turns on the spot are a few percent of the frames of expert paths but where a learned odometry
    creeps forward; drawing them more often is cheaper than rendering more of them.
    """
    if turn_weight == 1.0:
        return None
    N = cache.window
    inc = planar_between(cache.pose[starts + N - 2], cache.pose[starts + N - 1])
    spot = (np.hypot(inc[:, 0], inc[:, 1]) < 0.01) & (np.abs(inc[:, 2]) > math.radians(1.0))
    w = np.where(spot, float(turn_weight), 1.0)
    return w / w.sum()


# ------------------------------------------------------------------------------- the loop
def train(cfg: TrainConfig, out: str | os.PathLike[str], data_dir: str | os.PathLike[str] | None = None,
          progress: bool = True, resume: bool = True) -> dict[str, Any]:
    """Train (or resume) a model into ``out``; returns the final validation figures and paths.

    Multi-process when started by ``torchrun`` (``WORLD_SIZE`` > 1): gloo on CPU, nccl on GPU.
    """
    import torch.distributed as dist

    out = Path(out)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device("cpu")
    if torch.cuda.is_available() and os.environ.get("LOGOGEO_CPU", "") != "1":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if cfg.threads > 0 and device.type == "cpu":
        torch.set_num_threads(cfg.threads)
    t_start = time.perf_counter()
    data_dir = Path(data_dir) if data_dir else default_cache_dir() / cfg.data.key()
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        build_cache(data_dir, cfg.data, progress=progress)
    if world > 1:
        dist.barrier()
    data_seconds = time.perf_counter() - t_start
    cache = WindowCache(data_dir, cfg.model.window)
    train_starts, val_all = cache.windows(0), cache.windows(1)
    if len(train_starts) == 0:
        raise RuntimeError(f"the cache at {data_dir} has no training windows")
    val_starts = val_all[np.linspace(0, len(val_all) - 1, min(cfg.eval_windows, len(val_all))).astype(int)] \
        if len(val_all) else train_starts[:cfg.eval_windows]

    draw_p = window_weights(cache, train_starts, cfg.turn_weight)
    torch.manual_seed(cfg.seed)
    model = ImplicitGeometryModel(cfg.model)
    stats = cache.statistics(seed=cfg.seed)
    with torch.no_grad():
        for k, v in stats.items():
            getattr(model, k).copy_(torch.as_tensor(v, dtype=torch.float32))
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.98))
    step, total = 0, int(cfg.steps)
    history: list[dict[str, Any]] = []
    vals: list[dict[str, Any]] = []
    elapsed_before = 0.0
    last_pt = out / "last.pt"
    if resume and last_pt.exists():
        st = torch.load(last_pt, map_location=device, weights_only=True)
        model.load_state_dict(st["model"])
        opt.load_state_dict(st["optimizer"])
        step, total = int(st["step"]), int(st["total_steps"])
        history, vals = list(st["history"]), list(st["vals"])
        elapsed_before = float(st.get("train_seconds", 0.0))
    ddp = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        # goal_features (and the heads an ablation switches off) take no part in the loss
        ddp = DistributedDataParallel(model, find_unused_parameters=True)
    per_rank = max(1, cfg.batch // world)
    budget = cfg.minutes * 60.0
    t0 = time.perf_counter()
    t_ckpt = t0
    bar = None
    if progress and rank == 0:
        from tqdm.auto import tqdm

        bar = tqdm(total=total or None, initial=step, desc="train implicit", unit="step", dynamic_ncols=True)

    def save(final: bool = False) -> None:
        if rank != 0:
            return
        train_seconds = elapsed_before + (time.perf_counter() - t0)
        state = {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": step, "total_steps": total,
                 "history": history, "vals": vals, "train_seconds": train_seconds}
        tmp = last_pt.with_name("last.pt.tmp")
        torch.save(state, tmp)
        os.replace(tmp, last_pt)
        extra = {"train_config": cfg.to_dict(), "step": step, "total_steps": total, "world_size": world,
                 "train_seconds": round(train_seconds, 1), "data_seconds": round(data_seconds, 1),
                 "data_frames": int(cache.meta["frames"]), "validation": vals[-1] if vals else {},
                 "heads": {"points": cfg.points, "goal": cfg.goal, "odometry": cfg.odometry},
                 "camera": cache.meta["camera"]}
        save_weights(model, out / "model.safetensors", extra)
        _plot(history, vals, out / "curves.png")

    ddp.train()
    timed: list[float] = []
    stop = False
    while not stop:
        if total and step >= total:
            break
        ts = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, step, rank])
        pick = train_starts[rng.integers(len(train_starts), size=per_rank) if draw_p is None
                            else rng.choice(len(train_starts), size=per_rank, p=draw_p)]
        b = _to_torch(make_batch(cache, pick, rng), device)
        for g in opt.param_groups:
            g["lr"] = _lr(step, total or 10**9, cfg)
        outp = _forward(ddp, b)
        L = losses(ddp, outp, b, cfg)
        opt.zero_grad(set_to_none=True)
        L["total"].backward()
        gn = torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        step += 1
        rec = {"step": step, **{k: float(v.detach()) for k, v in L.items()}, "grad_norm": float(gn), "lr": opt.param_groups[0]["lr"]}
        history.append(rec)
        timed.append(time.perf_counter() - ts)
        if not total:  # fix the step count from the speed of steps 3..12
            if len(timed) == 12:
                per = float(np.median(timed[2:]))
                left = budget - (time.perf_counter() - t0)
                total = step + max(1, int(left / (per * 1.06)))
                if world > 1:  # every rank must agree on the schedule
                    tt = torch.tensor([total], dtype=torch.long)
                    dist.broadcast(tt, 0)
                    total = int(tt)
                if bar is not None:
                    bar.total = total
                    bar.refresh()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{rec['total']:.3f}", refresh=False)
        done = bool(total) and step >= total
        over = not cfg.steps and (time.perf_counter() - t0) > budget  # a fixed --steps run is not cut short
        if world > 1:  # stop together
            flag = torch.tensor([1 if over else 0])
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
            over = bool(flag.item())
        if step % cfg.eval_every == 0 or done or over:
            if rank == 0:
                v = {"step": step, "seconds": round(elapsed_before + time.perf_counter() - t0, 1),
                     **evaluate(model, cache, val_starts, cfg, device)}
                vals.append(v)
                with open(out / "metrics.jsonl", "a") as f:
                    f.write(json.dumps(v) + "\n")
                if bar is not None:
                    bar.write(" ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in v.items()))
        if rank == 0 and (time.perf_counter() - t_ckpt > cfg.checkpoint_every_s or done or over):
            save()
            t_ckpt = time.perf_counter()
        if done or over:
            stop = True
    if bar is not None:
        bar.close()
    if rank == 0:
        save(final=True)
    digest = _params_digest(model)
    result = {"step": step, "total_steps": total, "rank": rank, "world_size": world, "digest": digest,
              "validation": vals[-1] if vals else {}, "out": str(out), "data": str(data_dir),
              "data_seconds": data_seconds, "train_seconds": elapsed_before + time.perf_counter() - t0}
    (out / f"rank{rank}.json").write_text(json.dumps(result, indent=1)) if out.exists() else None
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return result


# ------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m localizers.implicit.train", description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=15.5)
    p.add_argument("--steps", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/implicit"))
    p.add_argument("--data", type=Path, default=None, help="cache folder (default: ~/.cache/logogeo/implicit/<key>)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=1.5e-3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--scenes", type=int, default=DataConfig.scenes)
    p.add_argument("--val-scenes", type=int, default=DataConfig.val_scenes)
    p.add_argument("--episodes", type=int, default=DataConfig.episodes)
    p.add_argument("--max-frames", type=int, default=DataConfig.max_frames)
    p.add_argument("--loop-episodes", type=int, default=DataConfig.loop_episodes)
    p.add_argument("--loop-max-frames", type=int, default=DataConfig.loop_max_frames)
    p.add_argument("--mount-margin", type=float, default=DataConfig.mount_margin)
    p.add_argument("--dim", type=int, default=ModelConfig.dim)
    p.add_argument("--pairs", type=int, default=ModelConfig.pairs)
    p.add_argument("--eval-every", type=int, default=200)
    p.add_argument("--turn-weight", type=float, default=TrainConfig.turn_weight,
                   help="draw windows that end in a turn on the spot this much more often (1: uniform)")
    p.add_argument("--no-points", action="store_true")
    p.add_argument("--no-goal", action="store_true")
    p.add_argument("--no-odometry", action="store_true")
    p.add_argument("--no-resume", action="store_true")
    p.add_argument("--quiet", action="store_true")
    return p


def config_from(minutes: float = 15.5, steps: int = 0, seed: int = 0, batch: int = 16, lr: float = 1.5e-3,
                threads: int = 1, scenes: int = DataConfig.scenes, val_scenes: int = DataConfig.val_scenes,
                episodes: int = DataConfig.episodes, max_frames: int = DataConfig.max_frames,
                dim: int = ModelConfig.dim, pairs: int = ModelConfig.pairs, eval_every: int = 200,
                no_points: bool = False, no_goal: bool = False, no_odometry: bool = False,
                loop_episodes: int = DataConfig.loop_episodes, loop_max_frames: int = DataConfig.loop_max_frames,
                mount_margin: float = DataConfig.mount_margin, turn_weight: float = TrainConfig.turn_weight) -> TrainConfig:
    """A :class:`TrainConfig` from flat command-line options."""
    heads = 4 if dim % 16 == 0 else 2
    return TrainConfig(minutes=minutes, steps=steps, seed=seed, batch=batch, lr=lr, threads=threads, turn_weight=turn_weight,
                       eval_every=eval_every, points=not no_points, goal=not no_goal, odometry=not no_odometry,
                       model=ModelConfig(dim=dim, pairs=pairs, heads=heads),
                       data=DataConfig(scenes=scenes, val_scenes=val_scenes, episodes=episodes, max_frames=max_frames,
                                       loop_episodes=loop_episodes, loop_max_frames=loop_max_frames,
                                       mount_margin=mount_margin))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    a = _parser().parse_args(argv)
    cfg = config_from(a.minutes, a.steps, a.seed, a.batch, a.lr, a.threads, a.scenes, a.val_scenes, a.episodes,
                      a.max_frames, a.dim, a.pairs, a.eval_every, a.no_points, a.no_goal, a.no_odometry,
                      a.loop_episodes, a.loop_max_frames, a.mount_margin, a.turn_weight)
    return train(cfg, a.out, a.data, progress=not a.quiet, resume=not a.no_resume)


if __name__ == "__main__":  # pragma: no cover
    main()
