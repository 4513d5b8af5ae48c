"""Reader for the TUM RGB-D benchmark layout.

A sequence folder (e.g. ``rgbd_dataset_freiburg1_xyz``) holds

- ``rgb.txt`` and ``depth.txt``: ``timestamp filename`` per line (``#`` comments), the files
  relative to the folder (``rgb/<ts>.png`` 640x480 colour, ``depth/<ts>.png`` 16-bit depth with
  5000 units per metre, 0 = invalid);
- optionally ``groundtruth.txt``: ``timestamp tx ty tz qx qy qz qw`` camera poses
  ``T_world_cam`` (motion capture, about 100 Hz).

Colour and depth are captured separately, so each colour image is associated with the nearest
depth image (one-to-one, ``|dt| < max_diff``, 0.02 s by default, as in TUM's ``associate.py``);
colour images without a depth partner are dropped. Each frame then takes the nearest
ground-truth pose within ``max_diff`` (evo's association, :func:`logogeo.trajectory.associate_indices`);
a frame without one has ``T_world_cam = None``.

Intrinsics are not stored in the folder: the published calibration of the Freiburg 1, 2 or 3
sensor is chosen from the folder name (``freiburg1`` / ``fr1`` ...), the ROS default
(525, 525, 319.5, 239.5) otherwise; pass ``camera=`` to override. The raw images are not
undistorted (fr1 and fr2 have small radial distortion).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._util import (
    associate_timestamps,
    camera_at_size,
    check_camera_option,
    check_files_exist,
    read_list_file,
    require_files,
    sequence_folder,
)
from .frames import FileSequence, SequenceError

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.mount import CameraMount

__all__ = ["read_tum_rgbd", "tum_platform", "freiburg_camera", "FREIBURG_INTRINSICS", "TUM_DEPTH_SCALE"]

TUM_DEPTH_SCALE = 5000.0
"""Raw depth units per metre in TUM RGB-D depth PNGs."""

FREIBURG_INTRINSICS: dict[int | None, tuple[float, float, float, float]] = {
    1: (517.3, 516.5, 318.6, 255.3),
    2: (520.9, 521.0, 325.1, 249.7),
    3: (535.4, 539.2, 320.1, 247.6),
    None: (525.0, 525.0, 319.5, 239.5),
}
"""(fx, fy, cx, cy) of the Freiburg 1/2/3 Kinects at 640x480 (TUM's published calibration);
``None`` is the ROS default used where the sensor is unknown."""

_FREIBURG_RE = re.compile(r"(?:^|[^a-z0-9])(?:freiburg|fr)_?([123])(?![0-9])")


def freiburg_sensor(name: str) -> int | None:
    """The Freiburg sensor number (1, 2, 3) named in a folder name, or None."""
    m = _FREIBURG_RE.search(name.lower())
    return int(m.group(1)) if m else None


def freiburg_camera(name_or_sensor: str | int | None, width: int = 640, height: int = 480) -> PinholeCamera:
    """The TUM calibration for a sensor number or a folder name, resized to ``width x height``."""
    sensor = freiburg_sensor(name_or_sensor) if isinstance(name_or_sensor, str) else name_or_sensor
    if sensor not in FREIBURG_INTRINSICS:
        raise ValueError(f"unknown Freiburg sensor {sensor!r}: expected 1, 2 or 3")
    return camera_at_size(FREIBURG_INTRINSICS[sensor], width, height)


def _sorted_entries(ts: np.ndarray, names: list[str]) -> tuple[np.ndarray, list[str]]:
    order = np.argsort(ts, kind="stable")
    return ts[order], [names[i] for i in order]


def _read_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps (M,), T_world_cam matrices (M, 4, 4))`` from a TUM trajectory file."""
    from logogeo.trajectory import read_tum

    try:
        traj = read_tum(path)
    except (ValueError, OSError) as exc:
        raise SequenceError(f"{path}: cannot read the ground truth: {exc}") from exc
    ts = np.asarray(traj.timestamps, dtype=np.float64).reshape(-1)
    mats = np.asarray(traj.poses.as_matrix(), dtype=np.float64).reshape(-1, 4, 4)
    return ts, mats


def open_tum_layout(
    folder: Path,
    *,
    camera: PinholeCamera,
    depth_scale: float,
    max_diff: float,
    gt_max_diff: float,
    layout: str,
    name: str,
    mount: CameraMount | None = None,
    meta: dict[str, Any] | None = None,
    pair_by_order: bool = False,
    bad_frames: str = "raise",
) -> FileSequence:
    """Open a TUM-style folder (shared by :func:`read_tum_rgbd` and the project's reader).

    ``pair_by_order`` pairs line i of rgb.txt with line i of depth.txt (the project's own files,
    written in lock-step) instead of associating timestamps.
    """
    rgb_ts, rgb_names = read_list_file(folder / "rgb.txt")
    depth_ts, depth_names = read_list_file(folder / "depth.txt")
    if rgb_ts.size == 0:
        raise SequenceError(f"{folder / 'rgb.txt'}: lists no images")
    if pair_by_order:
        if rgb_ts.size != depth_ts.size or not np.allclose(rgb_ts, depth_ts, rtol=0, atol=1e-6):
            raise SequenceError(f"{folder}: rgb.txt and depth.txt must list the same timestamps line by line")
        ia = ib = np.arange(rgb_ts.size)
    else:
        rgb_ts, rgb_names = _sorted_entries(rgb_ts, rgb_names)
        depth_ts, depth_names = _sorted_entries(depth_ts, depth_names)
        ia, ib = associate_timestamps(rgb_ts, depth_ts, max_diff)
        if ia.size == 0:
            raise SequenceError(
                f"{folder}: no colour image has a depth image within {max_diff} s (rgb.txt vs depth.txt)"
            )
    ts = rgb_ts[ia]
    rgb_files = [folder / rgb_names[i] for i in ia]
    depth_files = [folder / depth_names[j] for j in ib]
    check_files_exist(rgb_files, "colour image", folder)
    check_files_exist(depth_files, "depth image", folder)

    poses = None
    gt_path = folder / "groundtruth.txt"
    n_gt = 0
    if gt_path.is_file():
        gt_ts, gt_mats = _read_groundtruth(gt_path)
        n_gt = int(gt_ts.size)
        from logogeo.trajectory import associate_indices

        # evo's trajectory association: each frame takes the nearest ground-truth stamp.
        fa, gb = associate_indices(ts, gt_ts, max_diff=gt_max_diff)
        if fa.size:
            poses = np.full((ts.size, 4, 4), np.nan)
            poses[fa] = gt_mats[gb]

    info: dict[str, Any] = {
        "layout": layout,
        "depth_scale": float(depth_scale),
        "rgb_files": [str(p.relative_to(folder)) for p in rgb_files],
        "depth_files": [str(p.relative_to(folder)) for p in depth_files],
    }
    if not pair_by_order:
        info["unmatched_rgb"] = int(len(rgb_names) - ia.size)
        info["groundtruth_poses"] = n_gt
        info["max_diff"] = float(max_diff)
    info.update(meta or {})
    return FileSequence(
        rgb_files=rgb_files,
        depth_files=depth_files,
        depth_scale=depth_scale,
        name=name,
        camera=camera,
        timestamps=ts,
        poses=poses,
        mount=mount,
        meta=info,
        path=folder,
        bad_frames=bad_frames,
    )


def tum_platform(sequence_name: str) -> str:
    """The platform of a TUM RGB-D sequence by its name: its ``pioneer`` sequences were recorded on
    a Pioneer ground robot ("ground-robot"), all others with a hand-held Kinect ("hand-held")."""
    return "ground-robot" if "pioneer" in sequence_name.lower() else "hand-held"


def read_tum_rgbd(
    path: str | os.PathLike[str],
    *,
    camera: PinholeCamera | None = None,
    max_diff: float = 0.02,
    depth_scale: float = TUM_DEPTH_SCALE,
    name: str | None = None,
    bad_frames: str = "raise",
) -> FileSequence:
    """Open a TUM RGB-D sequence folder (lazy: images are read when a frame is accessed).

    Args:
        path: the folder holding ``rgb.txt``, ``depth.txt`` and (optionally) ``groundtruth.txt``.
        camera: intrinsics override; by default the Freiburg calibration named by the folder.
        max_diff: association tolerance in seconds, for depth-to-colour and ground-truth-to-frame.
        depth_scale: raw depth units per metre (5000 in TUM RGB-D).
        name: the sequence name (default: the folder name).
        bad_frames: ``"raise"`` (default: a frame whose image cannot be read raises, naming the
            file) or ``"lost"`` (the frame comes back black with all-0 depth, which a localizer
            reports as LOST, and ``frame.read_error`` says why).

    ``meta`` holds ``layout="tum"``, ``depth_scale``, ``sensor`` (1, 2, 3 or None),
    ``camera_source`` (``"freiburg"``, ``"default"`` or ``"option"``), the associated file names,
    ``unmatched_rgb``, ``groundtruth_poses`` (lines in groundtruth.txt) and ``platform``
    (:func:`tum_platform`: "ground-robot" for the pioneer sequences, else "hand-held").
    """
    folder = sequence_folder(path, "TUM RGB-D")
    require_files(folder, ("rgb.txt", "depth.txt"), "not a TUM RGB-D folder")
    check_camera_option(camera)
    sensor = freiburg_sensor(folder.resolve().name)
    extra: dict[str, Any] = {"sensor": sensor, "platform": tum_platform(folder.resolve().name)}
    if camera is None:
        from ._images import image_size

        rgb_ts, rgb_names = read_list_file(folder / "rgb.txt")
        if not rgb_names:
            raise SequenceError(f"{folder / 'rgb.txt'}: lists no images")
        check_files_exist([folder / rgb_names[0]], "colour image", folder)
        width, height = image_size(folder / rgb_names[0])
        camera = freiburg_camera(sensor, width, height)
        extra["camera_source"] = "freiburg" if sensor is not None else "default"
    else:
        extra["camera_source"] = "option"
    return open_tum_layout(
        folder,
        camera=camera,
        depth_scale=depth_scale,
        max_diff=max_diff,
        gt_max_diff=max_diff,
        layout="tum",
        name=name or folder.resolve().name,
        meta=extra,
        bad_frames=bad_frames,
    )
