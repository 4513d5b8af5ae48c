"""The one training loop of the learned models (implicit localizer, diffusion and logoplanner planners).

:func:`fit` runs the model-independent part: seeded batches (``default_rng([seed, step, rank])``),
AdamW steps with gradient clipping under bf16 autocast on CUDA, a warm-up + cosine learning rate
(:func:`warmup_cosine`, torch's ``LambdaLR``) that spans all the run's steps, validation into
``metrics.jsonl``, loss curves (``curves.png``), a ``last.pt`` resume state (read with
``torch.load(weights_only=True)``) and data parallelism under ``torchrun`` (:func:`setup`: gloo
for CPU tensors, nccl for CUDA ones). The model-specific parts are callables: batch sampling, the
loss, validation, checkpoint export.

A run is measured in steps (:class:`Budget`): ``steps`` is the run; ``minutes`` never cuts it short,
it only estimates (the wall time of the given steps, or, without ``steps``, the step count that
fits, fixed before the first step and recorded). ``last.pt`` holds everything a copy of ``--out``
needs to go on elsewhere: model, optimizer, scheduler, step, the recorded step count, the seed (the
batch order is a function of seed and step), torch's RNG state, the run's config signature and the
data digest; a resume checks the last three (:class:`~logogeo.config.ConfigError` otherwise).
``stop_at`` ends a process early on purpose (last.pt written) so that one run can span sessions or
machines.

This module imports torch; ``import logogeo`` does not import it.
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from logogeo._curves import plot_curves
from logogeo._resume_check import check_resume

__all__ = ["resolve_device", "ddp_backend", "Env", "setup", "barrier", "teardown", "WarmupCosine", "warmup_cosine",
           "Budget", "LoopState", "fit", "plot_curves", "autocast", "git_commit", "estimate_text"]


def git_commit(path: str | os.PathLike[str] | None = None) -> str:
    """``git rev-parse HEAD`` of the checkout holding ``path`` (default: this package), ``"unknown"`` outside
    a git checkout or without git."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where if where.is_dir() else where.parent,
                           capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    out = r.stdout.strip()
    return out if r.returncode == 0 and out else "unknown"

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
    """How long to train, in steps: ``steps`` > 0 is the run, exactly (its schedule spans all of them).

    ``minutes`` never stops a run. With ``steps`` it only estimates: after ``probe[0]`` steps the loop
    prints the median speed of steps ``probe[1]..probe[0]``, the wall time of the run and the step count
    that would fit in ``minutes``. Without ``steps`` (0) the step count is estimated before the first step,
    from ``probe[0]`` timed dry steps on a copy of the model and optimizer (batches of their own stream; the
    first ``probe[1]`` discarded) to fill ``minutes`` with a ``margin``; the run is then that many steps,
    fixed at the start, recorded in ``last.pt`` and :attr:`LoopState.total` (a resume keeps it)."""

    minutes: float = 0.0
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
    seconds_per_step: float = 0.0
    estimated: bool = False
    commits: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """What checkpoint metadata records of the run's length: step, total, whether the total was estimated
        from ``minutes``, the measured seconds per step and the commits the run went through."""
        return {"step": self.step, "total_steps": self.total, "steps_from_minutes": self.estimated,
                "seconds_per_step": round(self.seconds_per_step, 5), "commits": list(self.commits)}


def estimate_text(per_step: float, total: int, step: int = 0, minutes: float = 0.0) -> str:
    """One line: the speed, the wall time of ``total`` steps (and of those left after ``step``), and the step
    count that fits in ``minutes`` (when > 0)."""
    def hm(sec: float) -> str:
        return f"{sec / 3600:.2f} h" if sec >= 5400 else f"{sec / 60:.1f} min" if sec >= 90 else f"{sec:.0f} s"

    text = f"{per_step:.4f} s/step: {total} steps take about {hm(per_step * total)}"
    if step:
        text += f" ({hm(per_step * max(0, total - step))} for the {max(0, total - step)} left)"
    if minutes > 0:
        text += f"; {minutes:g} min would fit about {int(minutes * 60 / per_step)} steps"
    return text


