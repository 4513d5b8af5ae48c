"""The learned planning head shared by ``diffusion`` and ``logoplanner``: one implementation of both.

Everything after the planner-specific encoders lives here, top to bottom:

1. **Actions.** A plan is ``T`` action tokens ``(dx, dy, dtheta)``: the chassis motion over
   ``stride`` frames (10 Hz), in the chassis frame at the start of that token (the project's action
   convention, ``docs/conventions.md``), divided by :attr:`HeadConfig.action_scale` so that every
   component lies in ``[-1, 1]``. :func:`actions_to_poses` chains them into SE2 waypoints in the
   current chassis frame; :func:`poses_to_actions` is its inverse.
2. **Planning context** (:class:`QueryFuser`): ``state`` queries cross-attend to the state memory
   (the estimated pose history for ``diffusion``; the backbone's pose features for ``logoplanner``),
   ``geometry`` queries to the geometry memory (bird's-eye geometry tokens from the recent RGB-D
   frames; the backbone's point features), and with one goal token they go through a small
   self-attention decoder: the planning context ``(B, n_state + n_geometry + 1, C)``.
3. **Denoiser** (:class:`Denoiser`): a transformer decoder over the ``T`` noisy action tokens
   (self-attention, cross-attention to the context, MLP) with a sinusoidal diffusion-time
   embedding; it predicts the noise ``epsilon``. Training is DDPM on a cosine schedule
   (:class:`CosineSchedule`, Nichol & Dhariwal 2021) with ``diffusion_steps`` levels.
4. **Sampling** (:meth:`PlanningHead.sample`): deterministic DDIM with ``sample_steps`` (10)
   evenly spaced levels, the predicted clean sample clipped to ``[-1, 1]`` at every step
   (without the clip few-step sampling overshoots into implausible motions).
5. **Critic** (:class:`Critic`): the same decoder over a candidate's action tokens, mean-pooled to a
   logit; trained with binary cross-entropy on soft labels: expert trajectories and negatives
   (the expert rotated by a random yaw in +-60 degrees and re-smoothed, :func:`rotated_negatives`)
   labelled by how close they pass to obstacles (:func:`clearance_label`), the NavDP recipe.
6. **Selection** (:class:`LearnedPlanner`): ``samples`` (16) candidates ranked by the critic;
   when the best score is below ``min_score`` the planner turns in place towards the goal.

The nn modules (steps 2-5 and :class:`HeadConfig`) live in :mod:`planners._heads` and are
re-exported here.

Checkpoints (:func:`save_checkpoint`, :func:`load_checkpoint`) are safetensors files with the model
configuration as JSON metadata (``format = "logogeo-planner/1"``), no pickle.

torch is imported by this module, :mod:`planners._heads` and the two planner modules only.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from logogeo.checkpoint import read_metadata, save_state_dict
from logogeo.config import check_min
from logogeo.lie.matrix import xytheta_act, xytheta_between, xytheta_compose
from planners._heads import (
    Block,
    CosineSchedule,
    Critic,
    Denoiser,
    HeadConfig,
    PlanningHead,
    QueryFuser,
    _chain,  # noqa: F401  (re-exported: planners/train.py and the tests use it)
)
from planners.base import BasePlanner, Plan, PlannerConfig, PlanStatus

__all__ = [
    "HeadConfig", "CosineSchedule", "Block", "QueryFuser", "Denoiser", "Critic", "PlanningHead",
    "actions_to_poses", "poses_to_actions", "rotated_negatives", "clearance_label", "LearnedConfig",
    "LearnedPlanner", "save_checkpoint", "load_checkpoint", "read_metadata", "FORMAT", "CHECKPOINTS",
    "goal_token_features", "pose_token_features", "Pending", "sample_pending",
]

FORMAT = "logogeo-planner/1"
CHECKPOINTS = Path(__file__).with_name("checkpoints")
"""Folder of the shipped checkpoints (``diffusion.safetensors``, ``logoplanner.safetensors``)."""


# ====================================================================================== actions (numpy)
def actions_to_poses(actions: np.ndarray) -> np.ndarray:
    """Chain ``(..., T, 3)`` actions (metres, radians) into ``(..., T + 1, 3)`` SE2 poses from the origin
    (:func:`logogeo.lie.matrix.xytheta_compose`, token by token)."""
    a = np.asarray(actions, dtype=np.float64)
    out = np.zeros(a.shape[:-2] + (a.shape[-2] + 1, 3))
    for k in range(a.shape[-2]):
        out[..., k + 1, :] = xytheta_compose(out[..., k, :], a[..., k, :])
    return out


def poses_to_actions(poses: np.ndarray) -> np.ndarray:
    """Inverse of :func:`actions_to_poses`: ``(..., T + 1, 3)`` poses -> ``(..., T, 3)`` per-token motions
    in the chassis frame at the start of each token (:func:`logogeo.lie.matrix.xytheta_between`)."""
    p = np.asarray(poses, dtype=np.float64)
    return xytheta_between(p[..., :-1, :], p[..., 1:, :])


def rotated_negatives(actions: np.ndarray, rng: np.random.Generator, n: int,
                      max_yaw: float = math.radians(60.0)) -> np.ndarray:
    """``n`` negatives of an expert plan ``(T, 3)``: rotated by a random yaw and re-smoothed (NavDP).

    The yaw ``delta`` (uniform in ``+-max_yaw``, at least 10 degrees) is ramped in along the path
    (waypoint ``k`` is rotated about the robot by ``delta * min(1, 2k / T)``), so the negative leaves
    the robot smoothly; headings are re-derived from the path tangent.
    """
    P = actions_to_poses(actions)  # (T+1, 3)
    T = len(actions)
    out = np.empty((n, T, 3))
    for i in range(n):
        d = float(rng.uniform(math.radians(10.0), max_yaw)) * (1.0 if rng.random() < 0.5 else -1.0)
        ang = d * np.minimum(1.0, 2.0 * np.arange(T + 1) / max(T, 1))
        zero = np.zeros_like(ang)
        xy = xytheta_act(np.stack([zero, zero, ang], -1), P[:, :2])  # rotated about the robot
        step = np.diff(xy, axis=0)
        moving = np.linalg.norm(step, axis=1) > 1e-3
        th = P[:, 2] + ang
        tang = np.arctan2(step[:, 1], step[:, 0])
        th[1:] = np.where(moving, tang, th[1:])
        out[i] = poses_to_actions(np.concatenate([xy, th[:, None]], -1))
    return out


def clearance_label(clearance_m: np.ndarray, robot_radius: float = 0.25, margin: float = 0.3) -> np.ndarray:
    """Soft critic label in ``[0, 1]`` from the smallest obstacle clearance (metres, from the robot's
    centre) along a trajectory: 0 at contact (``<= robot_radius``), 1 beyond ``robot_radius + margin``."""
    return np.clip((np.asarray(clearance_m, float) - robot_radius) / margin, 0.0, 1.0)


def goal_token_features(goal: np.ndarray, scale: float) -> np.ndarray:
    """``(..., 2)`` goal in the current chassis frame -> ``(..., 5)``: ``(x, y) / scale``, unit bearing,
    ``log1p(distance)``."""
    g = np.asarray(goal, dtype=np.float64)
    d = np.linalg.norm(g, axis=-1, keepdims=True)
    u = g / np.maximum(d, 1e-6)
    return np.concatenate([np.clip(g / scale, -3.0, 3.0), u, np.log1p(d)], -1).astype(np.float32)


def pose_token_features(poses: np.ndarray) -> np.ndarray:
    """``(..., 3)`` SE2 poses -> ``(..., 4)``: ``(x, y, cos theta, sin theta)`` (x, y in metres)."""
    p = np.asarray(poses, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 1], np.cos(p[..., 2]), np.sin(p[..., 2])], -1).astype(np.float32)


# ====================================================================================== checkpoints
def save_checkpoint(model: nn.Module, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write ``model``'s state dict as safetensors (atomically) with JSON ``metadata`` (+ ``format``)."""
    return save_state_dict(model, path, {"format": FORMAT, **metadata})


