"""The one training loop of the learned models (implicit localizer, diffusion and logoplanner planners).

:func:`fit` runs the model-independent part: seeded batches (``default_rng([seed, step, rank])``),
AdamW steps with gradient clipping under bf16 autocast on CUDA, a warm-up + cosine learning rate
(:func:`warmup_cosine`, torch's ``LambdaLR``), a time budget (``minutes``) or a fixed ``steps``
(a fixed ``steps`` is never cut short by the budget), validation into ``metrics.jsonl``, loss
curves (``curves.png``), a ``last.pt`` resume state (read with ``torch.load(weights_only=True)``)
and data parallelism under ``torchrun`` (:func:`setup`: gloo for CPU tensors, nccl for CUDA ones).
The model-specific parts are callables: batch sampling, the loss, validation, checkpoint export.

This module imports torch; ``import logogeo`` does not import it.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["resolve_device", "ddp_backend", "Env", "setup", "barrier", "teardown", "WarmupCosine", "warmup_cosine",
           "Budget", "LoopState", "fit", "plot_curves", "autocast"]

def resolve_device(name: str = "auto") -> torch.device:
    """The training device (:func:`logogeo.device.resolve_device`: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``);
    a bare ``cuda`` is device ``LOCAL_RANK`` (one GPU per torchrun process). A CUDA device torch does not see
    is a :class:`~logogeo.config.ConfigError` (a ValueError)."""
    from logogeo.device import resolve_device as resolve

    if name == "cuda":
        name = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    return resolve(name, "training")


def ddp_backend(device: torch.device | str) -> str:
    """The process-group backend for tensors on ``device``: nccl for CUDA, gloo otherwise."""
    return "nccl" if torch.device(device).type == "cuda" else "gloo"


def autocast(device: torch.device) -> Any:
    """bf16 autocast on CUDA; a no-op context on the CPU (float32 there)."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda")


@dataclass(frozen=True)
class Env:
    """Where a training process runs: its device, rank and the number of processes."""

    device: torch.device
    rank: int = 0
    world: int = 1


def setup(device: str = "auto", threads: int = 0) -> Env:
    """Resolve the device, join the torchrun process group (``WORLD_SIZE`` > 1) with the backend that
    matches it, and set the CPU threads (``threads`` > 0, CPU only)."""
    import torch.distributed as dist

    dev = resolve_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(ddp_backend(dev))
    if threads > 0 and dev.type == "cpu":
        torch.set_num_threads(threads)
    return Env(dev, rank, world)


def barrier(env: Env) -> None:
    if env.world > 1:
        import torch.distributed as dist

        dist.barrier()


def teardown(env: Env) -> None:
    """Leave the process group (after a barrier)."""
    if env.world > 1:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()


# ------------------------------------------------------------------------------------ schedule
class WarmupCosine:
    """The learning-rate factor of step ``s``: ``(s + 1) / warmup`` during the warm-up, then a cosine
    from 1 down to ``floor`` at step ``total`` (held there). ``total`` may be set later (a time
    budget fixes it from the speed of the first steps); until then ``unknown_total`` stands in."""

    def __init__(self, warmup: int, total: int = 0, floor: float = 0.0, unknown_total: int = 10**6) -> None:
        self.warmup, self.total, self.floor, self.unknown_total = int(warmup), int(total), float(floor), unknown_total

    def __call__(self, step: int) -> float:
        if step < self.warmup:
            return (step + 1) / self.warmup
        n = self.total or self.unknown_total
        t = min(1.0, (step - self.warmup) / max(1, n - self.warmup))
        return self.floor + (1.0 - self.floor) * 0.5 * (1 + math.cos(math.pi * t))


def warmup_cosine(opt: torch.optim.Optimizer, warmup: int, total: int = 0, floor: float = 0.0,
                  unknown_total: int = 10**6) -> torch.optim.lr_scheduler.LambdaLR:
    """A ``LambdaLR`` over :class:`WarmupCosine` (its factor object is ``sched.lr_lambdas[0]``)."""
    return torch.optim.lr_scheduler.LambdaLR(opt, WarmupCosine(warmup, total, floor, unknown_total))