def _dry_speed(env: Env, model: torch.nn.Module, module: torch.nn.Module | None, optimizer: torch.optim.Optimizer,
               params: Sequence[torch.nn.Parameter], sample: Callable[[np.random.Generator], Any],
               loss: Callable[..., Any], seed: int, probe: tuple[int, int], clip: float) -> float:
    """Median seconds per step of ``probe[0]`` steps on copies of the model and optimizer (the first
    ``probe[1]`` discarded); the model, the optimizer, torch's RNG and the training batches are untouched."""
    memo: dict[int, Any] = {}
    m_copy = copy.deepcopy(model, memo)
    target = m_copy if module is None or module is model else copy.deepcopy(module, memo)
    p_copy = [memo[id(p)] for p in params]
    opt = copy.deepcopy(optimizer, memo)  # its groups and state now hold the copies' parameters
    times: list[float] = []
    devices = [env.device] if env.device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        for k in range(max(probe[0], probe[1] + 1)):
            ts = time.perf_counter()
            rng = np.random.default_rng([seed, 2**32 - 1 - k, env.rank])  # a stream no training step draws
            batch = sample(rng)
            with autocast(env.device):
                total, _ = loss(target, batch, rng)
            opt.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(p_copy, clip)
            opt.step()
            if env.device.type == "cuda":
                torch.cuda.synchronize(env.device)
            times.append(time.perf_counter() - ts)
    del m_copy, target, opt, p_copy, memo
    return float(np.median(times[probe[1]:]))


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
        postfix: Sequence[str] = (), find_unused_parameters: bool = False,
        signature: dict[str, Any] | None = None, data_digest: str | None = None, stop_at: int = 0,
        echo: Callable[[str], Any] | None = None) -> LoopState:
    """Train ``model`` (or resume it from ``out/last.pt``) and return the loop's state.

    Per step: ``batch = sample(rng)``, ``total, logs = loss(ddp_module, batch, rng)`` with
    ``rng = default_rng([seed, step, rank])``; ``module`` (default ``model``) is what DDP wraps and
    ``loss`` calls. On rank 0: ``validate()`` every ``eval_every`` steps and at the end (a line of
    ``metrics.jsonl``, then ``plot(state, out / "curves.png")``); ``last.pt`` and ``export(state)``
    every ``checkpoint_every_s`` seconds and at the end.

    The run's length is :class:`Budget`'s (``minutes`` never cuts it short). ``signature`` (the run's
    config, JSON-able; what may not change across a resume) and ``data_digest`` are kept in ``last.pt``
    and checked on resume, as is ``seed`` (ConfigError naming what differs). A ``budget.steps`` other than
    the recorded count changes the run's length from the resumed step on (the schedule re-spans; said on
    ``echo``). ``stop_at`` > 0 ends this process at that step with ``last.pt`` written (no final
    validation): a rerun with the same ``--out`` goes on, bit for bit as if never stopped. ``echo``
    (default: print on rank 0) gets the speed and wall-time estimate.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    st = LoopState(total=int(budget.steps), rank=env.rank, world=env.world)
    fn = scheduler.lr_lambdas[0]
    run = _Run(env, model, optimizer, scheduler, out, seed, sample, loss, validate, export, plot,
               list(params) if params is not None else list(model.parameters()), clip, signature, data_digest,
               json.dumps(signature, sort_keys=True, default=str) if signature is not None else "", desc,
               echo if echo is not None else print)
    resumed = bool(resume and run.last_pt.exists())
    if resumed:
        _resume(run, st, budget)
    commit = git_commit()
    if not st.commits or st.commits[-1] != commit:
        st.commits.append(commit)
    if not st.total:  # only --minutes: fix the step count now, from the speed of dry steps
        _fix_total(run, st, budget, module)
    fn.total = st.total
    _sync_lr(scheduler, st.step)
    ddp = _wrap(env, module if module is not None else model, find_unused_parameters)
    stop = st.total if not stop_at else min(st.total, int(stop_at))
    bar = None
    if progress and env.rank == 0:
        from tqdm.auto import tqdm

        bar = tqdm(total=st.total, initial=st.step, desc=desc, unit="step", dynamic_ncols=True)
    if bar is not None:
        run.say = echo if echo is not None else bar.write
    if resumed and env.rank == 0 and st.step < stop:
        run.say(f"{desc}: resumed {run.last_pt} at step {st.step} of {st.total}")
    _loop(run, st, ddp, stop, bar, budget, eval_every, checkpoint_every_s, postfix)
    if bar is not None:
        bar.close()
    if env.rank == 0 and run.saved_at != st.step:
        _save(run, st)
    if env.rank == 0 and st.step < st.total:
        run.say(f"{desc}: stopped at step {st.step} of {st.total} (--stop-at); rerun with the same --out to go on")
    return st


@dataclass
class _Run:
    """What the parts of :func:`fit` share: the process, the model with its optimizer and schedule, where the
    run writes, the model's callables, what ``last.pt`` records beside the state, and where lines go."""

    env: Env
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    out: Path
    seed: int
    sample: Callable[[np.random.Generator], Any]
    loss: Callable[..., Any]
    validate: Callable[[], dict[str, float]]
    export: Callable[[LoopState], None]
    plot: Callable[[LoopState, Path], None]
    params: list[torch.nn.Parameter]
    clip: float
    signature: dict[str, Any] | None
    data_digest: str | None
    sig_text: str
    desc: str
    say: Callable[[str], Any]
    saved_at: int = -1  # the step of the last ``last.pt``

    @property
    def last_pt(self) -> Path:
        return self.out / "last.pt"