def load_checkpoint(path: str | os.PathLike[str], variant: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """``(state dict, metadata)`` of a planner checkpoint; checks format and variant, and (through
    :func:`logogeo.checkpoint.load_state_dict`) the tensors' digest and that they are finite."""
    from logogeo.checkpoint import load_state_dict

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {variant} planner checkpoint at {path}; train one with "
                                f"`logogeo train planner --variant {variant}`")
    meta = read_metadata(path)
    if meta.get("format") != FORMAT or meta.get("variant") != variant:
        raise ValueError(f"{path} is not a logogeo {variant!r} planner checkpoint "
                         f"(format {meta.get('format')!r}, variant {meta.get('variant')!r})")
    state, _ = load_state_dict(path)
    return state, meta


# ====================================================================================== the planner skeleton
@dataclass
class LearnedConfig(PlannerConfig):
    """Options shared by the learned planners.

    Attributes:
        checkpoint: a ``.safetensors`` checkpoint; empty = the one shipped in ``planners/checkpoints``.
        samples: candidate plans sampled per step (ranked by the critic). 16.
        sample_steps: DDIM steps (0 = the checkpoint's, 10).
        min_score: when the best critic score is below this, turn in place towards the goal. 0.15.
        goal_weight: tie-break among candidates: ``score + goal_weight * progress`` where progress is
            the reduction of the distance to the goal, per metre of horizon. 0.1.
        threads: torch CPU threads (0 = leave torch's setting). 1.
        device: where the model runs: ``"auto"`` (the first CUDA device when torch sees one, else the
            CPU), ``"cpu"``, ``"cuda"`` or ``"cuda:N"`` (:mod:`logogeo.device`, the rule the
            implicit localizer follows too). The inputs are built on the CPU and moved there; the
            sampling noise is drawn on the CPU from the episode's seeded generator and then moved, so a
            plan depends on the device only through float rounding; plans come back as CPU numpy
            arrays. A CUDA device torch does not see is a ConfigError (when the planner is made)
            naming the option and the available devices. ``"auto"``.
        seed: seed of the sampling noise (reset per episode).
        turn_step: heading step of a turn-in-place plan, radians. 0.3.
        arrive_radius: the policy's own stop (metres; 0 = off): when the goal in the current frame is within
            this radius and the chosen plan travels at most ``arrive_plan`` metres, the plan is REACHED. Near
            the goal the expert's plans shrink to nothing, and so do the policy's; with a goal estimate a
            few decimetres off (a learned planner's own odometry, a drifting localizer) the plan then
            collapses before ``goal_tolerance`` is reached and the robot creeps about the goal without ever
            standing still (the stop rule's standstill needs ``|v| < 0.02`` m/s, the controller's
            ``min_speed`` is 0.05). The radius stays inside the benchmark's 1 m success radius. 0.5, chosen
            on the val split (docs/planners.md, "The policy's own stop").
        arrive_plan: the plan length (metres, along its waypoints) below which a plan near the goal counts
            as the policy's stop. 0.1.
    """

    checkpoint: str = ""
    samples: int = 16
    sample_steps: int = 0
    min_score: float = 0.15
    goal_weight: float = 0.1
    threads: int = 1
    seed: int = 0
    turn_step: float = 0.3
    device: str = "auto"
    arrive_radius: float = 0.5
    arrive_plan: float = 0.1

    def validate(self) -> None:
        from logogeo.device import check_device

        super().validate()
        check_min(self, 1, "samples")
        check_min(self, 0, "sample_steps", "threads", "arrive_radius", "arrive_plan")
        check_device(self.device, "learned planner")


