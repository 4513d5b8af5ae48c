"""logoplanner's training features: the frozen backbone run along every expert episode, as the planner runs.

At run time logoplanner (:mod:`planners.logoplanner`) chains its backbone's odometry from the start frame,
moves the goal (given once in the start chassis frame) and its geometry memory with that chain, and never
sees a true pose. Its stage-2 data is made the same way (:class:`EpisodeChain`):

1. every frame of an episode's expert path is resampled to the backbone's size as it is rendered (in time
   order, through the scene's sensor profile);
2. the backbone runs on the window ending at each path frame (the first windows repeat the first frame, as
   :class:`localizers.implicit.odometry.FrameWindow` does) and its odometry is chained with the planner's own
   rule (:class:`localizers.implicit.odometry.PlanarOdometry`, the step limits of
   :class:`planners.logoplanner.LoGoConfig`): the episode's own trajectory ``est``;
3. a sample at path frame ``t`` takes the pose features of the window ending at ``t``, the point features and
   patch geometry of the windows ending ``memory`` frames back, those patches moved into the current chassis
   frame by the *own* chain (``est[t]^-1 est[t - m]``), and the goal moved by the own chain
   (``goal_own``). A sample taken off the path by ``delta`` (re-rendered windows) gets the chain of its path
   frame composed with ``delta``: it carries the same odometry error as the robot that was pushed there.

The targets (expert actions, clearance labels) stay those of the true poses and the true occupancy
(:mod:`planners.train_data`). ``travelled`` (metres of path up to the sample) gives the odometry error per
metre (:func:`odometry_error`), the scale of the extra goal noise in training (``--goal-noise -1``).
A single-frame backbone has no odometry (at run time it chains the wheels): its samples use the true
poses.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from logogeo.lie.matrix import xytheta_act_inverse, xytheta_compose
from planners.diffusion import relative_poses
from planners.train_config import BACKBONE_OFFSETS

__all__ = ["Backbone", "load_backbone", "EpisodeChain", "odometry_error", "FEATURES"]

FEATURES = ("pose_features", "point_features", "patch_points", "goal_own", "travelled")
"""The arrays of ``backbone.npz`` beside ``split``, one row per sample."""


@dataclass(frozen=True)
class Backbone:
    """The frozen implicit backbone whose features the data caches: the model, its ray grid, whether it has
    an odometry head, and the frame offsets of its window (the last ``window`` of :data:`BACKBONE_OFFSETS`)."""

    model: Any
    rays: torch.Tensor
    odometry: bool
    offsets: tuple[int, ...]


def load_backbone(backbone: str | Path, weights: Path, cam: Any) -> Backbone:
    """Copy the checkpoint ``backbone`` to ``weights`` and load it; ValueError for a window the data cannot
    render."""
    from localizers.implicit.checkpoint import load_model
    from localizers.implicit.preprocess import ray_grid

    shutil.copyfile(backbone, weights)
    model, meta = load_model(weights)
    bcfg = model.config
    rays = torch.from_numpy(ray_grid(cam.resized(bcfg.width, bcfg.height)))
    odometry = bool(meta.get("heads", {}).get("odometry", True))
    if not 1 <= bcfg.window <= len(BACKBONE_OFFSETS):
        raise ValueError(f"backbone window {bcfg.window}: the planner data renders windows of 1 to "
                         f"{len(BACKBONE_OFFSETS)} frames")
    return Backbone(model, rays, odometry, BACKBONE_OFFSETS[len(BACKBONE_OFFSETS) - bcfg.window:])


@dataclass
class _Sample:
    t: int
    delta: np.ndarray
    off: list[int] | None  # indices of its off-path windows (one per memory offset), None on the path


@dataclass
class EpisodeChain:
    """One episode's backbone features and own odometry (see the module docstring).

    Feed it every path frame as it is rendered (:meth:`frame`) and every sample (:meth:`sample`, with the
    off-path window's frames where the sample is off the path); :meth:`finish` runs the backbone and appends
    the samples' features to the store ``B`` in sample order."""

    bb: Backbone
    memory: tuple[int, ...]
    path: np.ndarray  # (T, 3) true chassis poses of the expert path, world frame
    goal: np.ndarray  # (2,) world
    frames: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    off_windows: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    samples: list[_Sample] = field(default_factory=list)

    def _resized(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from localizers.implicit.preprocess import resize_rgbd

        c = self.bb.model.config
        return resize_rgbd(rgb, depth, c.width, c.height)

    def frame(self, j: int, rgb: np.ndarray, depth: np.ndarray) -> None:
        """Path frame ``j``, just rendered."""
        self.frames[j] = self._resized(rgb, depth)

    def sample(self, t: int, delta: np.ndarray, window: dict[int, tuple[np.ndarray, np.ndarray]] | None) -> None:
        """A sample at path frame ``t`` shifted by ``delta``; ``window`` (frame offset back -> rendered frame)
        for a sample off the path, None on it."""
        off = None
        if window is not None:
            off = []
            for m in self.memory:
                ims = [self._resized(*window[m + o]) for o in self.bb.offsets]
                off.append(len(self.off_windows))
                self.off_windows.append((np.stack([q[0] for q in ims]), np.stack([q[1] for q in ims])))
        self.samples.append(_Sample(t, np.asarray(delta, np.float64), off))

    def _path_windows(self, last: int) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for j in range(last + 1):
            ims = [self.frames[max(j - o, 0)] for o in self.bb.offsets]
            out.append((np.stack([q[0] for q in ims]), np.stack([q[1] for q in ims])))
        return out

    def _features(self, windows: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
        from planners.logoplanner import backbone_features

        got: dict[str, list[np.ndarray]] = {}
        with torch.inference_mode():
            for s in range(0, len(windows), 32):
                chunk = windows[s:s + 32]
                r = torch.from_numpy(np.stack([c[0] for c in chunk])).float().div_(255.0)
                d = torch.from_numpy(np.stack([c[1] for c in chunk]))
                for k, v in backbone_features(self.bb.model, r, d, self.bb.rays, self.bb.odometry).items():
                    got.setdefault(k, []).append(v.double().numpy() if k == "previous" else v.numpy())
        return {k: np.concatenate(v) for k, v in got.items()}

    def own_trajectory(self, previous: np.ndarray | None) -> np.ndarray:
        """``(T, 3)`` the chain of the backbone's odometry from the start frame (the planner's rule); the
        true poses relative to the start where the backbone has none (``previous`` None)."""
        if previous is None:
            return relative_poses(self.path[0], self.path[:len(self.frames)])
        from localizers.implicit.odometry import PlanarOdometry
        from planners.logoplanner import LoGoConfig

        c = LoGoConfig()
        odo = PlanarOdometry(c.max_step_translation, c.max_step_rotation)
        est = [odo.pose.copy()]
        for prev in previous[1:]:
            inc = odo.increment(prev)
            odo.advance(inc if odo.plausible(inc) else odo.velocity)
            est.append(odo.pose.copy())
        return np.stack(est)

    def finish(self, B: dict[str, list[Any]]) -> None:
        """Run the backbone on the path and off-path windows, chain the odometry and append every sample's
        features to ``B`` (keys :data:`FEATURES`)."""
        from planners.logoplanner import move_planar

        if not self.samples:
            return
        last = max(s.t for s in self.samples)
        path = self._path_windows(last)
        f = self._features(path + self.off_windows)
        n = len(path)
        est = self.own_trajectory(f["previous"][:n] if "previous" in f else None)
        goal0 = xytheta_act_inverse(self.path[0], self.goal)  # the goal as given: in the start chassis frame
        steps = np.linalg.norm(np.diff(self.path[:n, :2], axis=0), axis=1)
        travelled = np.concatenate([[0.0], np.cumsum(steps)])
        for s in self.samples:
            cur = xytheta_compose(est[s.t], s.delta)
            back = [max(s.t - m, 0) for m in self.memory]
            rel = relative_poses(cur, np.stack([xytheta_compose(est[j], s.delta) for j in back]))
            rows = [n + i for i in s.off] if s.off is not None else back
            B["pose_features"].append(f["pose_features"][rows[0]].astype(np.float16))
            B["point_features"].append(f["point_features"][rows].astype(np.float16))
            B["patch_points"].append(move_planar(f["patch_points"][rows], rel).astype(np.float16))
            B["goal_own"].append(xytheta_act_inverse(cur, goal0).astype(np.float32))
            B["travelled"].append(np.float32(travelled[s.t]))


def odometry_error(goal_own: np.ndarray, goal_true: np.ndarray, travelled: np.ndarray,
                   min_travelled: float = 1.0) -> dict[str, float]:
    """The own chain's goal error per metre travelled, over samples at least ``min_travelled`` metres into
    their episode: ``per_metre_median`` and ``per_metre_rms`` (of ``|goal_own - goal_true| / travelled``), the
    per-axis standard deviation per metre (``per_metre_axis_std`` = rms / sqrt 2, the extra goal noise's
    scale) and the sample count."""
    e = np.linalg.norm(np.asarray(goal_own, float) - np.asarray(goal_true, float), axis=-1)
    d = np.asarray(travelled, float)
    k = d >= min_travelled
    if not k.any():
        return {"per_metre_median": 0.0, "per_metre_rms": 0.0, "per_metre_axis_std": 0.0, "samples": 0}
    r = e[k] / d[k]
    rms = float(np.sqrt(np.mean(r ** 2)))
    return {"per_metre_median": float(np.median(r)), "per_metre_rms": rms, "per_metre_axis_std": rms / np.sqrt(2.0),
            "samples": int(k.sum())}