def _resume(run: _Run, st: LoopState, budget: Budget) -> None:
    """Load ``last.pt``, once :func:`~logogeo._resume_check.check_resume` finds it a state of this run, into the
    model, optimizer, scheduler, ``st`` and torch's RNG; an explicit ``budget.steps`` other than the recorded
    count wins."""
    saved = torch.load(run.last_pt, map_location="cpu", weights_only=True)
    check_resume(saved, run.last_pt, run.seed, run.signature, run.data_digest)
    run.model.load_state_dict(saved["model"])
    run.optimizer.load_state_dict(saved["optimizer"])
    if "scheduler" in saved:
        run.scheduler.load_state_dict(saved["scheduler"])
    st.step, st.total = int(saved["step"]), int(saved["total_steps"])
    st.history, st.vals = list(saved["history"]), list(saved["vals"])
    st.train_seconds = float(saved.get("train_seconds", 0.0))
    st.seconds_per_step = float(saved.get("seconds_per_step", 0.0))
    st.estimated = bool(saved.get("estimated", False))
    st.commits = list(saved.get("commits", []))
    if "torch_rng" in saved:
        torch.set_rng_state(saved["torch_rng"])
    cuda_rng = saved.get("cuda_rng")
    if run.env.device.type == "cuda" and cuda_rng and len(cuda_rng) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda_rng)
    if budget.steps and int(budget.steps) != st.total:  # an explicit step count wins (extends a finished run)
        if run.env.rank == 0:
            run.say(f"{run.desc}: --steps {budget.steps} replaces the run's {st.total} steps from step {st.step} on "
                    "(the learning-rate schedule re-spans)")
        st.total = int(budget.steps)
        st.estimated = False


def _fix_total(run: _Run, st: LoopState, budget: Budget, module: torch.nn.Module | None) -> None:
    """``--minutes`` alone: the run's step count from the speed of dry steps (every rank agrees on it);
    ConfigError without ``--minutes`` either."""
    from logogeo.config import ConfigError

    if not budget.minutes > 0:
        raise ConfigError("give the run's length: --steps N (or --minutes M to run the steps estimated to fit)")
    env = run.env
    per = _dry_speed(env, run.model, module, run.optimizer, run.params, run.sample, run.loss, run.seed,
                     budget.probe, run.clip)
    st.total = max(1, int(budget.minutes * 60.0 / (per * budget.margin)))
    if env.world > 1:  # every rank must agree on the schedule
        st.total = _broadcast_int(st.total, env)
    st.seconds_per_step, st.estimated = per, True
    if env.rank == 0:
        run.say(f"{run.desc}: --minutes {budget.minutes:g} -> the run is {st.total} steps (fixed now, recorded in "
                f"last.pt; measured {per:.4f} s/step on {budget.probe[0] - budget.probe[1]} dry steps, margin "
                f"{budget.margin:g})")


