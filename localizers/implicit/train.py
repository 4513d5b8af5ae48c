"""Training of the implicit geometry model on windows from the embedded world (CPU or GPU, DDP).

Run it as ``logogeo train localizer`` (see ``eval/train.py``), ``python -m localizers.implicit.train``
or, data-parallel, ``torchrun --nproc_per_node 2 -m localizers.implicit.train`` (``--device
auto|cpu|cuda``; gloo for CPU tensors, nccl for CUDA ones: the same script). The options are the
fields of :class:`~localizers.implicit.train_config.TrainConfig` and ``RunOptions``; the loop is
:func:`logogeo.training.fit`. Outputs in ``--out``:

- ``model.safetensors``: the weights (+ normalisation statistics) with the model config and the
  training summary as JSON metadata (with the git commit, the data's sensor rule and the data
  digest); ``last.pt``: the resume state (tensors and plain numbers, read with
  ``torch.load(weights_only=True)``); a rerun with the same ``--out`` resumes from it, on this or
  another machine (copy ``--out``, and the cache or let it be rendered again: the data digest and
  the config are checked).
- ``metrics.jsonl``: one line per validation; ``curves.png``: loss and validation curves.

A run is ``--steps`` steps (default 17000, about 2 CPU-hours at batch 16), and its learning-rate
schedule spans all of them; ``--minutes`` never stops it (it only estimates: with ``--steps 0`` the
run is the step count estimated to fit, fixed before the first step and recorded). ``--stop-at N``
ends a process at step N with ``last.pt`` written, so one run can span several sessions.

Determinism: batches are drawn from ``numpy.random.default_rng([seed, step, rank])`` and the model
is initialised from ``seed``, so a run is reproducible, and a resumed (or stopped and resumed) run
continues the same sequence to the same weights.

Losses (all targets in the last frame's chassis, normalised): chassis poses (smooth L1 on the
normalised (x, y, yaw) of frames 0..N-2, the last increment weighted 2x; weight 4), camera poses
(normalised translation + rotation matrix), local points (L1 relative to depth), world points
(L1 in the ``sign(z) log(1+|z|)`` space), goal (normalised). The dense point losses and the goal
are down-weighted (``point_weight``, ``goal_weight``) so that they do not drown the pose loss;
``--no-points``, ``--no-goal`` and ``--no-odometry`` switch the auxiliary tasks off.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from localizers.implicit.checkpoint import load_model, save_weights
from localizers.implicit.data import WindowCache, build_cache, default_cache_dir, make_batch
from localizers.implicit.model import ImplicitGeometryModel, inverse_world_point_transform
from localizers.implicit.train_config import RunOptions, TrainConfig, resume_signature
from logogeo import training
from logogeo.dataclass_fields import parse_args
from logogeo.lie.matrix import planar_of, rigid_inverse, xytheta_between

__all__ = ["TrainConfig", "RunOptions", "train", "run", "losses", "evaluate", "validate_checkpoint", "main"]


# ------------------------------------------------------------------------------- losses
def _to_torch(batch: dict[str, np.ndarray], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}


def losses(model: Any, out: dict[str, torch.Tensor], b: dict[str, torch.Tensor],
           cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """The loss terms of a batch (see the module docstring); ``total`` is their weighted sum."""
    m = model.module if hasattr(model, "module") else model
    N = m.config.window
    L: dict[str, torch.Tensor] = {}
    # camera poses (always on: the localizer's camera pose and mount come from them)
    tn = (b["T_L_cam"][..., :3, 3] - m.cam_t_mean) / m.cam_t_std
    L["camera"] = F.smooth_l1_loss(out["cam_t_norm"], tn, beta=0.5) + \
        (out["T_L_cam"][..., :3, :3] - b["T_L_cam"][..., :3, :3]).pow(2).sum((-1, -2)).mean() * 2.0
    total = L["camera"]
    if cfg.odometry and N > 1:  # a single-frame window (N = 1) has no previous frame: no odometry
        cn = (b["chassis"] - m.chassis_mean) / m.chassis_std
        w = torch.ones(N - 1, device=cn.device)
        w[-1] = 2.0
        e = F.smooth_l1_loss(out["chassis_norm"][:, :-1], cn[:, :-1], beta=0.5, reduction="none")
        L["chassis"] = (e.mean((0, 2)) * w).sum() / w.sum()
        total = total + 4.0 * L["chassis"]
    if cfg.points:
        valid = b["valid"].unsqueeze(-1).to(out["local_points"].dtype)
        nv = valid.sum().clamp_min(1.0)
        z = b.get("target_depth", b["depth"]).unsqueeze(-1).clamp_min(0.1)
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
    return planar_of(T_L_cam @ rigid_inverse(T_L_cam[..., -1:, :, :]))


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
        if m.config.window > 1:  # a single-frame backbone has no increment to measure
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
    cat = {k: np.concatenate(v) if v else np.full(1, np.nan) for k, v in acc.items()}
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


# ------------------------------------------------------------------------------- curves
def _plot(st: training.LoopState, path: Path) -> None:
    training.plot_curves(st.history, st.vals, path,
                         losses=("total", "chassis", "camera", "local_points", "world_points", "goal"),
                         panels=[("validation (held-out scenes)",
                                  ("inc_trans_mm", "window_trans_mm", "mount_height_cm"), False),
                                 ("", ("inc_yaw_deg", "mount_pitch_deg", "world_points_median_m", "inc_scale_pct"),
                                  True)])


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
    if turn_weight == 1.0 or cache.window < 2:  # a single frame has no last step
        return None
    N = cache.window
    inc = xytheta_between(cache.pose[starts + N - 2], cache.pose[starts + N - 1])
    spot = (np.hypot(inc[:, 0], inc[:, 1]) < 0.01) & (np.abs(inc[:, 2]) > math.radians(1.0))
    w = np.where(spot, float(turn_weight), 1.0)
    return w / w.sum()



# ------------------------------------------------------------------------------- the run
def train(cfg: TrainConfig, out: str | os.PathLike[str], data_dir: str | os.PathLike[str] | None = None,
          progress: bool = True, resume: bool = True, stop_at: int = 0) -> dict[str, Any]:
    """Train (or resume) a model into ``out``; returns the final validation figures and paths.

    Multi-process when started by ``torchrun`` (``WORLD_SIZE`` > 1): gloo on CPU, nccl on CUDA.
    ``stop_at`` > 0 stops at that step with ``last.pt`` written (see :func:`logogeo.training.fit`).
    """
    import time

    out = Path(out)
    env = training.setup(cfg.device, cfg.threads)
    device = env.device
    t_start = time.perf_counter()
    data_dir = Path(data_dir) if data_dir else default_cache_dir() / cfg.data.key()
    if env.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        build_cache(data_dir, cfg.data, progress=progress)
    training.barrier(env)
    data_seconds = time.perf_counter() - t_start
    mcfg = cfg.model_config()
    cache = WindowCache(data_dir, mcfg.window)
    train_starts, val_all = cache.windows(0), cache.windows(1)
    if len(train_starts) == 0:
        raise RuntimeError(f"the cache at {data_dir} has no training windows")
    val_starts = evenly_spaced(val_all, cfg.eval_windows) if len(val_all) else train_starts[:cfg.eval_windows]

    draw_p = window_weights(cache, train_starts, cfg.turn_weight)
    torch.manual_seed(cfg.seed)
    model = ImplicitGeometryModel(mcfg)
    stats = cache.statistics(seed=cfg.seed)
    with torch.no_grad():
        for k, v in stats.items():
            getattr(model, k).copy_(torch.as_tensor(v, dtype=torch.float32))
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.98))
    sched = training.warmup_cosine(opt, cfg.warmup, cfg.steps, floor=0.03, unknown_total=10**9)
    per_rank = max(1, cfg.batch // env.world)

    def sample(rng: np.random.Generator) -> dict[str, torch.Tensor]:
        pick = train_starts[rng.integers(len(train_starts), size=per_rank) if draw_p is None
                            else rng.choice(len(train_starts), size=per_rank, p=draw_p)]
        return _to_torch(make_batch(cache, pick, rng), device)

    def loss(ddp: Any, b: dict[str, torch.Tensor], rng: np.random.Generator) -> tuple[torch.Tensor, dict[str, Any]]:
        L = losses(ddp, _forward(ddp, b), b, cfg)
        return L["total"], L

    data_digest = cache.digest
    commit = training.git_commit()

    def export(st: training.LoopState) -> None:
        extra = {"train_config": cfg.to_dict(), "step": st.step, "total_steps": st.total, "world_size": env.world,
                 "train_seconds": round(st.train_seconds, 1), "data_seconds": round(data_seconds, 1),
                 "data_frames": int(cache.meta["frames"]), "validation": st.vals[-1] if st.vals else {},
                 "heads": {"points": cfg.points, "goal": cfg.goal, "odometry": cfg.odometry and mcfg.window > 1},
                 "camera": cache.meta["camera"], "commit": commit, "sensor": cfg.data.sensor_rule(),
                 "data_digest": data_digest, "data_format": int(cache.meta.get("format", 1)), "run": st.summary()}
        save_weights(model, out / "model.safetensors", extra)

    model.train()
    st = training.fit(env=env, model=model, optimizer=opt, scheduler=sched,
                      budget=training.Budget(cfg.minutes, cfg.steps, probe=(12, 2), margin=1.06), seed=cfg.seed,
                      out=out, sample=sample, loss=loss,
                      validate=lambda: evaluate(model, cache, val_starts, cfg, device),
                      export=export, plot=_plot, clip=5.0, eval_every=cfg.eval_every,
                      checkpoint_every_s=cfg.checkpoint_every_s, resume=resume, progress=progress,
                      desc="train implicit", postfix=("total",),
                      # goal_features (and the heads an ablation switches off) take no part in the loss
                      find_unused_parameters=True, signature=resume_signature(cfg), data_digest=data_digest,
                      stop_at=stop_at)
    result = {"step": st.step, "total_steps": st.total, "rank": env.rank, "world_size": env.world,
              "digest": _params_digest(model), "validation": st.vals[-1] if st.vals else {}, "out": str(out),
              "data": str(data_dir), "data_seconds": data_seconds, "train_seconds": st.train_seconds,
              "device": str(device), "data_digest": data_digest, "commit": commit,
              "seconds_per_step": st.seconds_per_step, "steps_from_minutes": st.estimated}
    (out / f"rank{env.rank}.json").write_text(json.dumps(result, indent=1))
    training.teardown(env)
    return result


def validate_checkpoint(checkpoint: str | os.PathLike[str] | None, data_dir: str | os.PathLike[str],
                        eval_windows: int = TrainConfig.eval_windows, device: str = "cpu") -> dict[str, float]:
    """The validation figures of :func:`evaluate` for a saved checkpoint on the held-out split of a window
    cache: the same windows a training run on that cache validates on (evenly spaced, ``eval_windows``), and
    the loss weights of the checkpoint's own training config. What selection on val reads (never test)."""
    model, meta = load_model(checkpoint or None, device=device)
    tc = meta.get("train_config") or {}
    tc = json.loads(tc) if isinstance(tc, str) else tc
    known = {f.name for f in dataclasses.fields(TrainConfig)} - {"data", "model"}
    cfg = TrainConfig(**{k: v for k, v in tc.items() if k in known})
    cache = WindowCache(Path(data_dir), model.config.window)
    val_all = cache.windows(1)
    if not len(val_all):
        raise ValueError(f"the window cache at {data_dir} has no validation windows")
    with torch.no_grad():
        return evaluate(model, cache, evenly_spaced(val_all, eval_windows), cfg, torch.device(device))


