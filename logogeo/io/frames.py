"""What a dataset yields: :class:`RGBDFrame` (defined in :mod:`logogeo.io.frame`, re-exported here), and the
lazy :class:`RGBDSequence` of them.

Conventions (``docs/conventions.md``): timestamps in seconds, depth in float32 metres with 0
meaning invalid, the camera frame is OpenCV's (x right, y down, z forward), and
``T_world_cam`` is the pose of the camera in the world frame (it maps camera coordinates into
world coordinates, ``p_world = T_world_cam @ p_cam``).

A :class:`RGBDSequence` knows its timestamps, its ground-truth poses, its camera and its mount when
it is opened; the images of a frame are read from disk only when that frame is accessed, so a
sequence of thousands of frames opens in milliseconds and iterating it holds one frame at a time.
"""

from __future__ import annotations

import math
import operator
import os
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, overload

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.lie import SE3
    from logogeo.mount import CameraMount
    from logogeo.trajectory import Trajectory

from logogeo.io._errors import SequenceError
from logogeo.io.frame import RGBDFrame, _readonly

__all__ = ["RGBDFrame", "RGBDSequence", "FileSequence", "InMemorySequence", "SequenceError", "BAD_FRAMES"]

BAD_FRAMES = ("raise", "lost")
"""What a sequence does with a frame whose images cannot be read (see :class:`RGBDSequence`)."""


def _pose_from_matrix(m: np.ndarray) -> SE3:
    from logogeo.lie import SE3

    return SE3.from_matrix(np.asarray(m, dtype=np.float64), project=True)


