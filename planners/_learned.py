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

Checkpoints (:func:`save_checkpoint`, :func:`load_checkpoint`) are safetensors files with the model
configuration as JSON metadata (``format = "logogeo-planner/1"``), no pickle.

torch is imported by this module (and the two planner modules) only.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from logogeo.checkpoint import read_metadata, save_state_dict
from planners.base import BasePlanner, ConfigError, Plan, PlannerConfig, PlanStatus

__all__ = [
    "HeadConfig", "CosineSchedule", "Block", "QueryFuser", "Denoiser", "Critic", "PlanningHead",
    "actions_to_poses", "poses_to_actions", "rotated_negatives", "clearance_label", "LearnedConfig",
    "LearnedPlanner", "save_checkpoint", "load_checkpoint", "read_metadata", "FORMAT", "CHECKPOINTS",
    "goal_token_features", "pose_token_features",
]

FORMAT = "logogeo-planner/1"
CHECKPOINTS = Path(__file__).with_name("checkpoints")
"""Folder of the shipped checkpoints (``diffusion.safetensors``, ``logoplanner.safetensors``)."""


# ====================================================================================== config
@dataclass(frozen=True)
class HeadConfig:
    """Size of the planning head (stored in every checkpoint as JSON).

    Attributes:
        dim: token width ``C``. heads: attention heads.
        fuse_layers, denoise_layers, critic_layers: decoder depths.
        n_state, n_geometry: numbers of state and geometry queries.
        horizon: action tokens ``T``; stride: frames (at 10 Hz) per token.
        action_scale: ``(dx, dy, dtheta)`` that map to 1 (metres, metres, radians per token).
        diffusion_steps: DDPM noise levels of training; sample_steps: DDIM steps at inference.
        goal_scale: metres that map to 1 in the goal embedding.
    """

    dim: int = 64
    heads: int = 4
    fuse_layers: int = 1
    denoise_layers: int = 2
    critic_layers: int = 1
    n_state: int = 4
    n_geometry: int = 8
    horizon: int = 8
    stride: int = 4
    action_scale: tuple[float, float, float] = (0.25, 0.05, 0.25)
    diffusion_steps: int = 100
    sample_steps: int = 10
    goal_scale: float = 5.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HeadConfig:
        names = {f.name for f in fields(cls)}
        d = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
        return cls(**d)


# ====================================================================================== actions (numpy)
def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def actions_to_poses(actions: np.ndarray) -> np.ndarray:
    """Chain ``(..., T, 3)`` actions (metres, radians) into ``(..., T + 1, 3)`` SE2 poses from the origin."""
    a = np.asarray(actions, dtype=np.float64)
    out = np.zeros(a.shape[:-2] + (a.shape[-2] + 1, 3))
    x = np.zeros(a.shape[:-2])
    y = np.zeros(a.shape[:-2])
    th = np.zeros(a.shape[:-2])
    for k in range(a.shape[-2]):
        c, s = np.cos(th), np.sin(th)
        x = x + c * a[..., k, 0] - s * a[..., k, 1]
        y = y + s * a[..., k, 0] + c * a[..., k, 1]
        th = th + a[..., k, 2]
        out[..., k + 1, 0], out[..., k + 1, 1], out[..., k + 1, 2] = x, y, th
    out[..., 2] = _wrap(out[..., 2])
    return out


def poses_to_actions(poses: np.ndarray) -> np.ndarray:
    """Inverse of :func:`actions_to_poses`: ``(..., T + 1, 3)`` poses -> ``(..., T, 3)`` per-token motions
    in the chassis frame at the start of each token."""
    p = np.asarray(poses, dtype=np.float64)
    a, b = p[..., :-1, :], p[..., 1:, :]
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(b[..., 2] - a[..., 2])], axis=-1)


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
        c, s = np.cos(ang), np.sin(ang)
        xy = np.stack([c * P[:, 0] - s * P[:, 1], s * P[:, 0] + c * P[:, 1]], -1)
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


