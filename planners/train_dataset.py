"""The planners' cached samples as tensors, and the training batches drawn from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

__all__ = ["PlannerData", "mirror", "draw_batch"]


class PlannerData:
    """The cached arrays as torch tensors (kept on the CPU; batches go to ``device``), split into
    train and validation."""

    def __init__(self, files: dict[str, Path], variant: str, device: torch.device | str = "cpu") -> None:
        z = np.load(files["geometry"])
        split = z["split"]
        self.device = torch.device(device)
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
        return {k: v[t].float().to(self.device) for k, v in self.arrays.items()}


def mirror(b: dict[str, torch.Tensor], m: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mirror the samples ``m`` (bool (B,)) about the chassis x axis (y -> -y, yaw -> -yaw)."""
    b = dict(b)
    m = m.to(b["bev"].device)
    s3 = torch.tensor([1.0, -1.0, -1.0], device=m.device)
    f = m.float()
    b["bev"] = torch.where(m[:, None, None, None], b["bev"].flip(2), b["bev"])
    sign = 1 - 2 * f
    b["poses"] = b["poses"] * torch.stack([torch.ones_like(f), sign, torch.ones_like(f), sign], -1)[:, None]
    b["goal"] = b["goal"] * torch.stack([torch.ones_like(f), sign], -1)
    b["actions"] = torch.where(m[:, None, None], b["actions"] * s3, b["actions"])
    b["cands"] = torch.where(m[:, None, None, None], b["cands"] * s3, b["cands"])
    return b


def draw_batch(data: PlannerData, variant: str, n: int, rng: np.random.Generator,
               goal_noise: float) -> dict[str, torch.Tensor]:
    """``n`` training samples drawn with ``rng``: the diffusion planner's are mirrored half of the
    time; logoplanner's goal gets noise in proportion to its distance (its own odometry drifts)."""
    idx = rng.choice(data.train_idx, n, replace=len(data.train_idx) < n)
    b = data.batch(idx)
    if variant == "diffusion":
        return mirror(b, torch.from_numpy(rng.random(n) < 0.5))
    d = b["goal"].norm(dim=-1, keepdim=True)
    noise = torch.from_numpy(rng.normal(0, 1, (n, 2)).astype(np.float32)).to(d.device)
    b["goal"] = b["goal"] + noise * d * goal_noise
    return b