class RGBDSequence(ABC):
    """A lazy, indexable sequence of :class:`RGBDFrame` (abstract base).

    ``len(seq)``, ``seq[i]`` (negative indices allowed), ``seq[a:b:c]`` (a lazy view, itself an
    RGBDSequence, whose frames keep their original ``index``) and ``for frame in seq`` read images
    on access only.

    Subclasses call ``RGBDSequence.__init__`` with the per-frame metadata and implement
    :meth:`_read_images`, which returns the colour image (``(H, W, 3)`` uint8 RGB) and the depth
    (``(H, W)`` float32 metres) of frame ``i``.

    Attributes:
        name: a short name (by default the folder name).
        camera: the :class:`~logogeo.camera.PinholeCamera` of every frame.
        mount: the :class:`~logogeo.mount.CameraMount` of the camera on the chassis, or None
            (hand-held data, or a mount that is not yaw-free).
        meta: a dict of layout-specific information (always has ``"layout"``; the readers also set
            ``"platform"``: "ground-robot" or "hand-held", see :data:`logogeo.io.PLATFORMS`).
        path: the folder it was read from, or None.
        bad_frames: ``"raise"`` (a frame whose images cannot be read raises, naming the file) or
            ``"lost"`` (it is returned black with all-0 depth and ``frame.read_error`` set).
        timestamps: ``(N,)`` float64 frame timestamps in seconds.
    """

    def __init__(
        self,
        *,
        name: str,
        camera: PinholeCamera,
        timestamps: np.ndarray,
        poses: np.ndarray | None = None,
        mount: CameraMount | None = None,
        meta: dict[str, Any] | None = None,
        path: str | os.PathLike[str] | None = None,
        indices: np.ndarray | None = None,
        bad_frames: str = "raise",
    ) -> None:
        """
        Args:
            name: the sequence's name.
            camera: intrinsics and image size shared by all frames.
            timestamps: ``(N,)`` seconds.
            poses: ``(N, 4, 4)`` camera-to-world matrices ``T_world_cam``, rows of NaN where a
                frame has no ground truth; None when there is no ground truth at all.
            mount: the camera mount, or None.
            meta: free-form information about the sequence.
            path: the folder on disk, if any.
            indices: ``(N,)`` the ``index`` reported by each frame (default ``0..N-1``).
            bad_frames: ``"raise"`` or ``"lost"``, see the class attributes.
        """
        if bad_frames not in BAD_FRAMES:
            raise ValueError(f"bad_frames must be one of {BAD_FRAMES}, got {bad_frames!r}")
        self._bad_frames = bad_frames
        ts = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        n = ts.shape[0]
        if poses is not None:
            poses = np.asarray(poses, dtype=np.float64)
            if poses.shape != (n, 4, 4):
                raise ValueError(f"poses must have shape (N, 4, 4) = {(n, 4, 4)}, got {poses.shape}")
        self._name = str(name)
        self._camera = camera
        self._timestamps = _readonly(ts)
        self._poses = poses
        self._mount = mount
        self._meta: dict[str, Any] = dict(meta or {})
        self._path = None if path is None else Path(path)
        self._indices = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64).reshape(-1)
        if self._indices.shape != (n,):
            raise ValueError(f"indices must have shape (N,) = ({n},), got {self._indices.shape}")
        self._odometry: np.ndarray | None = None

    def _set_odometry(self, odometry: np.ndarray | None) -> None:
        """Attach the recorded wheel odometry: ``(N, 3)`` cumulative poses ``(x, y, theta)``, one per
        frame (see :attr:`RGBDFrame.odometry`), or None. Readers call this once after opening."""
        if odometry is not None:
            odometry = np.asarray(odometry, dtype=np.float64)
            if odometry.shape != (len(self), 3) or not np.isfinite(odometry).all():
                raise ValueError(f"odometry must be finite with shape (N, 3) = ({len(self)}, 3), got {odometry.shape}")
            odometry = _readonly(odometry)
        self._odometry = odometry

    def odometry(self, i: int) -> np.ndarray | None:
        """The wheel-odometry pose ``(x, y, theta)`` of frame ``i`` (:attr:`RGBDFrame.odometry`), or None."""
        i = self._normalise_index(i)
        return None if self._odometry is None else self._odometry[i]

    # -- what a subclass provides ---------------------------------------------------------
    @abstractmethod
    def _read_images(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Colour ``(H, W, 3)`` uint8 RGB and depth ``(H, W)`` float32 metres of frame ``i``
        (``0 <= i < len(self)``)."""

    # -- attributes ------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self._name

    @property
    def camera(self) -> PinholeCamera:
        return self._camera

    @property
    def mount(self) -> CameraMount | None:
        return self._mount

    @property
    def meta(self) -> dict[str, Any]:
        return self._meta

    @property
    def path(self) -> Path | None:
        return self._path

    @property
    def bad_frames(self) -> str:
        return self._bad_frames

    @property
    def timestamps(self) -> np.ndarray:
        """``(N,)`` float64 frame timestamps in seconds (read-only)."""
        return self._timestamps

    @property
    def has_groundtruth(self) -> bool:
        """Whether at least one frame has a ground-truth pose."""
        return self._poses is not None and bool(np.isfinite(self._poses[:, 0, 0]).any())

    def pose(self, i: int) -> SE3 | None:
        """Ground-truth ``T_world_cam`` of frame ``i`` without reading its images, or None."""
        i = self._normalise_index(i)
        if self._poses is None or not np.isfinite(self._poses[i, 0, 0]):
            return None
        return _pose_from_matrix(self._poses[i])

    @cached_property
    def groundtruth(self) -> Trajectory | None:
        """Ground-truth camera poses ``T_world_cam`` at the frame timestamps, as a
        :class:`~logogeo.trajectory.Trajectory` (only the frames that have one), or None."""
        if not self.has_groundtruth:
            return None
        from logogeo.lie import SE3
        from logogeo.trajectory import Trajectory

        assert self._poses is not None
        ok = np.isfinite(self._poses[:, 0, 0])
        return Trajectory(np.array(self._timestamps[ok]), SE3.from_matrix(self._poses[ok], project=True))

    # -- container protocol ----------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._timestamps.shape[0])

    def _normalise_index(self, i: int) -> int:
        try:
            i = operator.index(i)
        except TypeError:
            raise TypeError(f"sequence indices must be integers or slices, not {type(i).__name__}") from None
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"frame index out of range for a sequence of {n} frames")
        return i

    @overload
    def __getitem__(self, key: int) -> RGBDFrame: ...

    @overload
    def __getitem__(self, key: slice) -> RGBDSequence: ...

    def __getitem__(self, key: int | slice) -> RGBDFrame | RGBDSequence:
        if isinstance(key, slice):
            return _SequenceSlice(self, np.arange(len(self))[key])
        i = self._normalise_index(key)
        error = None
        try:
            rgb, depth = self._read_images(i)
        except (OSError, ValueError) as exc:  # a missing, truncated or corrupt image file
            if self._bad_frames == "raise":
                raise
            error = f"{type(exc).__name__}: {exc}"
            rgb = np.zeros((self._camera.height, self._camera.width, 3), np.uint8)
            depth = np.zeros((self._camera.height, self._camera.width), np.float32)
        return RGBDFrame(
            timestamp=float(self._timestamps[i]),
            rgb=rgb,
            depth=depth,
            camera=self._camera,
            T_world_cam=self.pose(i),
            index=int(self._indices[i]),
            read_error=error,
            odometry=self.odometry(i),
        )

    def __iter__(self) -> Iterator[RGBDFrame]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        cam = self._camera
        size = f"{getattr(cam, 'width', '?')}x{getattr(cam, 'height', '?')}"
        return (
            f"{type(self).__name__}(name={self._name!r}, frames={len(self)}, camera={size}, "
            f"groundtruth={self.has_groundtruth}, mount={self._mount is not None}, "
            f"layout={self._meta.get('layout')!r})"
        )


class _SequenceSlice(RGBDSequence):
    """A lazy view of some frames of another sequence."""

    def __init__(self, parent: RGBDSequence, positions: np.ndarray) -> None:
        self._parent = parent
        self._positions = positions
        poses = None if parent._poses is None else parent._poses[positions]
        super().__init__(
            name=parent.name,
            camera=parent.camera,
            timestamps=np.asarray(parent.timestamps)[positions],
            poses=poses,
            mount=parent.mount,
            meta=parent.meta,
            path=parent.path,
            indices=parent._indices[positions],
            bad_frames=parent.bad_frames,
        )
        if parent._odometry is not None:
            self._set_odometry(parent._odometry[positions])

    def _read_images(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        return self._parent._read_images(int(self._positions[i]))


class InMemorySequence(RGBDSequence):
    """A sequence of frames already in memory (tests, simulation, small experiments).

    Args:
        frames: the frames, all with the same camera; each keeps its own ``index``.
        name, mount, meta: as :class:`RGBDSequence` (``meta["layout"]`` is ``"memory"``).
    """

    def __init__(
        self,
        frames: Iterable[RGBDFrame],
        *,
        name: str = "memory",
        mount: CameraMount | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self._frames = list(frames)
        if not self._frames:
            raise ValueError("InMemorySequence needs at least one frame")
        camera = self._frames[0].camera
        for k, f in enumerate(self._frames):
            if not isinstance(f, RGBDFrame):
                raise TypeError(f"frame {k}: expected an RGBDFrame, got {type(f).__name__}")
            if f.camera != camera:
                raise ValueError(f"frame {k}: camera {f.camera} differs from the first frame's {camera}")
        poses = None
        if any(f.T_world_cam is not None for f in self._frames):
            poses = np.full((len(self._frames), 4, 4), np.nan)
            for k, f in enumerate(self._frames):
                if f.T_world_cam is not None:
                    poses[k] = np.asarray(f.T_world_cam.as_matrix(), dtype=np.float64)
        super().__init__(
            name=name,
            camera=camera,
            timestamps=np.array([f.timestamp for f in self._frames]),
            poses=poses,
            mount=mount,
            meta={"layout": "memory", **(meta or {})},
            indices=np.array([f.index for f in self._frames]),
        )
        if all(f.odometry is not None for f in self._frames):  # wheel odometry on every frame
            self._set_odometry(np.stack([f.odometry for f in self._frames]))

    def _read_images(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        f = self._frames[i]
        return f.rgb, f.depth

    def pose(self, i: int) -> SE3 | None:
        return self._frames[self._normalise_index(i)].T_world_cam


@dataclass(frozen=True)
class _FrameFiles:
    rgb: Path
    depth: Path


class FileSequence(RGBDSequence):
    """A sequence whose frames are image files on disk (every layout logogeo reads).

    Args:
        rgb_files, depth_files: one colour and one depth file per frame.
        depth_scale: raw depth units per metre (``metres = raw / depth_scale``).
        depth_invalid: raw values, besides 0, that mark invalid depth (e.g. 65535 in 7-Scenes).
        other keyword arguments: as :class:`RGBDSequence`.
    """

    def __init__(
        self,
        *,
        rgb_files: list[Path],
        depth_files: list[Path],
        depth_scale: float,
        depth_invalid: tuple[int, ...] = (),
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if not (len(rgb_files) == len(depth_files) == len(self)):
            raise ValueError(
                f"{len(rgb_files)} colour and {len(depth_files)} depth files for {len(self)} timestamps"
            )
        if not (depth_scale > 0 and math.isfinite(depth_scale)):
            raise ValueError(f"depth_scale must be a positive number of units per metre, got {depth_scale}")
        self._files = [_FrameFiles(Path(r), Path(d)) for r, d in zip(rgb_files, depth_files)]
        self._depth_scale = float(depth_scale)
        self._depth_invalid = tuple(int(v) for v in depth_invalid)

    @property
    def depth_scale(self) -> float:
        """Raw depth units per metre of the depth files."""
        return self._depth_scale

    def files(self, i: int) -> tuple[Path, Path]:
        """The colour and depth file of frame ``i``."""
        f = self._files[self._normalise_index(i)]
        return f.rgb, f.depth

    def _read_images(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        from logogeo.camera import depth_to_metres

        from ._images import read_depth_raw, read_rgb

        f = self._files[i]
        rgb = read_rgb(f.rgb)
        raw = read_depth_raw(f.depth)
        if self._depth_invalid:
            raw = raw.copy()
            raw[np.isin(raw, self._depth_invalid)] = 0
        depth = np.asarray(depth_to_metres(raw, self._depth_scale), dtype=np.float32)
        if depth.shape != rgb.shape[:2]:
            raise SequenceError(
                f"frame {int(self._indices[i])}: depth {f.depth.name} is {depth.shape[1]}x{depth.shape[0]} "
                f"but colour {f.rgb.name} is {rgb.shape[1]}x{rgb.shape[0]}"
            )
        return rgb, depth