def _wrap(env: Env, module: torch.nn.Module, find_unused_parameters: bool) -> Any:
    """``module`` in DistributedDataParallel under torchrun (more than one process); itself otherwise."""
    if env.world <= 1:
        return module
    from torch.nn.parallel import DistributedDataParallel

    ids = [env.device.index] if env.device.type == "cuda" else None
    return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=find_unused_parameters)


def _loop(run: _Run, st: LoopState, ddp: Any, stop: int, bar: Any, budget: Budget, eval_every: int,
          checkpoint_every_s: float, postfix: Sequence[str]) -> None:
    """The steps from ``st.step`` to ``stop``: after the probe steps the speed estimate; on rank 0 a
    validation every ``eval_every`` steps and at the end, ``last.pt`` every ``checkpoint_every_s`` seconds
    and at the end or the stop."""
    env = run.env
    before = st.train_seconds
    t0 = t_ckpt = time.perf_counter()
    timed: list[float] = []
    while st.step < stop:
        ts = time.perf_counter()
        rec = _step(run, st, ddp)
        now = time.perf_counter()
        st.train_seconds = before + (now - t0)
        timed.append(now - ts)
        if len(timed) == budget.probe[0]:  # the estimate: never a stop
            st.seconds_per_step = float(np.median(timed[budget.probe[1]:]))
            if env.rank == 0:
                run.say(f"{run.desc}: " + estimate_text(st.seconds_per_step, st.total, st.step,
                                                        0.0 if st.estimated else budget.minutes))
        run.scheduler.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix({k: f"{rec[k]:.3f}" for k in postfix if k in rec}, refresh=False)
        done = st.step >= st.total
        if env.rank == 0 and (st.step % eval_every == 0 or done):
            _validation(run, st, bar)
        if env.rank == 0 and (time.perf_counter() - t_ckpt > checkpoint_every_s or done or st.step >= stop):
            _save(run, st)
            t_ckpt = time.perf_counter()


def _step(run: _Run, st: LoopState, ddp: Any) -> dict[str, Any]:
    """One optimizer step on the batch of ``default_rng([seed, step, rank])``; returns its record (also
    appended to ``st.history``)."""
    rng = np.random.default_rng([run.seed, st.step, run.env.rank])
    batch = run.sample(rng)
    with autocast(run.env.device):
        total, logs = run.loss(ddp, batch, rng)
    run.optimizer.zero_grad(set_to_none=True)
    total.backward()
    gn = torch.nn.utils.clip_grad_norm_(run.params, run.clip)
    run.optimizer.step()
    st.step += 1
    rec = {"step": st.step, **{k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in logs.items()},
           "grad_norm": float(gn), "lr": run.optimizer.param_groups[0]["lr"]}
    st.history.append(rec)
    return rec


def _validation(run: _Run, st: LoopState, bar: Any) -> None:
    """A validation: a line of ``metrics.jsonl``, the curves redrawn, the line under the progress bar."""
    v = {"step": st.step, "seconds": round(st.train_seconds, 1), **run.validate()}
    st.vals.append(v)
    with open(run.out / "metrics.jsonl", "a") as f:
        f.write(json.dumps(v) + "\n")
    run.plot(st, run.out / "curves.png")
    if bar is not None:
        bar.write(" ".join(f"{k}={x:.4g}" if isinstance(x, float) else f"{k}={x}" for k, x in v.items()))


def _save(run: _Run, st: LoopState) -> None:
    """``last.pt`` (written to a temporary file and renamed), then ``export(state)`` and the curves."""
    state = {"model": run.model.state_dict(), "optimizer": run.optimizer.state_dict(),
             "scheduler": run.scheduler.state_dict(), "step": st.step, "total_steps": st.total,
             "history": st.history, "vals": st.vals, "train_seconds": st.train_seconds, "seed": int(run.seed),
             "signature": run.sig_text, "data_digest": run.data_digest or "", "commits": list(st.commits),
             "seconds_per_step": float(st.seconds_per_step), "estimated": bool(st.estimated),
             "torch_rng": torch.get_rng_state()}
    if run.env.device.type == "cuda":
        state["cuda_rng"] = torch.cuda.get_rng_state_all()
    tmp = run.last_pt.with_name("last.pt.tmp")
    torch.save(state, tmp)
    os.replace(tmp, run.last_pt)
    run.export(st)
    run.plot(st, run.out / "curves.png")
    run.saved_at = st.step
