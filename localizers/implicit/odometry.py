"""The implicit model's odometry chain: the one copy that :class:`~localizers.implicit.ImplicitLocalizer`
and the end-to-end ``logoplanner`` (:mod:`planners.logoplanner`) both run.

Per frame, top to bottom:

1. :class:`FrameWindow`: the resampled ``(rgb, depth)`` is appended to the window of the last ``N``
   frames (the first windows repeat the first frame) and the window becomes the model's input batch;
2. :func:`previous_chassis`: from the model's outputs, the previous frame's chassis pose
   ``T_k_{k-1}`` (x, y, yaw) in the current chassis frame: the chassis (odometry) head, or for a
   checkpoint trained ``--no-odometry`` the planar part of the camera head's relative pose;
3. :class:`PlanarOdometry`: the increment ``T_{k-1}_k = inverse(T_k_{k-1})`` is checked against the
   step limits and chained, ``T_start_base_k = T_start_base_{k-1} @ T_{k-1}_k``; a failed frame
   repeats the last good increment (constant velocity). The goal, given once in the start chassis
   frame, is moved into the current one with the chained pose.

torch is needed for :class:`FrameWindow` and :func:`previous_chassis` only.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from logogeo.lie import SE2
from logogeo.lie.matrix import planar_of, rigid_inverse, xytheta_act_inverse

__all__ = ["FrameWindow", "PlanarOdometry", "previous_chassis"]


class FrameWindow:
    """The last ``window`` resampled frames ``(rgb uint8 (H, W, 3), depth float32 (H, W))``."""

    def __init__(self, window: int) -> None:
        self.window = int(window)
        self.frames: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.window)

    def __len__(self) -> int:
        return len(self.frames)

    def push(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[Any, Any]:
        """Append a frame; the window as the model's input: ``rgb (1, N, H, W, 3)`` float in [0, 1] and
        ``depth (1, N, H, W)`` (torch), the oldest frame repeated while fewer than ``N`` were seen."""
        import torch

        self.frames.append((rgb, depth))
        items = list(self.frames)
        items = [items[0]] * (self.window - len(items)) + items
        r = torch.from_numpy(np.stack([i[0] for i in items])[None]).float().div_(255.0)
        d = torch.from_numpy(np.stack([i[1] for i in items])[None])
        return r, d

    def pop(self) -> None:
        """Drop the newest frame (one the localizer rejected: it must not stay the reference)."""
        self.frames.pop()


def previous_chassis(out: dict[str, Any], odometry_head: bool = True) -> Any:
    """The previous frame's chassis pose ``(B, 3)`` (x, y, yaw) in the current chassis frame, from the
    model's outputs (torch): the chassis head, or (``odometry_head=False``) the planar part of
    ``T_L_cam[-2] @ inverse(T_L_cam[-1])`` from the camera head, in float64.

    A single-frame backbone (window 1) has no previous frame: ValueError (``logoplanner`` takes
    the wheel odometry of the frames instead, :class:`planners.logoplanner.LoGoPlanner`)."""
    if out["T_L_cam"].shape[1] < 2:
        raise ValueError("a single-frame backbone (window 1) gives no chassis odometry")
    if odometry_head:
        return out["chassis"][:, -2]
    T = out["T_L_cam"].double()
    return planar_of(T[:, -2] @ rigid_inverse(T[:, -1]))


class PlanarOdometry:
    """The chained planar chassis pose ``T_start_base`` (x, y, yaw) and the last good increment.

    Args:
        max_step_translation, max_step_rotation: an increment beyond these (metres, radians per frame)
            is implausible (:meth:`plausible`).
    """

    def __init__(self, max_step_translation: float, max_step_rotation: float) -> None:
        self.max_step_translation = float(max_step_translation)
        self.max_step_rotation = float(max_step_rotation)
        self.reset()

    def reset(self) -> None:
        """Back to the start frame, at rest."""
        self.pose = np.zeros(3)
        self.velocity = np.zeros(3)

    @staticmethod
    def increment(previous: np.ndarray) -> np.ndarray:
        """``T_{k-1}_k`` (x, y, yaw) from the previous chassis pose ``T_k_{k-1}`` in the current frame."""
        return SE2.from_xytheta(np.asarray(previous, dtype=np.float64)).inverse().xytheta

    def plausible(self, inc: np.ndarray) -> bool:
        """Finite and within the step limits."""
        return bool(np.all(np.isfinite(inc)) and math.hypot(inc[0], inc[1]) <= self.max_step_translation
                    and abs(inc[2]) <= self.max_step_rotation)

    def advance(self, inc: np.ndarray) -> None:
        """Chain the increment ``T_{k-1}_k``; it becomes the velocity."""
        self.pose = (SE2.from_xytheta(self.pose) @ SE2.from_xytheta(inc)).xytheta
        self.velocity = inc

    def coast(self) -> None:
        """A frame without a usable increment: repeat the last good one (constant velocity)."""
        self.pose = (SE2.from_xytheta(self.pose) @ SE2.from_xytheta(self.velocity)).xytheta

    def goal_in(self, goal_start: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """The goal ``(x, y)`` given in the start chassis frame, in the chassis frame ``pose`` (default:
        the current one)."""
        p = self.pose if pose is None else np.asarray(pose, dtype=np.float64)
        return xytheta_act_inverse(p, np.asarray(goal_start, dtype=np.float64))
