"""``diffusion``: the query-based diffusion planner fed by an explicit localizer (NavDP-style).

One call of :meth:`DiffusionPlanner.plan`, top to bottom:

1. **Geometry of this frame** (:func:`frame_points`): the depth (every 2nd pixel) is unprojected and
   lifted into the chassis frame through the mount ``T_base_cam``; points in the robot's height band
   ``(0.05, 1.4)`` m are obstacles, points within 5 cm of the ground are seen floor. Both are kept,
   in this frame's chassis frame, with the localizer's planar pose of the frame.
2. **Geometry tokens** (:func:`bev_grid`): the obstacle and floor points of the frames
   ``bev_offsets`` (0, -3, -6, -9) back are moved into the *current* chassis frame with the
   estimated poses and rasterised into a ``2 x 32 x 32`` bird's-eye grid (0.15 m cells, x from
   -1.2 to 3.6 m, y from -2.4 to 2.4 m), cut into 4 x 4 patches: 64 geometry tokens.
3. **State tokens**: the estimated chassis poses of the frames ``pose_offsets`` (0, -2, ..., -14)
   back, in the current chassis frame.
4. **Goal**: the goal in the current chassis frame, moved with the localizer's pose
   (:func:`planners.base.goal_in_current_frame`): a drifting localizer moves it.
5. The shared head (:mod:`planners._learned`): state queries over the pose history, geometry
   queries over the geometry tokens and the goal token are fused into the planning context; 16
   plans are sampled by DDIM (10 steps) and ranked by the critic; below ``min_score``: turn in place.

The same functions build the training inputs (``planners/train.py``), so training and inference
see identical tokens. Frames: chassis x forward, y left, z up; waypoints are SE2 in the current
chassis frame (``docs/conventions.md``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from logogeo.lie.matrix import transform_points, xytheta_act, xytheta_between
from planners._learned import (
    HeadConfig,
    LearnedConfig,
    LearnedPlanner,
    PlanningHead,
    goal_token_features,
    pose_token_features,
)

__all__ = ["DiffusionConfig", "DiffusionPlanner", "DiffusionModel", "GeometryConfig", "frame_points", "bev_grid",
           "relative_poses"]


@dataclass(frozen=True)
class GeometryConfig:
    """The bird's-eye geometry tokens (stored in the checkpoint).

    Attributes:
        cells: grid side in cells; resolution: metres per cell; x_min: the grid's rear edge
            (metres, chassis x); the grid spans ``y`` symmetrically. patch: token side in cells.
        z_min, z_max: the obstacle height band (metres above the ground); floor: ``|z| <= floor``
            is seen floor. pixel_stride: depth subsampling. max_range: metres.
        bev_offsets: frames (back from the current one) fused into the grid.
        pose_offsets: frames whose estimated poses are the state tokens.
    """

    cells: int = 32
    resolution: float = 0.15
    x_min: float = -1.2
    patch: int = 4
    z_min: float = 0.05
    z_max: float = 1.4
    floor: float = 0.05
    pixel_stride: int = 2
    max_range: float = 5.0
    bev_offsets: tuple[int, ...] = (0, 3, 6, 9)
    pose_offsets: tuple[int, ...] = (0, 2, 4, 6, 8, 10, 12, 14)

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GeometryConfig:
        from dataclasses import fields

        names = {f.name for f in fields(cls)}
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names})


# ---------------------------------------------------------------------------------- geometry (numpy)
def frame_points(depth: np.ndarray, rays: np.ndarray, T_base_cam: np.ndarray, g: GeometryConfig,
                 cell: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle and floor points ``(M, 2)`` (x, y in this frame's chassis frame) of one depth image.

    Args:
        depth: ``(H, W)`` float metres, 0 invalid. rays: ``(H, W, 3)`` camera rays (z = 1).
        T_base_cam: 4x4 camera in the chassis frame (the mount).
        g: geometry config. cell: thinning cell (default half a grid cell).
    """
    s = g.pixel_stride
    d = np.asarray(depth, dtype=np.float32)[::s, ::s]
    r = np.asarray(rays)[::s, ::s]
    ok = np.isfinite(d) & (d > 0) & (d < g.max_range)
    p = transform_points(T_base_cam, r[ok] * d[ok][:, None])
    z = p[:, 2]
    obst = p[(z > g.z_min) & (z < g.z_max), :2]
    floor = p[np.abs(z) <= g.floor, :2]
    c = cell or 0.5 * g.resolution

    def thin(q: np.ndarray) -> np.ndarray:
        if len(q) == 0:
            return q.astype(np.float32)
        key = np.floor(q / c).astype(np.int64)
        _, first = np.unique(key[:, 0] * 1_000_003 + key[:, 1], return_index=True)
        return q[first].astype(np.float32)

    return thin(obst), thin(floor)