# ====================================================================================== schedule
class CosineSchedule:
    """The cosine noise schedule: ``alpha_bar(t) = cos^2(((t / K) + s) / (1 + s) * pi / 2)``, s = 0.008."""

    def __init__(self, steps: int, s: float = 0.008) -> None:
        self.steps = steps
        t = torch.arange(steps + 1, dtype=torch.float64) / steps
        f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
        ab = (f / f[0]).clamp(1e-5, 1.0)
        betas = (1 - ab[1:] / ab[:-1]).clamp(max=0.999)
        self.alpha_bar = torch.cumprod(1 - betas, 0).float()  # (K,) level k = 0..K-1

    def add_noise(self, x0: torch.Tensor, k: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        ab = self.alpha_bar.to(x0.device)[k].view(-1, *([1] * (x0.dim() - 1)))
        return ab.sqrt() * x0 + (1 - ab).sqrt() * eps

    def ddim_levels(self, n: int) -> list[int]:
        """``n`` levels from the noisiest down to 0, evenly spaced."""
        return sorted({int(round(v)) for v in np.linspace(self.steps - 1, 0, n)}, reverse=True)


# ====================================================================================== modules
class Block(nn.Module):
    """Pre-norm decoder block: self-attention (optional), cross-attention to a memory (optional), MLP."""

    def __init__(self, dim: int, heads: int, self_attn: bool = True, cross: bool = True, mlp_ratio: float = 2.0) -> None:
        super().__init__()
        self.heads = heads
        self.self_attn = self_attn
        self.cross = cross
        if self_attn:
            self.n1 = nn.LayerNorm(dim)
            self.qkv = nn.Linear(dim, 3 * dim)
            self.o1 = nn.Linear(dim, dim)
        if cross:
            self.n2 = nn.LayerNorm(dim)
            self.nm = nn.LayerNorm(dim)
            self.q = nn.Linear(dim, dim)
            self.kv = nn.Linear(dim, 2 * dim)
            self.o2 = nn.Linear(dim, dim)
        self.n3 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, int(dim * mlp_ratio)), nn.GELU(), nn.Linear(int(dim * mlp_ratio), dim))

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C = x.shape
        return x.view(B, T, self.heads, C // self.heads).transpose(1, 2)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        B, T, C = x.shape
        if self.self_attn:
            q, k, v = self.qkv(self.n1(x)).chunk(3, dim=-1)
            a = F.scaled_dot_product_attention(self._split(q), self._split(k), self._split(v))
            x = x + self.o1(a.transpose(1, 2).reshape(B, T, C))
        if self.cross and memory is not None:
            q = self.q(self.n2(x))
            k, v = self.kv(self.nm(memory)).chunk(2, dim=-1)
            if k.shape[0] != B:  # one memory shared by all samples
                k, v = k.expand(B, -1, -1), v.expand(B, -1, -1)
            a = F.scaled_dot_product_attention(self._split(q), self._split(k), self._split(v))
            x = x + self.o2(a.transpose(1, 2).reshape(B, T, C))
        return x + self.mlp(self.n3(x))


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.GELU(), nn.Linear(h, o))


class QueryFuser(nn.Module):
    """State and geometry queries cross-attend to their memories; with the goal token they are fused by
    a small self-attention decoder into the planning context ``(B, n_state + n_geometry + 1, C)``."""

    def __init__(self, cfg: HeadConfig) -> None:
        super().__init__()
        C = cfg.dim
        self.state_q = nn.Parameter(torch.randn(cfg.n_state, C) * 0.02)
        self.geom_q = nn.Parameter(torch.randn(cfg.n_geometry, C) * 0.02)
        self.state_attn = Block(C, cfg.heads, self_attn=False)
        self.geom_attn = Block(C, cfg.heads, self_attn=False)
        self.goal = _mlp(5, C, C)
        self.type_embed = nn.Parameter(torch.randn(3, C) * 0.02)
        self.fuse = nn.ModuleList([Block(C, cfg.heads, cross=False) for _ in range(cfg.fuse_layers)])
        self.norm = nn.LayerNorm(C)

    def forward(self, state_memory: torch.Tensor, geometry_memory: torch.Tensor, goal_feat: torch.Tensor) -> torch.Tensor:
        B = goal_feat.shape[0]
        s = self.state_attn(self.state_q.expand(B, -1, -1), state_memory) + self.type_embed[0]
        g = self.geom_attn(self.geom_q.expand(B, -1, -1), geometry_memory) + self.type_embed[1]
        goal = self.goal(goal_feat)[:, None] + self.type_embed[2]
        x = torch.cat([s, g, goal], dim=1)
        for blk in self.fuse:
            x = blk(x)
        return self.norm(x)


