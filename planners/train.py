"""Training of the learned planners (``diffusion``, ``logoplanner``) from the world's expert episodes.

``logogeo train planner --variant diffusion|logoplanner``, ``python -m planners.train --variant ...``
or, data-parallel, ``torchrun --nproc_per_node 2 -m planners.train --variant ...`` (``--device
auto|cpu|cuda``; gloo for CPU tensors, nccl for CUDA ones: the same script). The options are the
fields of :mod:`planners.train_config` (``TrainConfig``, its ``DataConfig``, ``RunOptions``).

The parts: :mod:`planners.train_data` renders the samples, :mod:`planners.train_dataset` holds
them and draws the batches, :mod:`planners.train_model` wires the model, its validation and its
checkpoint metadata, and the loop is :func:`logogeo.training.fit`.

Data (:func:`~planners.train_data.build_data`, cached once under ``--data``)
-------------------------------------------------------------------------------
Scenes ``make_scene(family, scene_seed(seed, i))`` with run seed ``70707`` (training) and ``70708``
(validation), families alternating; both are far below the navigation benchmark's held-out seeds
(``>= 2**20``). Per scene ``episodes`` expert episodes (``logogeo.sim.sample_episode``: 4-10 m
geodesic, spline-smoothed, time-parameterised at 10 Hz), each with its own random camera mount
(``logogeo.sim.sample_mount``), 160x120 RGB-D rendered by ``logogeo.sim.World`` through the scene's
sensor profile (drawn per scene around ``--sensor``, default ``kinect-v1``, by ``--sensor-spread``;
recorded in the data's ``meta.json``), the frames of an episode in time order.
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
  labels, split, scene, each sample's world pose (``pose_world``: the policy negatives' labels);
- ``backbone.npz`` + ``backbone.safetensors`` (logoplanner): the frozen backbone's pose features, the
  point features and patch geometry (:func:`planners.logoplanner.patch_points`) of the windows ending 0, 4
  and 8 frames back, moved and with the goal (``goal_own``) placed by the backbone's own chained odometry
  (:mod:`planners.train_backbone`), the distance travelled, and a copy of the backbone used;
  ``backbone.json`` records that odometry's measured error (the extra goal noise's scale).

Critic negatives from the policy's own samples: :mod:`planners.train_policy`. DAgger rounds
(:mod:`eval.dagger`) join the training split with ``--dagger`` and fine-tune from ``--init``.

Training (:func:`train`)
------------------------
AdamW, linear warm-up then cosine (``torch.optim.lr_scheduler.LambdaLR``), batch 64,
``loss = diffusion MSE + critic_weight * critic BCE``; the
diffusion planner's batches are mirrored (y -> -y) half of the time. ``logoplanner`` has two stages,
as in the paper: stage 1 is the geometry backbone (the implicit localizer's training,
:mod:`localizers.implicit.train`; by default the shipped ``localizers/implicit/default.safetensors``
is stage 1; ``--no-odometry``, ``--no-goal``, ``--no-points`` or ``--stage1-minutes`` retrain it
with those auxiliary tasks switched off), stage 2 trains the query encoders, the diffusion head and
the critic with the backbone frozen (its features are computed once).
Outputs in ``--out``: ``model.safetensors`` (weights + JSON metadata, with the git commit, the data's
sensor rule and the data digest), ``last.pt`` (resume state, ``torch.load(weights_only=True)``),
``metrics.jsonl``, ``curves.png``. A rerun with the same ``--out`` resumes (on another machine too: the
data digest and the config are checked). A run is ``--steps`` steps (its schedule spans them all);
``--minutes`` only estimates (with ``--steps 0``: the step count that fits, fixed at the start);
``--stop-at N`` ends the process at step N with ``last.pt`` written. Batches are drawn from
``default_rng([seed, step, rank])``; the model is initialised from ``seed``.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from logogeo import training
from logogeo.dataclass_fields import parse_args
from planners._learned import CHECKPOINTS, save_checkpoint
from planners.train_config import TRAIN_SEED, VARIANTS, DataConfig, RunOptions, TrainConfig, resume_signature
from planners.train_data import build_data, data_digest
from planners.train_dataset import PlannerData, draw_batch, goal_noise_rate
from planners.train_model import (
    TrainStep,
    checkpoint_metadata,
    init_weights,
    make_model,
    plot,
    policy_context,
    validate,
)
from planners.train_policy import PolicyNegatives

__all__ = ["DataConfig", "TrainConfig", "RunOptions", "build_data", "train", "run", "main", "TRAIN_SEED", "VARIANTS"]


def default_data_dir(cfg: TrainConfig) -> Path:
    """``$LOGOGEO_CACHE/planners/<data key>`` (default ``~/.cache/logogeo``): where a run without ``--data``
    keeps its samples."""
    cache_root = Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo"))
    return cache_root / "planners" / cfg.data.key()


def _backbone_source(cfg: TrainConfig, backbone: str | os.PathLike[str] | None) -> str | None:
    """The stage-1 checkpoint whose features logoplanner's data caches (default: the shipped implicit
    backbone); None for the diffusion planner."""
    if cfg.variant != "logoplanner":
        return None
    from localizers.implicit.checkpoint import DEFAULT_CHECKPOINT

    return str(backbone or DEFAULT_CHECKPOINT)


def train(cfg: TrainConfig, out: str | os.PathLike[str], data_dir: str | os.PathLike[str] | None = None,
          backbone: str | os.PathLike[str] | None = None, backbone_heads: dict[str, bool] | None = None,
          progress: bool = True, resume: bool = True, stop_at: int = 0) -> dict[str, Any]:
    """Train one variant (stage 2 for ``logoplanner``); returns the summary (also in the checkpoint).
    ``stop_at`` > 0 stops at that step with ``last.pt`` written (see :func:`logogeo.training.fit`)."""
    cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = training.setup(cfg.device, cfg.threads)
    data_dir = Path(data_dir) if data_dir else default_data_dir(cfg)
    bb_src = _backbone_source(cfg, backbone)
    t_data = time.perf_counter()
    if env.rank == 0:
        build_data(data_dir, cfg.data, bb_src, progress=progress)
    training.barrier(env)
    files = build_data(data_dir, cfg.data, bb_src, progress=False)
    data_seconds = time.perf_counter() - t_data
    rounds = [Path(f) for f in cfg.dagger.split(",") if f]
    data = PlannerData(files, cfg.variant, env.device, extra=rounds)
    digest = data_digest(files, rounds)
    commit = training.git_commit()
    torch.manual_seed(cfg.seed)
    model = make_model(cfg.variant, cfg.data.head, cfg.data.geometry, files.get("backbone_weights"), cfg.data.memory)
    if cfg.init:
        init_weights(model, cfg.init, cfg.variant)
    model.to(env.device)
    step_mod = TrainStep(model, cfg.variant)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = training.warmup_cosine(opt, cfg.warmup, cfg.steps, floor=0.0, unknown_total=10**6)
    per_rank = max(cfg.batch // env.world, 1)
    noise = goal_noise_rate(data, cfg.goal_noise) if cfg.variant == "logoplanner" else 0.0
    policy = PolicyNegatives(data, cfg.data.seed, cfg.policy_negatives, cfg.policy_every, cfg.policy_start,
                             cfg.policy_refresh, out / "policy_bank.npz")
    first = [True]

    def sample(rng: Any) -> dict[str, torch.Tensor]:
        step = int(sched.last_epoch)  # fit has put the schedule at the (resumed) step
        if first[0] and resume:
            policy.resume(step)  # the bank of a stopped run, where it is not newer than this step
        first[0] = False
        if policy.due(step):
            policy.update(step, model, cfg.variant, lambda m, b: policy_context(m, cfg.variant, b))
        return draw_batch(data, cfg.variant, per_rank, rng, noise, policy)

    def loss(ddp: Any, b: dict[str, torch.Tensor], rng: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
        losses = ddp(b, gen)
        return losses["diffusion"] + cfg.critic_weight * losses.get("critic", 0.0), losses

    def summary(st: training.LoopState) -> dict[str, Any]:
        return {"variant": cfg.variant, "step": st.step, "total_steps": st.total, "train_seconds": st.train_seconds,
                "data_seconds": data_seconds, "world_size": env.world, "data_dir": str(data_dir),
                "samples": int(len(data.train_idx)), "val_samples": int(len(data.val_idx)),
                "validation": st.vals[-1] if st.vals else {}, "device": str(env.device), "data_digest": digest,
                "commit": commit, "seconds_per_step": st.seconds_per_step, "steps_from_minutes": st.estimated,
                **({"goal_noise_per_metre": noise, "odometry_error": data.odometry_error}
                   if cfg.variant == "logoplanner" else {})}

    def export(st: training.LoopState) -> None:
        meta = checkpoint_metadata(cfg, model, files, summary(st), backbone_heads)
        meta.update({"commit": commit, "sensor": cfg.data.sensor_rule(), "data_digest": digest, "run": st.summary()})
        save_checkpoint(model, out / "model.safetensors", meta)

    model.train()
    if cfg.variant == "logoplanner":
        model.backbone.eval()
    st = training.fit(env=env, model=model, optimizer=opt, scheduler=sched,
                      budget=training.Budget(cfg.minutes, cfg.steps, probe=(30, 5), margin=1.12), seed=cfg.seed,
                      out=out, sample=sample,
                      loss=loss, validate=lambda: validate(step_mod, data, cfg.seed), export=export, plot=plot,
                      module=step_mod, params=params, clip=1.0, eval_every=cfg.eval_every,
                      checkpoint_every_s=cfg.checkpoint_every_s, resume=resume, progress=progress,
                      desc=f"train {cfg.variant}", postfix=("diffusion", "critic"),
                      signature=resume_signature(cfg), data_digest=digest, stop_at=stop_at)
    training.teardown(env)
    return summary(st)


def run(cfg: TrainConfig, opts: RunOptions | None = None,
        echo: Callable[[str], Any] = print) -> dict[str, Any]:
    """:func:`train` with the run options: logoplanner's stage 1 first when asked (``stage1_steps``,
    ``stage1_minutes`` or an ablation switch, without ``backbone``), then ``opts.ship`` copies the
    (finished) result into ``planners/checkpoints``. ``opts.stop_at`` applies to this variant's own run
    (stage 2 for logoplanner). Returns the summary (with ``out``)."""
    cfg.validate()
    opts = opts or RunOptions()
    if cfg.variant == "diffusion" and (opts.stage1 or opts.backbone):
        raise ValueError("--no-odometry/--no-goal/--no-points/--stage1-steps/--stage1-minutes/--backbone apply to "
                         "--variant logoplanner (the diffusion planner has no backbone)")
    out = opts.out_for(cfg.variant)
    heads = {"odometry": opts.odometry, "goal": opts.goal, "points": opts.points}
    bb, data = opts.backbone, opts.data_dir
    if cfg.variant == "logoplanner" and opts.stage1 and bb is None:
        from localizers.implicit.train import TrainConfig as BackboneConfig
        from localizers.implicit.train import train as train_backbone

        s1 = BackboneConfig(seed=cfg.seed, threads=cfg.threads, device=cfg.device, **heads)
        if opts.stage1_steps > 0:
            s1 = replace(s1, steps=opts.stage1_steps)
        elif opts.stage1_minutes > 0:
            s1 = replace(s1, steps=0, minutes=opts.stage1_minutes)
        length = f"{s1.steps} steps" if s1.steps else f"the steps estimated to fit in {s1.minutes:g} min"
        echo(f"stage 1: geometry backbone, {length}, heads {heads}")
        train_backbone(s1, out / "stage1", None, progress=not opts.quiet, resume=opts.resume)
        bb = out / "stage1" / "model.safetensors"
        data = data or out / "data"
    shard = opts.shard_pair()
    if shard is not None:  # one share of the data build, then stop
        folder = data or default_data_dir(cfg)
        build_data(folder, cfg.data, _backbone_source(cfg, bb), progress=not opts.quiet, shard=shard)
        return {"out": str(out), "data_dir": str(folder), "shard": list(shard)}
    res = train(cfg, out, data, bb, heads, progress=not opts.quiet, resume=opts.resume, stop_at=opts.stop_at)
    res["out"] = str(out)
    if opts.ship and int(os.environ.get("RANK", "0")) == 0 and res["step"] >= res["total_steps"]:
        CHECKPOINTS.mkdir(parents=True, exist_ok=True)
        dst = CHECKPOINTS / f"{cfg.variant}.safetensors"
        shutil.copyfile(out / "model.safetensors", dst)
        res["shipped"] = str(dst)
    return res


def main(argv: list[str] | None = None) -> dict[str, Any]:  # the torchrun / python -m entry point
    """``python -m planners.train`` / ``torchrun ... -m planners.train``: the options of
    :mod:`planners.train_config`."""
    cfg, opts = parse_args("python -m planners.train", (__doc__ or "").split("\n")[0], (TrainConfig, RunOptions), argv)
    return run(cfg, opts)


if __name__ == "__main__":  # pragma: no cover
    main()
