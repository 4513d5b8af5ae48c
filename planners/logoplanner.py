"""``logoplanner``: the end-to-end LoGoPlanner, no external localizer.

The implicit localizer's geometry backbone (:mod:`localizers.implicit.model`, a transformer over a
window of the last ``N`` = 4 RGB-D frames) is bundled inside this planner's checkpoint (its weights
under ``backbone.``; stage 1 of the training), so the planner is self-contained. One call of
:meth:`LoGoPlanner.plan`, top to bottom:

1. the frame is resampled to the backbone's input (:func:`localizers.implicit.preprocess.resize_rgbd`)
   and appended to the window (the first windows repeat the first frame);
2. the backbone gives **pose features** ``(N, C_b)`` (one per frame), **point features** ``(N, P, C_b)``
   (one per image patch) and its point-cloud head's world points, in the current chassis frame;
3. its odometry head (the chassis pose of the previous frame in the current one; the camera head for a
   backbone trained ``--no-odometry``) is chained into the planner's own planar pose, and the goal,
   given **once in the start chassis frame and never updated** (the official evaluation), is moved
   into the current chassis frame with it. The ``estimate`` handed to :meth:`plan` is ignored;
4. **state queries** cross-attend to the pose features, **geometry queries** to the last frame's point
   features (each with an embedding of its patch's geometry: the mean predicted 3-D point over the
   patch's valid pixels, their fraction and the smallest valid depth; a patch without depth has no
   point, only its valid fraction 0), and with the goal
   embedding they form the planning context of the same diffusion head and critic as ``diffusion``
   (:mod:`planners._learned`): 16 DDIM samples, ranked by the critic, turn in place below ``min_score``.

A **single-frame backbone** (``window = 1``, the ``logogeo ablate backbone`` row "single frame")
sees no motion, so it has no odometry: step 3 then chains the base's wheel odometry
(``frame.odometry``, the cumulative measured planar pose the robot's encoders report; a frame
without it repeats the last increment). Everything else is unchanged.

``LoGoConfig.device`` (from :class:`~planners._learned.LearnedConfig`) says where the backbone and
the head run; frames are resampled on the CPU and the window, rays and goal features are moved there.

torch is imported by this module; the backbone comes from :mod:`localizers.implicit` (the one place a
planner imports a localizer).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from logogeo.lie import SE2
from planners._learned import (
    HeadConfig,
    LearnedConfig,
    LearnedPlanner,
    Pending,
    PlanningHead,
    goal_token_features,
)
from planners.base import Plan, PlanStatus

__all__ = ["LoGoConfig", "LoGoPlanner", "LoGoModel", "backbone_features", "patch_points", "move_planar",
           "PATCH_CHANNELS"]


PATCH_CHANNELS = 5
"""Channels of a patch token's geometry (:func:`patch_points`): the mean predicted point ``(x, y, z)``, the
valid fraction and the minimum depth."""


def move_planar(points: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Patch geometry ``(..., P, C)`` (``C`` = 3, or :data:`PATCH_CHANNELS`) given in the chassis frames
    ``rel (..., 3)`` (their x, y, yaw in a target frame) expressed in the target frame: the points' x, y move,
    every other channel is kept. How the geometry memory's patches reach the current chassis frame. With
    the valid fraction (channel 3), a patch without valid depth keeps its zero point (it has none to move)."""
    pts = np.asarray(points)
    xy = SE2.from_xytheta(np.asarray(rel, np.float64)[..., None, :]).act(pts[..., :2])
    if pts.shape[-1] > 3:
        xy = np.where(pts[..., 3:4] > 0, xy, 0.0)
    return np.concatenate([xy, pts[..., 2:]], axis=-1)


def patch_points(world_points: torch.Tensor, depth: torch.Tensor, patch: int) -> torch.Tensor:
    """Every patch's geometry over its valid pixels (depth > 0): ``(B, H, W, 3)``, ``(B, H, W)`` ->
    ``(B, P, 5)``: the mean predicted 3-D point (metres), the fraction of valid pixels and the smallest
    valid depth (metres). A patch without valid depth is all zeros with valid fraction 0: no point is
    made up for it (a mean over no pixels would be a phantom point at the chassis origin)."""
    B, H, W, _ = world_points.shape
    r, c = H // patch, W // patch
    valid = depth > 0
    v = valid.to(world_points.dtype)[..., None]
    s = (world_points * v).view(B, r, patch, c, patch, 3).sum(dim=(2, 4))
    n = v.view(B, r, patch, c, patch, 1).sum(dim=(2, 4))
    mean = s / n.clamp(min=1.0)
    frac = n / float(patch * patch)
    big = torch.finfo(depth.dtype).max
    dmin = torch.where(valid, depth, torch.full_like(depth, big)).view(B, r, patch, c, patch).amin(dim=(2, 4))
    dmin = torch.where(dmin < big, dmin, torch.zeros_like(dmin))[..., None].to(world_points.dtype)
    return torch.cat([mean, frac, dmin], -1).reshape(B, r * c, PATCH_CHANNELS)


