"""The nn modules of the learned planning head shared by ``diffusion`` and ``logoplanner``.

:class:`HeadConfig` (its size, stored in every checkpoint), the cosine noise schedule, the decoder
:class:`Block`, the planning-context :class:`QueryFuser`, the :class:`Denoiser`, the :class:`Critic`
and the :class:`PlanningHead` that holds the last three. The attribute names are the state-dict keys
of the shipped checkpoints: renaming one breaks loading. The planner skeleton, the action algebra and
the checkpoint files are in :mod:`planners._learned` (which re-exports everything here).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from logogeo.lie.matrix import xytheta_act

__all__ = ["HeadConfig", "CosineSchedule", "Block", "QueryFuser", "Denoiser", "Critic", "PlanningHead"]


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

    def __init__(self, dim: int, heads: int, self_attn: bool = True, cross: bool = True,
                 mlp_ratio: float = 2.0) -> None:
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

    def memory_kv(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cross-attention keys and values of ``memory (M, L, C)``, split into heads ``(M, h, L, C/h)``:
        computed once and passed to :meth:`forward` when the same memory serves many calls (the DDIM steps)."""
        k, v = self.kv(self.nm(memory)).chunk(2, dim=-1)
        return self._split(k), self._split(v)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None,
                kv: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """``x (B, T, C)`` through self-attention, cross-attention to ``memory (M, L, C)`` (or its
        :meth:`memory_kv`) and the MLP. ``M`` is 1 (one memory for every row), ``B`` or a divisor of ``B``
        (one memory per group of ``B / M`` consecutive rows, e.g. one episode's samples)."""
        B, T, C = x.shape
        if self.self_attn:
            q, k, v = self.qkv(self.n1(x)).chunk(3, dim=-1)
            a = F.scaled_dot_product_attention(self._split(q), self._split(k), self._split(v))
            x = x + self.o1(a.transpose(1, 2).reshape(B, T, C))
        if self.cross and (memory is not None or kv is not None):
            k, v = kv if kv is not None else self.memory_kv(memory)  # type: ignore[arg-type]
            M = k.shape[0]
            if B % M:
                raise ValueError(f"{B} rows cannot share {M} memories")
            # the rows that share a memory attend to it as one longer query sequence (the same softmax per
            # query; fewer, larger products than one copy of the memory per row)
            q = self._split(self.q(self.n2(x)).reshape(M, (B // M) * T, C))
            a = F.scaled_dot_product_attention(q, k, v)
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

    def forward(self, state_memory: torch.Tensor, geometry_memory: torch.Tensor,
                goal_feat: torch.Tensor) -> torch.Tensor:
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

    def forward(self, x: torch.Tensor, k: torch.Tensor, context: torch.Tensor | None,
                kvs: list[tuple[torch.Tensor, torch.Tensor]] | None = None) -> torch.Tensor:
        """The predicted noise of ``x (B, T, 3)`` at levels ``k`` (``(B,)``, or ``(1,)`` for one level for every
        row), given ``context`` or each block's precomputed :meth:`Block.memory_kv` ``kvs``."""
        h = self.inp(x) + self.pos + self.time(_time_embedding(k, self.dim))[:, None]
        for i, blk in enumerate(self.blocks):
            h = blk(h, context, kvs[i] if kvs is not None else None)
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
    """Torch version of :func:`planners._learned.actions_to_poses` without the origin (heading not
    wrapped): ``(B, T, 3)`` -> ``(B, T, 3)``. Each token's translation is rotated by the heading at its
    start (:func:`logogeo.lie.matrix.xytheta_act`), then summed up."""
    th = torch.cumsum(a[..., 2], dim=-1)
    th0 = th - a[..., 2]
    zero = torch.zeros_like(th0)
    xy = torch.cumsum(xytheta_act(torch.stack([zero, zero, th0], dim=-1), a[..., :2]), dim=-2)
    return torch.cat([xy, th[..., None]], dim=-1)


class PlanningHead(nn.Module):
    """Planning context + denoiser + critic (the part ``diffusion`` and ``logoplanner`` share)."""

    def __init__(self, cfg: HeadConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.fuser = QueryFuser(cfg)
        self.denoiser = Denoiser(cfg)
        self.critic = Critic(cfg)
        self.schedule = CosineSchedule(cfg.diffusion_steps)

    def context(self, state_memory: torch.Tensor, geometry_memory: torch.Tensor,
                goal_feat: torch.Tensor) -> torch.Tensor:
        return self.fuser(state_memory, geometry_memory, goal_feat)

    def losses(self, context: torch.Tensor, actions: torch.Tensor, candidates: torch.Tensor | None = None,
               labels: torch.Tensor | None = None, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """DDPM loss on normalised expert ``actions (B, T, 3)``; critic BCE on ``candidates (B, M, T, 3)``
        (normalised) with soft ``labels (B, M)``."""
        B = actions.shape[0]
        # drawn where the generator lives (the CPU for the seeded ones), then moved to the batch's
        # device: the same draws on every device, and no CPU/CUDA mix in the loss
        k = torch.randint(0, self.cfg.diffusion_steps, (B,), generator=generator).to(actions.device)
        eps = torch.randn(actions.shape, generator=generator).to(actions.device)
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
        """``n`` plans for one context ``(1, L, C)`` (or one plan per context of ``(n, L, C)``) by DDIM (eta 0)
        with the clean sample clipped; returns normalised actions ``(n, T, 3)``."""
        x = torch.randn((n, self.cfg.horizon, 3), generator=generator).to(context.device)
        return self._ddim(x, context, steps)

    @torch.no_grad()
    def sample_batch(self, context: torch.Tensor, n: int, steps: int | None = None,
                     generators: list[torch.Generator] | None = None) -> torch.Tensor:
        """``n`` plans for each of ``B`` contexts ``(B, L, C)`` (a batch of episodes) in one DDIM run of
        ``B * n`` rows; returns ``(B * n, T, 3)``, context ``b``'s plans at rows ``b * n .. (b + 1) * n``.

        ``generators``: one per context. Each episode's initial noise is drawn from its own generator exactly
        as :meth:`sample` draws it, so an episode's draws do not depend on which episodes share its batch;
        each row then attends to its own episode's context. The batched matrix products may round
        differently from a one-context call (another blocking of the same sums), so batched plans agree
        with one-episode plans to float32 rounding, not necessarily bit for bit (``bench/navigate.py``
        counts the episodes whose rows differ).
        """
        B, T = context.shape[0], self.cfg.horizon
        if generators is not None and len(generators) != B:
            raise ValueError(f"{len(generators)} generators for {B} contexts")
        gens = generators if generators is not None else [None] * B
        x = torch.cat([torch.randn((n, T, 3), generator=g) for g in gens]).to(context.device)
        return self._ddim(x, context, steps)

    def _ddim(self, x: torch.Tensor, context: torch.Tensor, steps: int | None) -> torch.Tensor:
        """Deterministic DDIM from the initial noise ``x (R, T, 3)``; ``context`` has 1, R or R / n rows
        (one per group of consecutive rows)."""
        cfg = self.cfg
        ab = self.schedule.alpha_bar.to(context.device)
        levels = self.schedule.ddim_levels(steps or cfg.sample_steps)
        kvs = [blk.memory_kv(context) for blk in self.denoiser.blocks]  # the same memory at every step
        for i, k in enumerate(levels):
            kk = torch.full((1,), k, dtype=torch.long, device=context.device)  # one level for every row
            eps = self.denoiser(x, kk, None, kvs)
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
        """Critic probabilities ``(n,)`` of normalised plans ``(n, T, 3)`` for one context ``(1, L, C)``, or for
        ``B`` contexts ``(B, L, C)`` with each context's plans in consecutive rows (as :meth:`sample` gives them)."""
        return torch.sigmoid(self.critic(a_norm, context))  # one context per group of consecutive rows