class LearnedPlanner(BasePlanner):
    """Shared skeleton of ``diffusion`` and ``logoplanner``: sample, rank, fall back to turning in place.

    A subclass builds ``self.model`` (with a ``head: PlanningHead``) and implements
    :meth:`_context` returning the planning context ``(1, L, C)`` for this frame (or None when it
    cannot plan, e.g. no depth).
    """

    variant = "?"

    @classmethod
    def weights_file(cls, config: dict[str, Any]) -> Path:
        """The checkpoint that ``config`` loads (its ``checkpoint``, else the shipped one)."""
        return Path(config.get("checkpoint") or CHECKPOINTS / f"{cls.variant}.safetensors")

    def _load(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        c: LearnedConfig = self.config  # type: ignore[assignment]
        if c.threads > 0:
            torch.set_num_threads(c.threads)
        return load_checkpoint(self.weights_file({"checkpoint": c.checkpoint}), self.variant)

    def _load_model(self, build: Callable[[dict[str, Any]], nn.Module]) -> None:
        """Set ``self.meta`` to the checkpoint's metadata and ``self.model`` to ``build(metadata)`` with the
        checkpoint's weights (strict: every state-dict name must match), in eval mode."""
        from logogeo.device import resolve_device

        c: LearnedConfig = self.config  # type: ignore[assignment]
        self.device = resolve_device(c.device, self.variant)
        state, meta = self._load()
        self.meta = meta
        self.model = build(meta)
        self.model.load_state_dict(state, strict=True)
        self.model.to(self.device).eval()

    def _reset(self) -> None:
        c: LearnedConfig = self.config  # type: ignore[assignment]
        self._gen = torch.Generator().manual_seed(int(c.seed))

    def _context(self, frame: Any, estimate: Any, goal: np.ndarray) -> torch.Tensor | None:  # pragma: no cover
        raise NotImplementedError

    def _select(self, context: torch.Tensor, goal: np.ndarray, info: dict[str, Any]) -> Plan:
        """Sample, score and rank the candidates of one context ``(1, L, C)`` (with this episode's generator)."""
        c: LearnedConfig = self.config  # type: ignore[assignment]
        head: PlanningHead = self.model.head  # type: ignore[attr-defined]
        a = head.sample(context, c.samples, c.sample_steps or None, generator=self._gen)
        return self._rank(a, head.score(context, a), goal, info)

    def _rank(self, a: torch.Tensor, scores_t: torch.Tensor, goal: np.ndarray, info: dict[str, Any]) -> Plan:
        """The plan from sampled normalised actions ``(n, T, 3)`` and their critic scores ``(n,)``."""
        c: LearnedConfig = self.config  # type: ignore[assignment]
        hc = self.model.head.cfg  # type: ignore[attr-defined]
        scores = scores_t.cpu().numpy().astype(np.float64)
        acts = a.cpu().numpy().astype(np.float64) * np.asarray(hc.action_scale)
        poses = actions_to_poses(acts)  # (n, T+1, 3)
        d0 = float(np.hypot(*goal))
        progress = (d0 - np.hypot(poses[:, -1, 0] - goal[0], poses[:, -1, 1] - goal[1])) / max(
            hc.horizon * hc.stride * 0.05, 1e-6)
        rank = scores + c.goal_weight * progress
        best = int(np.argmax(rank))
        info.update({"best_score": float(scores[best]), "mean_score": float(scores.mean())})
        if scores[best] < c.min_score:
            return self._turn_in_place(goal, poses, scores, info)
        wp = poses[best].copy()
        wp = _trim_at_goal(wp, goal, c.goal_tolerance)
        if d0 <= c.arrive_radius and _plan_length(wp) <= c.arrive_plan:
            info["reason"] = "arrived: the goal within arrive_radius and the chosen plan within arrive_plan"
            return Plan(np.zeros((1, 3)), candidates=poses, scores=scores, status=PlanStatus.REACHED, cost=0.0,
                        info=info)
        return Plan(wp, candidates=poses, scores=scores, status=PlanStatus.OK, cost=float(-rank[best]), info=info)

    def _turn_in_place(self, goal: np.ndarray, candidates: np.ndarray, scores: np.ndarray,
                       info: dict[str, Any]) -> Plan:
        c: LearnedConfig = self.config  # type: ignore[assignment]
        sign = 1.0 if math.atan2(goal[1], goal[0]) >= 0 else -1.0
        th = sign * c.turn_step * np.arange(6)
        info["reason"] = "every candidate scored below min_score: turning in place"
        return Plan(np.stack([np.zeros(6), np.zeros(6), th], -1), candidates=candidates, scores=scores,
                    status=PlanStatus.NO_PATH, info=info)

    def _plan(self, frame: Any, estimate: Any, goal: np.ndarray) -> Plan:
        info: dict[str, Any] = {}
        with torch.inference_mode():
            ctx = self._context(frame, estimate, goal)
            if ctx is None:
                return self._turn_in_place(goal, np.zeros((0, 0, 3)), np.zeros(0), {"reason": "no context"})
            return self._select(ctx, goal, info)

    # ---------------------------------------------------------------- batched planning (eval.batched)
    def plan_one(self, frame: Any, estimate: Any) -> Plan:
        """:meth:`plan_begin`, this episode's own sampling and :meth:`plan_end`: the one-episode plan."""
        import time

        t0 = time.perf_counter()
        p = self.plan_begin(frame, estimate)
        if isinstance(p, Pending):
            c: LearnedConfig = self.config  # type: ignore[assignment]
            head: PlanningHead = self.model.head  # type: ignore[attr-defined]
            with torch.inference_mode():
                a = head.sample(p.context, c.samples, c.sample_steps or None, generator=self._gen)
                p = self.plan_end(p, a, head.score(p.context, a))
        p.seconds = time.perf_counter() - t0
        return p

    def plan_begin(self, frame: Any, estimate: Any) -> Plan | Pending:
        """The first half of :meth:`plan` for a batch: everything up to the planning context. Returns the
        finished Plan when no sampling is needed (no pose, goal reached, no context), else a :class:`Pending`
        that :func:`plan_batch` samples with the other episodes' contexts and :meth:`plan_end` finishes."""
        import time

        t0 = time.perf_counter()
        goal, p = self._begin_step(frame, estimate)
        if p is None:
            with torch.inference_mode():
                ctx = self._context(frame, estimate, goal)
            if ctx is not None:
                return Pending(self, ctx, goal, {}, time.perf_counter() - t0)
            p = self._turn_in_place(goal, np.zeros((0, 0, 3)), np.zeros(0), {"reason": "no context"})
            p.goal = goal
        p.seconds = time.perf_counter() - t0
        return p

    def plan_end(self, pending: Pending, actions: torch.Tensor, scores: torch.Tensor) -> Plan:
        """The second half: rank this episode's sampled ``actions (n, T, 3)`` by their ``scores (n,)``."""
        import time

        t0 = time.perf_counter()
        p = self._rank(actions, scores, pending.goal, pending.info)
        p.goal = pending.goal
        p.seconds = pending.seconds + time.perf_counter() - t0
        return p

    @staticmethod
    def plan_batch(planners: Sequence[LearnedPlanner], frames: Sequence[Any],
                   estimates: Sequence[Any]) -> list[Plan | BaseException]:
        """:meth:`plan` of many episodes (each planner instance holds one episode's state) with one batched
        sampling and critic forward per model: see :func:`sample_pending`. An episode that raises gets its
        exception in its place (the others go on); each plan's ``seconds`` is its own work plus its share
        of the batched forward."""
        out: list[Plan | BaseException | Pending] = []
        for p, f, e in zip(planners, frames, estimates):
            try:
                out.append(p.plan_begin(f, e))
            except Exception as exc:
                out.append(exc)
        pend = [i for i, r in enumerate(out) if isinstance(r, Pending)]
        by_model: dict[int, list[int]] = {}
        for i in pend:
            by_model.setdefault(id(planners[i].model.head), []).append(i)  # type: ignore[attr-defined]
        for idx in by_model.values():
            try:
                done = sample_pending([out[i] for i in idx])  # type: ignore[misc]
            except Exception as exc:
                done = [exc] * len(idx)
            for i, r in zip(idx, done):
                out[i] = r
        return out  # type: ignore[return-value]


@dataclass
class Pending:
    """A planning step waiting for its samples: the planner, its context ``(1, L, C)``, the goal in the
    current frame, the plan's info and the seconds spent so far."""

    planner: LearnedPlanner
    context: torch.Tensor
    goal: np.ndarray
    info: dict[str, Any]
    seconds: float


def sample_pending(pending: Sequence[Pending]) -> list[Plan | BaseException]:
    """Sample and score the candidates of many episodes that share one model in one forward of
    ``B x samples`` rows (:meth:`PlanningHead.sample_batch` with one generator per episode: each episode's noise
    is drawn from its own generator, as in the one-episode loop, whatever the batch holds), then finish
    each plan. The forward's time is shared equally among the episodes."""
    import time

    t0 = time.perf_counter()
    p0 = pending[0].planner
    c: LearnedConfig = p0.config  # type: ignore[assignment]
    head: PlanningHead = p0.model.head  # type: ignore[attr-defined]
    n = c.samples
    if any(q.planner.config.samples != n or (q.planner.config.sample_steps or 0) != (c.sample_steps or 0)
           for q in pending):
        raise ValueError("one batched forward needs the same samples and sample_steps for every episode")
    ctx = torch.cat([q.context for q in pending])
    with torch.inference_mode():
        a = head.sample_batch(ctx, n, c.sample_steps or None, generators=[q.planner._gen for q in pending])
        s = head.score(ctx, a)
    share = (time.perf_counter() - t0) / len(pending)
    out: list[Plan | BaseException] = []
    for i, q in enumerate(pending):
        q.seconds += share
        try:
            out.append(q.planner.plan_end(q, a[i * n:(i + 1) * n], s[i * n:(i + 1) * n]))
        except Exception as exc:
            out.append(exc)
    return out


def _plan_length(wp: np.ndarray) -> float:
    """Length of a plan's path (metres): from the robot at the origin through its waypoints."""
    xy = np.concatenate([np.zeros((1, 2)), np.asarray(wp, dtype=np.float64)[:, :2]])
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def _trim_at_goal(wp: np.ndarray, goal: np.ndarray, tol: float) -> np.ndarray:
    """Cut the plan at the waypoint closest to the goal when it passes within ``tol`` of it."""
    d = np.hypot(wp[:, 0] - goal[0], wp[:, 1] - goal[1])
    i = int(np.argmin(d))
    if d[i] <= tol and i >= 1:
        return wp[: i + 1]
    return wp