def _sync_lr(sched: torch.optim.lr_scheduler.LambdaLR, step: int) -> None:
    """Put the scheduler at ``step`` (after a resume or a change of its total): the closed form."""
    sched.last_epoch = step
    for g, base, fn in zip(sched.optimizer.param_groups, sched.base_lrs, sched.lr_lambdas):
        g["lr"] = base * fn(step)
    sched._last_lr = [g["lr"] for g in sched.optimizer.param_groups]


# ------------------------------------------------------------------------------------ the loop
@dataclass(frozen=True)
class Budget:
    """How long to train: ``steps`` > 0 is exact; otherwise the step count is fixed from the median
    speed of steps ``probe[1]..probe[0]`` to fill ``minutes`` (with a ``margin``), and the run stops
    when the budget is spent."""

    minutes: float
    steps: int = 0
    probe: tuple[int, int] = (12, 2)
    margin: float = 1.06


@dataclass
class LoopState:
    """What the loop holds (and ``last.pt`` keeps): counts, per-step records and validations."""

    step: int = 0
    total: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    vals: list[dict[str, Any]] = field(default_factory=list)
    train_seconds: float = 0.0
    rank: int = 0
    world: int = 1


def _broadcast_int(x: int, env: Env) -> int:
    import torch.distributed as dist

    t = torch.tensor([x], dtype=torch.long, device=env.device)
    dist.broadcast(t, 0)
    return int(t.item())