def _time_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    half = dim // 2
    freqs = torch.exp(-math.log(1000.0) * torch.arange(half, dtype=torch.float32, device=k.device) / half)
    a = k.float()[:, None] * freqs[None]
    return torch.cat([a.sin(), a.cos()], dim=-1)


class Denoiser(nn.Module):
    """Transformer decoder over ``T`` noisy action tokens; predicts the noise."""

    def __init__(self, cfg: HeadConfig) -> None:
        super().__init__()
        C = cfg.dim
        self.dim = C
        self.inp = nn.Linear(3, C)
        self.pos = nn.Parameter(torch.randn(cfg.horizon, C) * 0.02)
        self.time = _mlp(C, C, C)
        self.blocks = nn.ModuleList([Block(C, cfg.heads) for _ in range(cfg.denoise_layers)])
        self.norm = nn.LayerNorm(C)
        self.out = nn.Linear(C, 3)

    def forward(self, x: torch.Tensor, k: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        h = self.inp(x) + self.pos + self.time(_time_embedding(k, self.dim))[:, None]
        for blk in self.blocks:
            h = blk(h, context)
        return self.out(self.norm(h))


class Critic(nn.Module):
    """Scores a candidate plan (normalised action tokens) against the planning context: a logit."""

    def __init__(self, cfg: HeadConfig) -> None:
        super().__init__()
        C = cfg.dim
        self.inp = _mlp(3 + 4, C, C)  # the token's action and the waypoint it reaches (x, y, cos, sin)
        self.pos = nn.Parameter(torch.randn(cfg.horizon, C) * 0.02)
        self.blocks = nn.ModuleList([Block(C, cfg.heads) for _ in range(cfg.critic_layers)])
        self.norm = nn.LayerNorm(C)
        self.out = _mlp(C, C, 1)
        self.register_buffer("scale", torch.tensor(cfg.action_scale, dtype=torch.float32))

    def forward(self, a_norm: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        wp = _chain(a_norm * self.scale)  # (B, T, 3) waypoint reached by each token
        feat = torch.cat([a_norm, wp[..., :2], wp[..., 2:].cos(), wp[..., 2:].sin()], dim=-1)
        h = self.inp(feat) + self.pos
        for blk in self.blocks:
            h = blk(h, context)
        return self.out(self.norm(h).mean(dim=1)).squeeze(-1)


def _chain(a: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`actions_to_poses` without the origin: ``(B, T, 3)`` -> ``(B, T, 3)``."""
    th = torch.cumsum(a[..., 2], dim=-1)
    th0 = th - a[..., 2]
    c, s = th0.cos(), th0.sin()
    x = torch.cumsum(c * a[..., 0] - s * a[..., 1], dim=-1)
    y = torch.cumsum(s * a[..., 0] + c * a[..., 1], dim=-1)
    return torch.stack([x, y, th], dim=-1)


class PlanningHead(nn.Module):
    """Planning context + denoiser + critic (the part ``diffusion`` and ``logoplanner`` share)."""

    def __init__(self, cfg: HeadConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.fuser = QueryFuser(cfg)
        self.denoiser = Denoiser(cfg)
        self.critic = Critic(cfg)
        self.schedule = CosineSchedule(cfg.diffusion_steps)

    def context(self, state_memory: torch.Tensor, geometry_memory: torch.Tensor, goal_feat: torch.Tensor) -> torch.Tensor:
        return self.fuser(state_memory, geometry_memory, goal_feat)

    def losses(self, context: torch.Tensor, actions: torch.Tensor, candidates: torch.Tensor | None = None,
               labels: torch.Tensor | None = None, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """DDPM loss on normalised expert ``actions (B, T, 3)``; critic BCE on ``candidates (B, M, T, 3)``
        (normalised) with soft ``labels (B, M)``."""
        B = actions.shape[0]
        k = torch.randint(0, self.cfg.diffusion_steps, (B,), generator=generator)
        eps = torch.randn(actions.shape, generator=generator)
        xt = self.schedule.add_noise(actions, k, eps)
        out = {"diffusion": F.mse_loss(self.denoiser(xt, k, context), eps)}
        if candidates is not None and labels is not None:
            M = candidates.shape[1]
            ctx = context.repeat_interleave(M, dim=0)
            logits = self.critic(candidates.reshape(B * M, *candidates.shape[2:]), ctx)
            out["critic"] = F.binary_cross_entropy_with_logits(logits, labels.reshape(-1))
        return out

    @torch.no_grad()
    def sample(self, context: torch.Tensor, n: int, steps: int | None = None,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """``n`` plans for one context ``(1, L, C)`` by DDIM (eta 0) with the clean sample clipped;
        returns normalised actions ``(n, T, 3)``."""
        cfg = self.cfg
        ab = self.schedule.alpha_bar
        x = torch.randn((n, cfg.horizon, 3), generator=generator)
        levels = self.schedule.ddim_levels(steps or cfg.sample_steps)
        for i, k in enumerate(levels):
            kk = torch.full((n,), k, dtype=torch.long)
            eps = self.denoiser(x, kk, context)
            a = ab[k]
            x0 = ((x - (1 - a).sqrt() * eps) / a.sqrt()).clamp(-1.0, 1.0)
            if i + 1 == len(levels):
                x = x0
                break
            a_next = ab[levels[i + 1]]
            eps = (x - a.sqrt() * x0) / (1 - a).sqrt()  # consistent with the clipped x0
            x = a_next.sqrt() * x0 + (1 - a_next).sqrt() * eps
        return x

    @torch.no_grad()
    def score(self, context: torch.Tensor, a_norm: torch.Tensor) -> torch.Tensor:
        """Critic probabilities ``(n,)`` of normalised plans ``(n, T, 3)`` for one context."""
        return torch.sigmoid(self.critic(a_norm, context.expand(a_norm.shape[0], -1, -1)))


# ====================================================================================== checkpoints
def save_checkpoint(model: nn.Module, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write ``model``'s state dict as safetensors (atomically) with JSON ``metadata`` (+ ``format``)."""
    return save_state_dict(model, path, {"format": FORMAT, **metadata})


def load_checkpoint(path: str | os.PathLike[str], variant: str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """``(state dict, metadata)`` of a planner checkpoint; checks format and variant."""
    from safetensors.torch import load_file

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no {variant} planner checkpoint at {path}; train one with "
                                f"`logogeo train planner --variant {variant}`")
    meta = read_metadata(path)
    if meta.get("format") != FORMAT or meta.get("variant") != variant:
        raise ValueError(f"{path} is not a logogeo {variant!r} planner checkpoint "
                         f"(format {meta.get('format')!r}, variant {meta.get('variant')!r})")
    return load_file(str(path)), meta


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
        seed: seed of the sampling noise (reset per episode).
        turn_step: heading step of a turn-in-place plan, radians. 0.3.
    """

    checkpoint: str = ""
    samples: int = 16
    sample_steps: int = 0
    min_score: float = 0.15
    goal_weight: float = 0.1
    threads: int = 1
    seed: int = 0
    turn_step: float = 0.3

    def validate(self) -> None:
        super().validate()
        if self.samples < 1:
            raise ConfigError(f"samples must be >= 1, got {self.samples}")
        if self.sample_steps < 0 or self.threads < 0:
            raise ConfigError("sample_steps and threads must be >= 0")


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

    def _reset(self) -> None:
        c: LearnedConfig = self.config  # type: ignore[assignment]
        self._gen = torch.Generator().manual_seed(int(c.seed))

    def _context(self, frame: Any, estimate: Any, goal: np.ndarray) -> torch.Tensor | None:  # pragma: no cover
        raise NotImplementedError

    def _select(self, context: torch.Tensor, goal: np.ndarray, info: dict[str, Any]) -> Plan:
        c: LearnedConfig = self.config  # type: ignore[assignment]
        head: PlanningHead = self.model.head  # type: ignore[attr-defined]
        hc = head.cfg
        a = head.sample(context, c.samples, c.sample_steps or None, generator=self._gen)
        scores = head.score(context, a).numpy().astype(np.float64)
        acts = a.numpy().astype(np.float64) * np.asarray(hc.action_scale)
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


def _trim_at_goal(wp: np.ndarray, goal: np.ndarray, tol: float) -> np.ndarray:
    """Cut the plan at the waypoint closest to the goal when it passes within ``tol`` of it."""
    d = np.hypot(wp[:, 0] - goal[0], wp[:, 1] - goal[1])
    i = int(np.argmin(d))
    if d[i] <= tol and i >= 1:
        return wp[: i + 1]
    return wp
