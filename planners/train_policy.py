"""The critic's negatives from the policy's own samples (stage 2 of both learned planners).

The cached candidates of a sample are its expert plan and rotated copies of it
(:func:`planners._learned.rotated_negatives`): the critic learns to tell those apart, but at run time it ranks
the diffusion head's *own* samples, which fail in other ways (a plan that cuts a corner, stops short, or
wanders). :class:`PolicyNegatives` keeps, for every training sample, ``n`` plans drawn from the model being
trained, labelled like every candidate by their true clearance in the scene's occupancy
(:func:`planners.train_data.candidate_labels` at the sample's world pose ``pose_world``):

- every ``every`` steps from ``start`` on, the plans of ``refresh`` training samples (drawn with the step's
  own seed) are redrawn by DDIM from the current weights (``policy_samples`` each);
- a batch's samples that hold plans have their last ``n`` rotated negatives replaced by them (the expert
  plan and the other negatives stay), so the critic's negatives include the policy's own samples;
- the bank is written to ``<out>/policy_bank.npz`` (atomically) at each refresh and read back by a resumed
  run where it is not newer than the resumed step.

The scenes' occupancy grids are rebuilt from the seeds (``make_scene(family, scene_seed(seed + split, i))``,
the data's rule) the first time a sample of the scene is labelled.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["PolicyNegatives"]


class PolicyNegatives:
    """The policy's own samples as critic negatives (see the module docstring).

    Args:
        data: the training data (:class:`planners.train_dataset.PlannerData`); it must hold ``pose_world``.
        seed: the data's run seed (:attr:`planners.train_config.DataConfig.seed`).
        n: plans per sample (0: off).
        every, start, refresh: the refresh schedule (steps) and how many training samples each refresh draws.
        path: where the bank is kept (None: not kept).
    """

    def __init__(self, data: Any, seed: int, n: int, every: int, start: int, refresh: int,
                 path: Path | None = None) -> None:
        self.data, self.seed, self.n = data, int(seed), int(n)
        self.every, self.start, self.refresh_count = max(int(every), 1), int(start), int(refresh)
        self.path = path
        N = len(data.arrays["actions"])
        T = data.arrays["actions"].shape[1]
        self.cands = torch.zeros((N, max(self.n, 1), T, 3))
        self.labels = torch.zeros((N, max(self.n, 1)))
        self.have = torch.zeros(N, dtype=torch.bool)
        self.step = -1  # the step of the last refresh
        self._grids: dict[tuple[int, int], Any] = {}
        if self.n and "pose_world" not in data.arrays:
            raise ValueError("policy negatives need the samples' world poses (pose_world): data of an older "
                             "format; rebuild the --data folder or give --policy-negatives 0")

    @property
    def on(self) -> bool:
        return self.n > 0

    def due(self, step: int) -> bool:
        """Whether ``step`` refreshes the bank."""
        return self.on and step >= self.start and (step - self.start) % self.every == 0 and step != self.step

    def resume(self, step: int) -> None:
        """Read the kept bank back when it was made at or before ``step``."""
        if not (self.on and self.path is not None and self.path.exists()):
            return
        with np.load(self.path) as z:
            if int(z["step"]) > step or z["cands"].shape != tuple(self.cands.shape):
                return
            self.cands, self.labels = torch.from_numpy(z["cands"]), torch.from_numpy(z["labels"])
            self.have, self.step = torch.from_numpy(z["have"]), int(z["step"])

    def _grid(self, split: int, scene: int) -> Any:
        key = (int(split), int(scene))
        if key not in self._grids:
            from logogeo.sim import make_scene, scene_seed
            from planners.train_data import scene_family, true_occupancy

            scene = make_scene(scene_family(key[1]), scene_seed(self.seed + key[0], key[1]))
            self._grids[key] = true_occupancy(scene)
        return self._grids[key]

    @torch.no_grad()
    def update(self, step: int, model: torch.nn.Module, variant: str, context: Any) -> None:
        """Redraw the plans of ``refresh`` training samples from ``model`` (eval mode for the draw);
        ``context(model, batch)`` is the planning context of a batch."""
        from planners.train_data import candidate_labels

        rng = np.random.default_rng([self.seed, step, 99])
        idx = rng.choice(self.data.train_idx, min(self.refresh_count, len(self.data.train_idx)), replace=False)
        was = model.training
        model.eval()
        scale = torch.tensor(model.head.cfg.action_scale)
        gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
        for s in range(0, len(idx), 256):
            sub = idx[s:s + 256]
            b = self.data.batch(sub)
            ctx = context(model, b)
            a = model.head.sample_batch(ctx, self.n, generators=[gen] * len(sub)).cpu() * scale
            a = a.view(len(sub), self.n, *a.shape[1:])
            pose = b["pose_world"].cpu().double().numpy()
            for j, i in enumerate(sub):
                grid = self._grid(self.data.split[i], self.data.scene[i])
                lab = candidate_labels(grid, pose[j], a[j].double().numpy())
                self.cands[i], self.labels[i] = a[j], torch.from_numpy(lab).float()
            self.have[torch.from_numpy(sub)] = True
        model.train(was)
        if variant == "logoplanner":
            model.backbone.eval()
        self.step = step
        self._save()

    def _save(self) -> None:
        if self.path is None:
            return
        tmp = self.path.with_suffix(".tmp.npz")
        np.savez(tmp, cands=self.cands.numpy(), labels=self.labels.numpy(), have=self.have.numpy(),
                 step=np.int64(self.step))
        os.replace(tmp, self.path)

    def apply(self, b: dict[str, torch.Tensor], idx: np.ndarray) -> dict[str, torch.Tensor]:
        """The batch of samples ``idx`` with, where a sample holds plans, its last ``n`` negatives replaced."""
        if not self.on:
            return b
        t = torch.from_numpy(np.asarray(idx))
        have = self.have[t]
        if not bool(have.any()):
            return b
        b = dict(b)
        dev = b["cands"].device
        k = b["cands"].shape[1] - self.n
        h = have.to(dev)
        b["cands"] = b["cands"].clone()
        b["labels"] = b["labels"].clone()
        b["cands"][h, k:] = self.cands[t][have].to(dev)
        b["labels"][h, k:] = self.labels[t][have].to(dev)
        return b