def relative_poses(current: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Planar poses ``others (..., 3)`` in the frame of ``current (3,)``: ``inverse(current) @ other``
    (:func:`logogeo.lie.matrix.xytheta_between`)."""
    return xytheta_between(np.asarray(current, dtype=np.float64), np.asarray(others, dtype=np.float64))


def bev_grid(points: list[tuple[np.ndarray, np.ndarray]], rel: np.ndarray, g: GeometryConfig) -> np.ndarray:
    """The ``(2, cells, cells)`` bird's-eye grid (obstacle hits / 3 clipped to 1, seen floor 0/1) in the
    current chassis frame from per-frame ``(obstacle, floor)`` points and their frames' poses ``rel (K, 3)``
    in the current frame. Row ``i`` is chassis y (left positive at high ``i``), column ``j`` is x."""
    n, res = g.cells, g.resolution
    half = 0.5 * n * res
    out = np.zeros((2, n, n), dtype=np.float32)
    for ch in (0, 1):
        pts = []
        for (obst, floor), p in zip(points, rel):
            q = obst if ch == 0 else floor
            if len(q) == 0:
                continue
            pts.append(xytheta_act(p, q))  # that frame's chassis points in the current frame
        if not pts:
            continue
        P = np.concatenate(pts)
        j = np.floor((P[:, 0] - g.x_min) / res).astype(np.int64)
        i = np.floor((P[:, 1] + half) / res).astype(np.int64)
        ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        cnt = np.bincount(i[ok] * n + j[ok], minlength=n * n).reshape(n, n)
        out[ch] = np.minimum(cnt / 3.0, 1.0) if ch == 0 else (cnt > 0)
    return out


# ---------------------------------------------------------------------------------- the model
class DiffusionModel(nn.Module):
    """Encoders of the explicit-localizer planner + the shared :class:`PlanningHead`.

    ``forward``-free: :meth:`context` gives the planning context from ``bev (B, 2, n, n)``,
    ``poses (B, K, 4)`` (pose-token features) and ``goal (B, 5)`` (goal-token features).
    """

    def __init__(self, head: HeadConfig, geometry: GeometryConfig) -> None:
        super().__init__()
        C = head.dim
        self.geometry = geometry
        p = geometry.patch
        self.tokens = (geometry.cells // p) ** 2
        self.patch_embed = nn.Sequential(nn.Linear(2 * p * p, C), nn.GELU(), nn.Linear(C, C))
        self.patch_pos = nn.Parameter(torch.randn(self.tokens, C) * 0.02)
        self.pose_embed = nn.Sequential(nn.Linear(4, C), nn.GELU(), nn.Linear(C, C))
        self.pose_pos = nn.Parameter(torch.randn(len(geometry.pose_offsets), C) * 0.02)
        self.head = PlanningHead(head)

    def geometry_tokens(self, bev: torch.Tensor) -> torch.Tensor:
        B, ch, n, _ = bev.shape
        p = self.geometry.patch
        x = bev.view(B, ch, n // p, p, n // p, p).permute(0, 2, 4, 1, 3, 5).reshape(B, self.tokens, ch * p * p)
        return self.patch_embed(x) + self.patch_pos

    def context(self, bev: torch.Tensor, poses: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        state = self.pose_embed(poses) + self.pose_pos
        return self.head.context(state, self.geometry_tokens(bev), goal)


# ---------------------------------------------------------------------------------- the planner
@dataclass
class DiffusionConfig(LearnedConfig):
    """Options of ``diffusion`` (see :class:`planners._learned.LearnedConfig`)."""


class DiffusionPlanner(LearnedPlanner):
    """The query-based diffusion planner on an explicit localizer (see the module docstring)."""

    name = "diffusion"
    variant = "diffusion"
    Config = DiffusionConfig

    def __init__(self, config: DiffusionConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        self._load_model(lambda meta: DiffusionModel(HeadConfig.from_dict(meta["head"]),
                                                     GeometryConfig.from_dict(meta["geometry"])))
        self.geometry = self.model.geometry
        self._hist: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=32)
        self._reset()

    def _reset(self) -> None:
        super()._reset()
        g = self.geometry
        self._hist = deque(maxlen=max(max(g.bev_offsets), max(g.pose_offsets)) + 1)

    def _observe(self, frame: Any, estimate: Any) -> None:
        mount = self.mount if self.mount is not None else getattr(estimate, "mount", None)
        if mount is None or estimate.planar is None:
            return
        pose = np.asarray(estimate.planar.xytheta, dtype=np.float64).reshape(3)
        depth = getattr(frame, "depth", None)
        if depth is None:
            obst = floor = np.zeros((0, 2), np.float32)
        else:
            obst, floor = frame_points(depth, frame.camera.rays, np.asarray(mount.matrix_base_cam), self.geometry)
        self._hist.append((pose, obst, floor))

    def inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The current ``(bev (2, n, n), pose tokens (K, 4))`` from the frame history (oldest frames repeat)."""
        g = self.geometry
        h = list(self._hist)
        cur = h[-1][0]
        pick = lambda o: h[max(len(h) - 1 - o, 0)]  # noqa: E731
        bf = [pick(o) for o in g.bev_offsets]
        rel = relative_poses(cur, np.stack([b[0] for b in bf]))
        bev = bev_grid([(b[1], b[2]) for b in bf], rel, g)
        ph = relative_poses(cur, np.stack([pick(o)[0] for o in g.pose_offsets]))
        return bev, pose_token_features(ph)

    def _context(self, frame: Any, estimate: Any, goal: np.ndarray) -> torch.Tensor | None:
        self._observe(frame, estimate)
        if not self._hist:
            return None
        bev, poses = self.inputs()
        gf = goal_token_features(goal, self.model.head.cfg.goal_scale)
        dev = self.device  # built on the CPU, run where the model is (LearnedConfig.device)
        return self.model.context(torch.from_numpy(bev)[None].to(dev), torch.from_numpy(poses)[None].to(dev),
                                  torch.from_numpy(gf)[None].to(dev))
