"""The planners' cached samples as tensors, and the training batches drawn from them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["PlannerData", "mirror", "draw_batch", "goal_noise_rate"]


class PlannerData:
    """The cached arrays as torch tensors (kept on the CPU; batches go to ``device``), split into
    train and validation."""

    def __init__(self, files: dict[str, Path], variant: str, device: torch.device | str = "cpu",
                 extra: list[Path] | None = None) -> None:
        self.device = torch.device(device)
        self.odometry_error: dict[str, float] = {}
        parts = [_load(files, variant)] + [_load(_extra_files(f), variant) for f in (extra or [])]
        if variant == "logoplanner":
            side = Path(files["backbone"]).with_suffix(".json")
            if side.exists():
                self.odometry_error = json.loads(side.read_text()).get("odometry_error", {})
        self.arrays = {k: torch.cat([p[0][k] for p in parts]) for k in parts[0][0]}
        self.split = split = np.concatenate([p[1] for p in parts])
        self.scene = np.concatenate([p[2] for p in parts])
        self.train_idx = np.flatnonzero(split == 0)
        self.val_idx = np.flatnonzero(split == 1)
        if len(self.val_idx) == 0:
            self.val_idx = self.train_idx[:256]

    def batch(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        t = torch.from_numpy(idx)
        return {k: (v[t] if k == "pose_world" else v[t].float()).to(self.device) for k, v in self.arrays.items()}


def _extra_files(folder: Path) -> dict[str, Path]:
    folder = Path(folder)
    return {"geometry": folder / "geometry.npz", "backbone": folder / "backbone.npz"}


def _load(files: dict[str, Path], variant: str) -> tuple[dict[str, torch.Tensor], np.ndarray, np.ndarray]:
    """One data folder's arrays as tensors, its split and its scene indices."""
    z = np.load(files["geometry"])
    split = z["split"]
    out: dict[str, torch.Tensor] = {}
    keys = ("bev", "poses") if variant == "diffusion" else ()
    if keys and "bev" not in z:
        raise ValueError(f"{files['geometry']} holds logoplanner's samples only (a DAgger round), not the diffusion "
                         "planner's inputs")
    for k in (*keys, "goal", "actions", "cands", "labels"):
        out[k] = torch.from_numpy(z[k].astype(np.float32))
    if "pose_world" in z:  # where each sample is (the policy negatives' labels)
        out["pose_world"] = torch.from_numpy(z["pose_world"].astype(np.float64))
    if variant == "logoplanner":
        b = np.load(files["backbone"])
        if not np.array_equal(b["split"], split):
            raise ValueError("backbone features do not match the geometry cache; delete the --data folder")
        missing = [k for k in ("goal_own", "travelled") if k not in b]
        if missing or b["patch_points"].shape[-1] != 5:
            raise ValueError(f"{files['backbone']} is logoplanner data of an older format (no own-odometry "
                             "goal, or patches without validity); delete the --data folder and rebuild")
        for k in ("pose_features", "point_features", "patch_points"):  # float16 in memory, float32 per batch
            out[k] = torch.from_numpy(np.ascontiguousarray(b[k]))
        # the goal as the planner sees it: moved by its own chained odometry (planners.train_backbone)
        out["goal"] = torch.from_numpy(b["goal_own"].astype(np.float32))
        out["travelled"] = torch.from_numpy(b["travelled"].astype(np.float32))
    return out, np.asarray(split), np.asarray(z["scene"])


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


def goal_noise_rate(data: PlannerData, goal_noise: float) -> float:
    """logoplanner's extra goal noise, per axis and metre travelled: ``goal_noise`` where it is >= 0, else
    the own odometry's measured error on the training samples (``per_metre_axis_std`` of
    :func:`planners.train_backbone.odometry_error`, in ``backbone.json``)."""
    if goal_noise >= 0:
        return float(goal_noise)
    if "per_metre_axis_std" not in data.odometry_error:
        raise ValueError("--goal-noise -1 needs the own odometry's measured error (backbone.json of a data folder "
                         "of the current format); give the rate per metre instead")
    return float(data.odometry_error["per_metre_axis_std"])


def draw_batch(data: PlannerData, variant: str, n: int, rng: np.random.Generator,
               goal_noise: float, policy: Any = None) -> dict[str, torch.Tensor]:
    """``n`` training samples drawn with ``rng``: with ``policy`` (a
    :class:`planners.train_policy.PolicyNegatives`) their negatives include the policy's own plans; the
    diffusion planner's are mirrored half of the time; logoplanner's goal (already moved by its own odometry)
    gets extra Gaussian noise of ``goal_noise`` metres per axis per metre travelled (:func:`goal_noise_rate`)."""
    idx = rng.choice(data.train_idx, n, replace=len(data.train_idx) < n)
    b = data.batch(idx)
    if policy is not None:
        b = policy.apply(b, idx)
    if variant == "diffusion":
        return mirror(b, torch.from_numpy(rng.random(n) < 0.5))
    noise = torch.from_numpy(rng.normal(0, 1, (n, 2)).astype(np.float32)).to(b["goal"].device)
    b["goal"] = b["goal"] + noise * b["travelled"][:, None] * goal_noise
    return b