def backbone_features(backbone: nn.Module, rgb: torch.Tensor, depth: torch.Tensor, rays: torch.Tensor,
                      odometry_head: bool = True) -> dict[str, torch.Tensor]:
    """The backbone's outputs the planner uses, for windows ``rgb (B, N, H, W, 3)`` in [0, 1] and
    ``depth (B, N, H, W)``.

    Returns ``pose_features (B, N, C_b)``, ``point_features (B, P, C_b)`` (last frame),
    ``patch_points (B, P, 5)`` (last frame: :func:`patch_points` in the current chassis frame) and ``previous (B, 3)``:
    the previous frame's chassis pose ``(x, y, yaw)`` in the current chassis frame
    (:func:`localizers.implicit.odometry.previous_chassis`; absent for a single-frame backbone).
    """
    from localizers.implicit.odometry import previous_chassis

    out = backbone(rgb, depth, rays)
    p = backbone.config.patch
    prev = previous_chassis(out, odometry_head) if depth.shape[1] > 1 else None  # the localizer's own chain
    return {"pose_features": out["pose_features"], "point_features": out["point_features"][:, -1],
            "patch_points": patch_points(out["world_points"][:, -1], depth[:, -1], p),
            **({} if prev is None else {"previous": prev})}


class LoGoModel(nn.Module):
    """Backbone + query encoders + the shared :class:`PlanningHead`.

    :meth:`context` takes cached backbone features (training: the backbone is frozen, its features
    are computed once); :meth:`features` runs the backbone. ``patch_channels`` is what a patch token's
    geometry embedding reads: :data:`PATCH_CHANNELS` (point, valid fraction, minimum depth), or 3 for the
    checkpoints made before those channels (their ``patch_channels`` metadata is absent), which read the
    point only.
    """

    def __init__(self, head: HeadConfig, backbone_config: Any, memory: tuple[int, ...] = (0,),
                 patch_channels: int = PATCH_CHANNELS) -> None:
        super().__init__()
        if patch_channels not in (3, PATCH_CHANNELS):
            raise ValueError(f"patch_channels must be 3 (points only: checkpoints before the validity channels) "
                             f"or {PATCH_CHANNELS}, got {patch_channels}")
        self.patch_channels = int(patch_channels)
        from localizers.implicit.model import ImplicitGeometryModel

        if not memory or memory[0] != 0 or list(memory) != sorted(set(memory)):
            raise ValueError(f"memory must be increasing frame offsets starting at 0, got {memory}")
        self.memory = tuple(int(m) for m in memory)
        self.backbone = ImplicitGeometryModel(backbone_config)
        Cb, C = backbone_config.dim, head.dim
        self.pose_in = nn.Sequential(nn.LayerNorm(Cb), nn.Linear(Cb, C))
        self.pose_pos = nn.Parameter(torch.randn(backbone_config.window, C) * 0.02)
        self.point_in = nn.Sequential(nn.LayerNorm(Cb), nn.Linear(Cb, C))
        self.xyz_in = nn.Sequential(nn.Linear(self.patch_channels, C), nn.GELU(), nn.Linear(C, C))
        self.point_pos = nn.Parameter(torch.randn(backbone_config.patches, C) * 0.02)
        if len(self.memory) > 1:  # which window of the geometry memory a token comes from
            self.memory_pos = nn.Parameter(torch.randn(len(self.memory), C) * 0.02)
        self.head = PlanningHead(head)

    def context(self, pose_features: torch.Tensor, point_features: torch.Tensor, patch_xyz: torch.Tensor,
                goal: torch.Tensor) -> torch.Tensor:
        """Planning context from the current window's pose features ``(B, N, C_b)``, the geometry memory's
        point features ``(B, M, P, C_b)`` and patch geometry ``(B, M, P, 5)`` (:func:`patch_points`: points
        in metres in the *current* chassis frame, valid fraction, minimum depth; ``M = len(memory)``, or
        ``(B, P, ...)`` for a memory of the current window only) and the goal features ``(B, 5)``."""
        if point_features.dim() == 3:
            point_features, patch_xyz = point_features[:, None], patch_xyz[:, None]
        B, M, P, _ = point_features.shape
        if M != len(self.memory):
            raise ValueError(f"geometry memory of {M} windows, the model was built for {len(self.memory)} "
                             f"(offsets {self.memory})")
        state = self.pose_in(pose_features) + self.pose_pos
        if patch_xyz.shape[-1] < self.patch_channels:
            raise ValueError(f"patch geometry of {patch_xyz.shape[-1]} channels, the model takes "
                             f"{self.patch_channels} (x, y, z, valid fraction, minimum depth): data of an older format")
        xyz = patch_xyz.float()
        parts = [xyz[..., :3].clamp(-10.0, 10.0) / 3.0]
        if self.patch_channels == PATCH_CHANNELS:
            parts += [xyz[..., 3:4], xyz[..., 4:5].clamp(0.0, 10.0) / 3.0]
        xyz = torch.cat(parts, -1)
        geom = self.point_in(point_features.float()) + self.xyz_in(xyz) + self.point_pos
        if M > 1:
            geom = geom + self.memory_pos[:, None]
        return self.head.context(state, geom.reshape(B, M * P, -1), goal)


