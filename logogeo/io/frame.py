"""One RGB-D observation, :class:`RGBDFrame` (what a :class:`~logogeo.io.RGBDSequence` yields and
what the closed loop renders).

Conventions (``docs/conventions.md``): timestamps in seconds, depth in float32 metres with 0
meaning invalid, the camera frame is OpenCV's (x right, y down, z forward), and ``T_world_cam``
is the pose of the camera in the world frame (``p_world = T_world_cam @ p_cam``).

Ground truth on a frame is privileged: experiments hand methods :meth:`RGBDFrame.without_truth`
copies (see :func:`localizers.base.feed`).
"""

from __future__ import annotations

import copy
import math
import operator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.lie import SE3

__all__ = ["RGBDFrame"]


def _readonly(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, eq=False, repr=False)
class RGBDFrame:
    """One RGB-D observation.

    Attributes:
        timestamp: acquisition time in seconds (float, finite).
        rgb: ``(H, W, 3)`` ``uint8`` colour image in RGB order.
        depth: ``(H, W)`` ``float32`` depth along the optical axis (z) in metres; 0 marks an
            invalid pixel. Any floating dtype is accepted and converted to float32; integer
            (raw) depth is rejected: convert it with :func:`logogeo.camera.depth_to_metres`.
        camera: the :class:`~logogeo.camera.PinholeCamera` of the images (its width and height
            must equal ``W`` and ``H``). Depth is assumed registered to the colour image.
        T_world_cam: ground-truth pose of the camera in the world frame (an un-batched
            :class:`~logogeo.lie.SE3`), or None where the dataset has none for this frame.
            Privileged: an experiment hands every method :meth:`without_truth` copies (the
            oracle gets the truth through :func:`localizers.base.feed`, not through the frame).
        index: position of the frame in the sequence it was read from (a slice of a sequence
            keeps the positions of the original).
        read_error: None, or why the images could not be read (a sequence opened with
            ``bad_frames="lost"``): then rgb is black and depth all 0, which a localizer reports
            as LOST.
        odometry: the base's wheel-odometry reading, or None (no wheels: hand-held data, TUM,
            7-Scenes): the **cumulative** odometry pose ``(x, y, theta)`` (float64, metres and
            radians) of the chassis in the odometry frame, i.e. the measured (noisy) planar
            increments integrated since the start of the recording (the chassis frame of its
            first frame). It is a measurement, not ground truth: what a robot's wheel encoders
            report. Cumulative rather than per-frame increments so that a dropped or LOST frame
            loses nothing: the motion between any two frames ``i < j`` is
            ``xytheta_between(odometry_i, odometry_j)``. Filled by the simulator's world
            (:attr:`logogeo.sim.World.odometry`) and, for the project's sequences, by the reader
            from the sidecar's recorded increments ``odometry``.

    The image arrays are stored as read-only views: a frame is immutable like the Lie group
    types, so frames can be shared between a localizer and a planner safely. Copy an array
    (``frame.depth.copy()``) to modify it.
    """

    timestamp: float
    rgb: np.ndarray
    depth: np.ndarray
    camera: PinholeCamera
    T_world_cam: SE3 | None = None
    index: int = 0
    read_error: str | None = None
    odometry: np.ndarray | None = None

    def __post_init__(self) -> None:
        try:
            ts = float(self.timestamp)
        except (TypeError, ValueError):
            raise TypeError(f"RGBDFrame.timestamp must be a number of seconds, got {self.timestamp!r}") from None
        if not math.isfinite(ts):
            raise ValueError(f"RGBDFrame.timestamp must be finite, got {ts}")
        object.__setattr__(self, "timestamp", ts)
        try:
            object.__setattr__(self, "index", operator.index(self.index))
        except TypeError:
            raise TypeError(f"RGBDFrame.index must be an integer, got {self.index!r}") from None

        rgb = self.rgb
        if not isinstance(rgb, np.ndarray):
            raise TypeError(f"RGBDFrame.rgb must be a numpy array, got {type(rgb).__name__}")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"RGBDFrame.rgb must have shape (H, W, 3), got {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise ValueError(f"RGBDFrame.rgb must have dtype uint8, got {rgb.dtype}")
        height, width = rgb.shape[:2]

        depth = self.depth
        if not isinstance(depth, np.ndarray):
            raise TypeError(f"RGBDFrame.depth must be a numpy array, got {type(depth).__name__}")
        if depth.shape != (height, width):
            raise ValueError(
                f"RGBDFrame.depth must have shape (H, W) = {(height, width)} like rgb, got {depth.shape}"
            )
        if not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(
                f"RGBDFrame.depth must be float metres (float32), got dtype {depth.dtype}; "
                "convert raw depth with logogeo.camera.depth_to_metres(raw, scale)"
            )
        if depth.dtype != np.float32:
            depth = depth.astype(np.float32)
        if depth.size and not (np.isfinite(depth).all() and depth.min() >= 0.0):
            raise ValueError("RGBDFrame.depth must be finite and >= 0 metres (use 0 for invalid pixels)")

        cam = self.camera
        cam_w, cam_h = getattr(cam, "width", None), getattr(cam, "height", None)
        if cam_w is None or cam_h is None:
            raise TypeError(f"RGBDFrame.camera must be a PinholeCamera, got {type(cam).__name__}")
        if (int(cam_w), int(cam_h)) != (width, height):
            raise ValueError(
                f"RGBDFrame.camera is {int(cam_w)}x{int(cam_h)} but the images are {width}x{height} (W x H)"
            )

        pose = self.T_world_cam
        if pose is not None:
            from logogeo.lie import SE3

            if not isinstance(pose, SE3):
                raise TypeError(f"RGBDFrame.T_world_cam must be an SE3 or None, got {type(pose).__name__}")
            if tuple(pose.shape) != ():
                raise ValueError(f"RGBDFrame.T_world_cam must be a single pose, got batch shape {tuple(pose.shape)}")

        odo = self.odometry
        if odo is not None:
            if hasattr(odo, "xytheta"):  # an SE2
                odo = odo.xytheta
            odo = np.array(odo, dtype=np.float64).reshape(-1)
            if odo.shape != (3,) or not np.isfinite(odo).all():
                raise ValueError(f"RGBDFrame.odometry must be a finite (x, y, theta) or None, got {self.odometry!r}")
            object.__setattr__(self, "odometry", _readonly(odo))

        object.__setattr__(self, "rgb", _readonly(rgb))
        object.__setattr__(self, "depth", _readonly(depth))

    def without_truth(self) -> RGBDFrame:
        """This frame with ``T_world_cam=None``: what every non-privileged method receives.

        A shallow copy (the read-only image arrays are shared, nothing is validated again), so it
        costs nothing per frame.
        """
        if self.T_world_cam is None:
            return self
        out = copy.copy(self)
        object.__setattr__(out, "T_world_cam", None)
        return out

    @property
    def width(self) -> int:
        """Image width W in pixels."""
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        """Image height H in pixels."""
        return int(self.rgb.shape[0])

    def __repr__(self) -> str:
        pose = "None" if self.T_world_cam is None else "SE3"
        return (
            f"RGBDFrame(index={self.index}, timestamp={self.timestamp:.6f}, "
            f"rgb={self.height}x{self.width}x3 uint8, depth={self.height}x{self.width} float32, "
            f"T_world_cam={pose}, odometry={'None' if self.odometry is None else 'xytheta'})"
        )


