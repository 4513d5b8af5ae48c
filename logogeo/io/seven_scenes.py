"""Reader for the Microsoft 7-Scenes layout.

A sequence folder (``seq-01`` of a scene, or the sample in ``shared/data/7scenes_500``) holds, per
frame number ``XXXXXX`` (six digits, not necessarily starting at 0 or contiguous):

- ``frame-XXXXXX.color.png`` (or ``.jpg``): 640x480 RGB;
- ``frame-XXXXXX.depth.png``: 16-bit depth in millimetres; 0 and 65535 are invalid. 7-Scenes
  depth is *not* registered to colour (the sensors are a few cm apart): the frame treats it as
  registered, which is what the usual benchmarks do;
- ``frame-XXXXXX.pose.txt``: a 4x4 camera-to-world matrix ``T_world_cam`` (KinectFusion).
  Non-finite entries mean no pose for that frame.

and optionally ``camera-intrinsics.txt`` (a 3x3 K ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, checked by
:meth:`logogeo.camera.PinholeCamera.from_K`: a skew or another last row is a SequenceError naming the
file); without it the published 7-Scenes
intrinsics fx = fy = 585, cx = 320, cy = 240 are used. Intrinsics for 640x480 (the file's,
recognised by a principal point that does not fit smaller images, or the default) are rescaled
to images of another size when the ratio is exact (320x240: by 1/2), and rejected otherwise.
There are no timestamps: frame number n gets ``n / fps`` seconds (30 Hz). The camera is hand-held: there is no mount
(``meta["platform"] = "hand-held"``).
"""

from __future__ import annotations

import io
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from logogeo._text import read_text

from ._util import (
    camera_at_size,
    camera_from_intrinsics,
    check_camera_option,
    check_files_exist,
    check_fps,
    check_pose_matrices,
    numbered_files,
    numbered_frames,
    sequence_folder,
)
from .frames import FileSequence, SequenceError

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera

__all__ = ["read_seven_scenes", "SEVEN_SCENES_INTRINSICS", "SEVEN_SCENES_DEPTH_SCALE", "is_seven_scenes"]

SEVEN_SCENES_DEPTH_SCALE = 1000.0
"""Raw depth units per metre (millimetres)."""

SEVEN_SCENES_INTRINSICS = (585.0, 585.0, 320.0, 240.0)
"""(fx, fy, cx, cy) at 640x480, used where ``camera-intrinsics.txt`` is absent."""

SEVEN_SCENES_SIZE = (640, 480)
"""The sensor's image size (width, height), for which ``camera-intrinsics.txt`` is written."""

_COLOR_RE = re.compile(r"^frame-(\d+)\.color\.(png|jpg|jpeg)$", re.IGNORECASE)


def is_seven_scenes(folder: Path) -> bool:
    """Whether ``folder`` looks like a 7-Scenes sequence (has ``frame-*.color.*`` files)."""
    try:
        return any(_COLOR_RE.match(e.name) for e in os.scandir(folder))
    except OSError:
        return False


def _read_matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    text = read_text(path, SequenceError, f"{shape[0]}x{shape[1]} matrix file")
    try:
        m = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise SequenceError(f"{path}: not a {shape[0]}x{shape[1]} matrix of numbers ({exc})") from None
    if m.shape != shape:
        raise SequenceError(f"{path}: expected a {shape[0]}x{shape[1]} matrix, got shape {m.shape}")
    return m


def read_seven_scenes(
    path: str | os.PathLike[str],
    *,
    camera: PinholeCamera | None = None,
    fps: float = 30.0,
    depth_scale: float = SEVEN_SCENES_DEPTH_SCALE,
    name: str | None = None,
    bad_frames: str = "raise",
) -> FileSequence:
    """Open a 7-Scenes sequence folder (lazy: images are read when a frame is accessed).

    Args:
        path: the folder with ``frame-XXXXXX.{color.png|color.jpg,depth.png,pose.txt}``.
        camera: intrinsics override (default: ``camera-intrinsics.txt`` or 585/585/320/240,
            with the size of the first colour image).
        fps: frame rate used to synthesise timestamps ``frame_number / fps``.
        depth_scale: raw depth units per metre (1000: millimetres).
        name: the sequence name (default: the folder name).
        bad_frames: ``"raise"`` (default: a frame whose image cannot be read raises, naming the
            file) or ``"lost"`` (the frame comes back black with all-0 depth, which a localizer
            reports as LOST, and ``frame.read_error`` says why).

    Frames are sorted by frame number. ``meta`` holds ``layout="7scenes"``, ``depth_scale``,
    ``frame_numbers``, ``camera_source`` (``"file"``, ``"default"`` or ``"option"``) and
    ``platform="hand-held"``.
    """
    folder = sequence_folder(path, "7-Scenes")
    check_camera_option(camera)
    check_fps(fps)
    colors = numbered_files(folder, _COLOR_RE, "colour images")
    if not colors:
        raise SequenceError(f"{folder}: not a 7-Scenes folder: no frame-XXXXXX.color.png/.jpg files")
    numbers, rgb_files, depth_files = numbered_frames(colors, lambda n: folder / f"frame-{n:06d}.depth.png", folder)
    pose_files = [folder / f"frame-{n:06d}.pose.txt" for n in numbers]

    have_pose = [p.is_file() for p in pose_files]
    poses = None
    if any(have_pose):
        if not all(have_pose):
            check_files_exist(pose_files, "pose", folder)
        poses = np.stack([_read_matrix(p, (4, 4)) for p in pose_files])
        poses = check_pose_matrices(poses, [str(p) for p in pose_files])

    if camera is None:
        from ._images import image_size

        width, height = image_size(rgb_files[0])
        k_path = folder / "camera-intrinsics.txt"
        if k_path.is_file():
            camera = camera_from_intrinsics(_read_matrix(k_path, (3, 3)), width, height, str(k_path),
                                            native=SEVEN_SCENES_SIZE)
            source = "file"
        else:
            camera = camera_at_size(SEVEN_SCENES_INTRINSICS, width, height, SEVEN_SCENES_SIZE,
                                    f"{folder}: the default 7-Scenes intrinsics")
            source = "default"
    else:
        source = "option"

    return FileSequence(
        rgb_files=rgb_files,
        depth_files=depth_files,
        depth_scale=depth_scale,
        depth_invalid=(65535,),
        name=name or folder.resolve().name,
        camera=camera,
        timestamps=np.asarray(numbers, dtype=np.float64) / float(fps),
        poses=poses,
        mount=None,
        meta={
            "layout": "7scenes",
            "depth_scale": float(depth_scale),
            "frame_numbers": numbers,
            "camera_source": source,
            "fps": float(fps),
            "platform": "hand-held",
        },
        path=folder,
        bad_frames=bad_frames,
    )