def evenly_spaced(starts: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of the window ``starts``, evenly spaced from the first to the last: the validation windows
    of a training run and of :func:`validate_checkpoint`."""
    return starts[np.linspace(0, len(starts) - 1, min(n, len(starts))).astype(int)]


def run(cfg: TrainConfig, opts: RunOptions | None = None) -> dict[str, Any]:
    """:func:`train` with the run options; ``opts.ship`` copies the result over the shipped checkpoint."""
    opts = opts or RunOptions()
    res = train(cfg, opts.out, opts.data_dir, progress=not opts.quiet, resume=opts.resume, stop_at=opts.stop_at)
    if opts.ship and res["rank"] == 0 and res["step"] >= res["total_steps"]:
        from localizers.implicit.checkpoint import DEFAULT_CHECKPOINT

        shutil.copyfile(Path(opts.out) / "model.safetensors", DEFAULT_CHECKPOINT)
        res["shipped"] = str(DEFAULT_CHECKPOINT)
    return res


# ------------------------------------------------------------------------------- CLI (torchrun entry)
def main(argv: list[str] | None = None) -> dict[str, Any]:
    """``python -m localizers.implicit.train`` / ``torchrun ... -m localizers.implicit.train``: the
    options of :class:`TrainConfig` and :class:`RunOptions`."""
    cfg, opts = parse_args("python -m localizers.implicit.train", (__doc__ or "").split("\n")[0],
                           (TrainConfig, RunOptions), argv)
    return run(cfg, opts)


if __name__ == "__main__":  # pragma: no cover
    main()
