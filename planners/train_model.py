"""The planners' model wiring for training: the model, the training forward, validation, curves and
the checkpoint's metadata."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from logogeo import training
from planners._learned import HeadConfig, _chain, goal_token_features
from planners.diffusion import DiffusionModel, GeometryConfig
from planners.train_config import LOGO_MEMORY, TrainConfig
from planners.train_data import file_hash
from planners.train_dataset import PlannerData

__all__ = ["TrainStep", "make_model", "validate", "plot", "checkpoint_metadata", "policy_context",
           "init_weights"]


def _goal_features(b: dict[str, torch.Tensor], goal_scale: float) -> torch.Tensor:
    g = b["goal"]
    return torch.from_numpy(goal_token_features(g.detach().cpu().float().numpy(), goal_scale)).to(g.device)


def _context(m: torch.nn.Module, variant: str, b: dict[str, torch.Tensor], gf: torch.Tensor,
             sub: slice = slice(None)) -> torch.Tensor:
    if variant == "diffusion":
        return m.context(b["bev"][sub], b["poses"][sub], gf[sub])
    return m.context(b["pose_features"][sub], b["point_features"][sub], b["patch_points"][sub], gf[sub])


def policy_context(m: torch.nn.Module, variant: str, b: dict[str, torch.Tensor]) -> torch.Tensor:
    """The planning context of batch ``b`` (the goal as the variant sees it, no extra noise)."""
    return _context(m, variant, b, _goal_features(b, m.head.cfg.goal_scale))


class TrainStep(torch.nn.Module):
    """The training forward (a module so that DistributedDataParallel can wrap it)."""

    def __init__(self, model: torch.nn.Module, variant: str) -> None:
        super().__init__()
        self.model = model
        self.variant = variant

    def forward(self, b: dict[str, torch.Tensor], gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        m = self.model
        hc = m.head.cfg
        scale = torch.tensor(hc.action_scale, device=b["actions"].device)
        ctx = _context(m, self.variant, b, _goal_features(b, hc.goal_scale))
        a = (b["actions"] / scale).clamp(-1, 1)
        c = (b["cands"] / scale).clamp(-1, 1)
        return m.head.losses(ctx, a, c, b["labels"], generator=gen)


def make_model(variant: str, head: HeadConfig, geometry: GeometryConfig, backbone_path: Path | None,
               memory: tuple[int, ...] = LOGO_MEMORY) -> torch.nn.Module:
    """A fresh model of ``variant`` (logoplanner: with the frozen backbone loaded from ``backbone_path``)."""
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


def init_weights(model: torch.nn.Module, path: str | Path, variant: str) -> None:
    """Load a checkpoint's weights into a fresh ``model`` of the same variant and shape (a fine-tune's start;
    logoplanner's bundled backbone must be the data's: ValueError otherwise)."""
    from planners._learned import load_checkpoint

    state, _ = load_checkpoint(path, variant)
    own = model.state_dict()
    if set(state) != set(own) or any(state[k].shape != own[k].shape for k in own):
        raise ValueError(f"--init {path}: its weights do not fit this {variant} model (another head, memory or "
                         "token format)")
    if variant == "logoplanner" and any(not torch.equal(state[k], own[k]) for k in own if k.startswith("backbone.")):
        raise ValueError(f"--init {path}: its backbone is not the one the data's features come from")
    model.load_state_dict(state)


@torch.no_grad()
def validate(step_mod: TrainStep, data: PlannerData, rng_seed: int) -> dict[str, float]:
    """Held-out losses, ADE/FDE of one DDIM sample per sample and the critic's pick (``val_*``)."""
    m = step_mod.model
    m.eval()
    idx = data.val_idx[:512]
    b = data.batch(idx)
    g = torch.Generator().manual_seed(rng_seed)
    losses = step_mod(b, g)
    out = {f"val_{k}": float(v) for k, v in losses.items()}
    hc = m.head.cfg
    scale = torch.tensor(hc.action_scale, device=b["actions"].device)
    sub = slice(0, min(128, len(idx)))
    ctx = _context(m, step_mod.variant, b, _goal_features(b, hc.goal_scale), sub)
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


def plot(st: training.LoopState, path: Path) -> None:
    """``curves.png``: losses, held-out plan error, the critic's pick."""
    training.plot_curves(st.history, st.vals, path, losses=("diffusion", "critic"),
                         val_losses=("val_diffusion", "val_critic"),
                         panels=[("held-out plan error (1 DDIM sample), m", ("val_ade_m", "val_fde_m"), False),
                                 ("held-out clearance label of the critic's pick",
                                  ("val_critic_pick_label", "val_best_label"), False)],
                         figsize=(13, 3.6), dpi=110)


def checkpoint_metadata(cfg: TrainConfig, model: torch.nn.Module, files: dict[str, Path], summary: dict[str, Any],
                        backbone_heads: dict[str, bool] | None = None) -> dict[str, Any]:
    """The JSON metadata of ``model.safetensors``."""
    meta: dict[str, Any] = {"variant": cfg.variant, "head": asdict(cfg.data.head), "train_config": asdict(cfg),
                            "summary": summary}
    if cfg.variant == "diffusion":
        meta["geometry"] = asdict(cfg.data.geometry)
    else:
        from localizers.implicit.checkpoint import read_metadata as backbone_metadata

        meta["backbone_config"] = asdict(model.backbone.config)
        meta["memory"] = list(cfg.data.memory)
        meta["patch_channels"] = int(model.patch_channels)
        heads = backbone_metadata(files["backbone_weights"]).get("heads") or backbone_heads
        meta["backbone_heads"] = heads or {"odometry": True, "goal": True, "points": True}
        meta["backbone_sha"] = file_hash(files["backbone_weights"])
    return meta