@dataclass
class LoGoConfig(LearnedConfig):
    """Options of ``logoplanner`` (see :class:`planners._learned.LearnedConfig`).

    Attributes:
        max_step_translation, max_step_rotation: a backbone increment beyond these (metres, radians per
            frame) is replaced by the previous one (constant velocity).
    """

    max_step_translation: float = 0.2
    max_step_rotation: float = 0.3


class LoGoPlanner(LearnedPlanner):
    """End-to-end planner on the implicit backbone (see the module docstring). Ignores the estimate."""

    name = "logoplanner"
    uses_localizer = False
    estimates_pose = True
    variant = "logoplanner"
    Config = LoGoConfig

    def __init__(self, config: LoGoConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        from localizers.implicit.model import ModelConfig

        super().__init__(config, **overrides)
        self._load_model(lambda meta: LoGoModel(HeadConfig.from_dict(meta["head"]),
                                                ModelConfig(**meta["backbone_config"]),
                                                memory=tuple(meta.get("memory", (0,))),
                                                patch_channels=int(meta.get("patch_channels", 3))))
        self.odometry_head = bool(self.meta.get("backbone_heads", {}).get("odometry", True))
        self._reset()

    def _reset(self) -> None:
        from localizers.implicit.odometry import FrameWindow, PlanarOdometry

        super()._reset()
        c: LoGoConfig = self.config  # type: ignore[assignment]
        self._window = FrameWindow(self.model.backbone.config.window)
        self._odometry = PlanarOdometry(c.max_step_translation, c.max_step_rotation)
        # geometry memory: (point features (P, C_b), patch points (P, 3) in that frame's chassis, own pose then)
        self._memory: deque[tuple[torch.Tensor, np.ndarray, np.ndarray]] = deque(maxlen=self.model.memory[-1] + 1)
        self._rays = None
        self._wheel: np.ndarray | None = None  # the last frame's wheel odometry (single-frame backbone)
        self.last_inputs: dict[str, Any] | None = None  # the last planning context's inputs (None: none made)

    @property
    def pose(self) -> np.ndarray:
        """The planner's own ``T_start_base`` (x, y, yaw), chained from the backbone's odometry."""
        return self._odometry.pose

    @pose.setter
    def pose(self, value: np.ndarray) -> None:
        self._odometry.pose = np.asarray(value, dtype=np.float64).reshape(3)

    def pose_estimate(self) -> SE2 | None:
        """The chained chassis pose :attr:`pose` as an SE2 ``T_start_base`` (None before the first frame)."""
        return SE2.from_xytheta(self.pose) if self.steps else None

    def plan(self, frame: Any, estimate: Any = None) -> Plan:
        """Plan from the frame alone (``estimate`` is ignored: no external localizer)."""
        return self.plan_one(frame, estimate)

    def plan_begin(self, frame: Any, estimate: Any = None) -> Plan | Pending:
        """:meth:`plan` up to the planning context (see :meth:`LearnedPlanner.plan_begin`)."""
        if self.camera is None:
            raise RuntimeError("LoGoPlanner.plan() called before reset(camera, mount, goal_start)")
        t0 = time.perf_counter()
        self.steps += 1
        self.last_inputs = None
        with torch.inference_mode():
            feats = self._features(frame)
        goal = self.goal_current()
        if feats is None:
            p = self._turn_in_place(goal, np.zeros((0, 0, 3)), np.zeros(0), {"reason": "bad frame"})
        elif float(np.hypot(*goal)) <= self.config.goal_tolerance:
            p = Plan(np.zeros((1, 3)), status=PlanStatus.REACHED, cost=0.0)
        else:
            with torch.inference_mode():
                hc = self.model.head.cfg
                pf, xyz = self._geometry_memory()
                gf = torch.from_numpy(goal_token_features(goal, hc.goal_scale))[None].to(self.device)
                ctx = self.model.context(feats["pose_features"], pf, xyz, gf)
            # what this step's context was made of (eval.dagger labels the states the policy visits)
            self.last_inputs = {"pose_features": feats["pose_features"][0], "point_features": pf[0],
                                "patch_points": xyz[0], "goal": goal.copy()}
            return Pending(self, ctx, goal, {"pose": self.pose.copy()}, time.perf_counter() - t0)
        p.goal = goal
        p.info.setdefault("pose", self.pose.copy())
        p.seconds = time.perf_counter() - t0
        return p

    def plan_end(self, pending: Pending, actions: torch.Tensor, scores: torch.Tensor) -> Plan:
        p = super().plan_end(pending, actions, scores)
        p.info.setdefault("pose", self.pose.copy())
        return p

    def _geometry_memory(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Point features ``(1, M, P, C_b)`` and patch points ``(1, M, P, 3)`` of the windows ``memory``
        frames back (the oldest one while the history is shorter), the points moved into the current
        chassis frame with the planner's own odometry."""
        feats, pts = [], []
        cur = SE2.from_xytheta(self.pose).inverse()
        for o in self.model.memory:
            f, xyz, pose = self._memory[max(len(self._memory) - 1 - o, 0)]
            rel = (cur @ SE2.from_xytheta(pose)).xytheta  # that chassis frame in the current one
            feats.append(f)
            pts.append(torch.from_numpy(move_planar(xyz, rel).astype(np.float32)))
        return torch.stack(feats)[None], torch.stack(pts)[None].to(self.device)

    def goal_current(self) -> np.ndarray:
        """The goal in the current chassis frame through the planner's own odometry."""
        return self._odometry.goal_in(self.goal_start)

    def _features(self, frame: Any) -> dict[str, torch.Tensor] | None:
        from localizers.implicit.preprocess import ray_grid, resize_rgbd

        bb = self.model.backbone
        cfg = bb.config
        try:
            depth = np.asarray(frame.depth, dtype=np.float32)
            rgb, d = resize_rgbd(np.asarray(frame.rgb), depth, cfg.width, cfg.height)
        except Exception:
            if cfg.window < 2:  # the wheels still measure the motion
                self._advance_wheel(frame)
            else:
                self._odometry.coast()
            return None
        if self._rays is None:
            self._rays = torch.from_numpy(ray_grid(self.camera.resized(cfg.width, cfg.height))).to(self.device)
        first = len(self._window) == 0
        r, dd = self._window.push(rgb, d)
        f = backbone_features(bb, r.to(self.device), dd.to(self.device), self._rays, self.odometry_head)
        if cfg.window < 2:
            self._advance_wheel(frame)
        elif not first:
            inc = self._odometry.increment(f["previous"][0].double().cpu().numpy())  # T_{k-1}_k
            self._odometry.advance(inc if self._odometry.plausible(inc) else self._odometry.velocity)
        self._memory.append((f["point_features"][0], f["patch_points"][0].double().cpu().numpy(), self.pose.copy()))
        return f

    def _advance_wheel(self, frame: Any) -> None:
        """A single-frame backbone has no odometry: chain the base's wheel odometry instead (the increment
        ``xytheta_between(previous reading, this reading)``; a frame without a reading repeats the last
        increment; the first reading only starts the chain)."""
        from logogeo.lie.matrix import xytheta_between

        odo = getattr(frame, "odometry", None)
        if odo is None:
            self._odometry.coast()
            return
        odo = np.asarray(odo, dtype=np.float64).reshape(3)
        if self._wheel is not None:
            self._odometry.advance(xytheta_between(self._wheel, odo))
        self._wheel = odo