def _any(flag: bool, env: Env) -> bool:
    import torch.distributed as dist

    t = torch.tensor([int(flag)], dtype=torch.long, device=env.device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def fit(*, env: Env, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
        scheduler: torch.optim.lr_scheduler.LambdaLR, budget: Budget, seed: int, out: Path,
        sample: Callable[[np.random.Generator], Any],
        loss: Callable[[Any, Any, np.random.Generator], tuple[torch.Tensor, dict[str, torch.Tensor]]],
        validate: Callable[[], dict[str, float]], export: Callable[[LoopState], None],
        plot: Callable[[LoopState, Path], None], module: torch.nn.Module | None = None,
        params: Sequence[torch.nn.Parameter] | None = None, clip: float = 1.0, eval_every: int = 200,
        checkpoint_every_s: float = 60.0, resume: bool = True, progress: bool = True, desc: str = "train",
        postfix: Sequence[str] = (), find_unused_parameters: bool = False) -> LoopState:
    """Train ``model`` (or resume it from ``out/last.pt``) and return the loop's state.

    Per step: ``batch = sample(rng)``, ``total, logs = loss(ddp_module, batch, rng)`` with
    ``rng = default_rng([seed, step, rank])``; ``module`` (default ``model``) is what DDP wraps and
    ``loss`` calls. On rank 0: ``validate()`` every ``eval_every`` steps and at the end (a line of
    ``metrics.jsonl``, then ``plot(state, out / "curves.png")``); ``last.pt`` and ``export(state)``
    every ``checkpoint_every_s`` seconds and at the end.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    st = LoopState(total=int(budget.steps), rank=env.rank, world=env.world)
    params = list(params) if params is not None else list(model.parameters())
    fn = scheduler.lr_lambdas[0]
    last_pt = out / "last.pt"
    if resume and last_pt.exists():
        saved = torch.load(last_pt, map_location=env.device, weights_only=True)
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        st.step, st.total = int(saved["step"]), int(saved["total_steps"])
        st.history, st.vals = list(saved["history"]), list(saved["vals"])
        st.train_seconds = float(saved.get("train_seconds", 0.0))
        if budget.steps:  # an explicit step count wins (extends a finished run)
            st.total = int(budget.steps)
    fn.total = st.total
    _sync_lr(scheduler, st.step)
    ddp: Any = module if module is not None else model
    if env.world > 1:
        from torch.nn.parallel import DistributedDataParallel

        ids = [env.device.index] if env.device.type == "cuda" else None
        ddp = DistributedDataParallel(ddp, device_ids=ids, find_unused_parameters=find_unused_parameters)
    bar = None
    if progress and env.rank == 0:
        from tqdm.auto import tqdm

        bar = tqdm(total=st.total or None, initial=st.step, desc=desc, unit="step", dynamic_ncols=True)
    before = st.train_seconds
    t0 = t_ckpt = time.perf_counter()
    saved_at = -1

    def save() -> None:
        nonlocal saved_at
        state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "step": st.step,
                 "total_steps": st.total, "history": st.history, "vals": st.vals,
                 "train_seconds": st.train_seconds}
        tmp = last_pt.with_name("last.pt.tmp")
        torch.save(state, tmp)
        os.replace(tmp, last_pt)
        export(st)
        plot(st, out / "curves.png")
        saved_at = st.step

    timed: list[float] = []
    budget_s = budget.minutes * 60.0
    while not (st.total and st.step >= st.total):
        ts = time.perf_counter()
        rng = np.random.default_rng([seed, st.step, env.rank])
        batch = sample(rng)
        with autocast(env.device):
            total, logs = loss(ddp, batch, rng)
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        gn = torch.nn.utils.clip_grad_norm_(params, clip)
        optimizer.step()
        st.step += 1
        rec = {"step": st.step, **{k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in logs.items()},
               "grad_norm": float(gn), "lr": optimizer.param_groups[0]["lr"]}
        st.history.append(rec)
        now = time.perf_counter()
        st.train_seconds = before + (now - t0)
        timed.append(now - ts)
        if not st.total and len(timed) == budget.probe[0]:  # fix the step count from the first steps' speed
            per = float(np.median(timed[budget.probe[1]:]))
            st.total = st.step + max(1, int((budget_s - st.train_seconds) / (per * budget.margin)))
            if env.world > 1:  # every rank must agree on the schedule
                st.total = _broadcast_int(st.total, env)
            if bar is not None:
                bar.total = st.total
                bar.refresh()
        fn.total = st.total
        scheduler.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix({k: f"{rec[k]:.3f}" for k in postfix if k in rec}, refresh=False)
        done = bool(st.total) and st.step >= st.total
        over = not budget.steps and st.train_seconds > budget_s  # a fixed step count is not cut short
        if env.world > 1:  # stop together
            over = _any(over, env)
        if env.rank == 0 and (st.step % eval_every == 0 or done or over):
            v = {"step": st.step, "seconds": round(st.train_seconds, 1), **validate()}
            st.vals.append(v)
            with open(out / "metrics.jsonl", "a") as f:
                f.write(json.dumps(v) + "\n")
            plot(st, out / "curves.png")
            if bar is not None:
                bar.write(" ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in v.items()))
        if env.rank == 0 and (time.perf_counter() - t_ckpt > checkpoint_every_s or done or over):
            save()
            t_ckpt = time.perf_counter()
        if over:
            break
    if bar is not None:
        bar.close()
    if env.rank == 0 and saved_at != st.step:
        save()
    return st


def plot_curves(history: list[dict[str, Any]], vals: list[dict[str, Any]], path: Path, losses: Sequence[str],
                panels: Sequence[tuple[str, Sequence[str], bool]], val_losses: Sequence[str] = (),
                figsize: tuple[float, float] = (14, 3.8), dpi: int = 90) -> None:
    """Training curves: smoothed training ``losses`` (and ``val_losses`` of the validations) on a log
    axis, then one axis per ``(title, validation keys, log scale)`` panel. matplotlib is imported here."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 1 + len(panels), figsize=figsize)
    steps = np.array([h["step"] for h in history])
    for k in losses:
        y = np.array([h.get(k, np.nan) for h in history], float)
        if np.isfinite(y).any():
            w = max(1, len(y) // 50)
            ax[0].plot(steps[w - 1:], np.convolve(np.nan_to_num(y), np.ones(w) / w, mode="valid"), label=f"train {k}")
    vs = [v["step"] for v in vals]
    for k in val_losses:
        ax[0].plot(vs, [v.get(k, np.nan) for v in vals], "o-", ms=3, label=k)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].set_title("training losses (smoothed)")
    ax[0].legend(fontsize=7)
    for a, (title, keys, log) in zip(ax[1:], panels):
        for k in keys:
            a.plot(vs, [v.get(k, np.nan) for v in vals], marker=".", label=k)
        if log:
            a.set_yscale("log")
        a.set_title(title)
        a.set_xlabel("step")
        a.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
