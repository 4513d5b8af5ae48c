"""Reader for the InternData-N1 v0.1 trajectory layout (the data LoGoPlanner is trained on).

A trajectory folder holds

- ``rgb/<n>.jpg`` (or ``.png``): colour images, ``n`` = 0, 1, 2, ... (sorted numerically);
- ``depth/<n>.png``: 16-bit depth, 10000 units per metre (0 = invalid);
- ``data.json`` with

  - ``camera_trajectory``: one camera pose ``T_world_cam`` per frame number, each either a 4x4
    matrix (nested lists or 16 numbers, row-major) or ``[x, y, z, qx, qy, qz, qw]``;
  - ``camera_intrinsic``: a 3x3 K or ``{"fx", "fy", "cx", "cy"[, "width", "height"]}``;
  - ``camera_extrinsic`` (optional): the 4x4 extrinsic of the camera on the chassis. In the
    paper's convention ``T_b = T_c · T_ext`` it is ``T_cam_base`` (``docs/conventions.md``).
    With ``extrinsic="auto"`` (default) the reader checks which of the matrix or its inverse
    has the camera looking forward and upright in the chassis frame (x forward, z up) and uses
    that one; ``"T_cam_base"`` or ``"T_base_cam"`` force an interpretation. When the mount is
    yaw-free and roll-free (within 1e-3) the sequence's ``mount`` is the matching
    :class:`~logogeo.mount.CameraMount`; otherwise ``mount`` is None and ``meta["T_cam_base"]``
    keeps the 4x4 matrix;
  - ``timestamps`` (optional): one time in seconds per frame number; without it frame n is at
    ``n / fps`` seconds (10 Hz).

Other keys of data.json are kept in ``meta["data_json"]``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from logogeo.lie.matrix import rigid_inverse

from ._util import (
    camera_from_intrinsics,
    check_camera_option,
    check_fps,
    check_pose_matrices,
    load_json_object,
    numbered_files,
    numbered_frames,
    require_files,
    require_keys,
    sequence_folder,
)
from .frames import FileSequence, SequenceError

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.mount import CameraMount

__all__ = ["read_interndata", "INTERNDATA_DEPTH_SCALE", "is_interndata", "mount_from_extrinsic"]

INTERNDATA_DEPTH_SCALE = 10000.0
"""Raw depth units per metre in InternData-N1 depth PNGs."""

_NUM_RE = re.compile(r"^(\d+)\.(jpg|jpeg|png)$", re.IGNORECASE)
_KNOWN_KEYS = ("camera_trajectory", "camera_intrinsic", "camera_extrinsic", "timestamps")


def is_interndata(folder: Path) -> bool:
    """Whether ``folder`` looks like an InternData-N1 trajectory (``data.json`` and ``rgb/``)."""
    return (folder / "data.json").is_file() and (folder / "rgb").is_dir()


def _trajectory_matrices(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or not value:
        raise SequenceError(f"{where}: camera_trajectory must be a non-empty list of poses")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SequenceError(
            f"{where}: camera_trajectory entries must all be 4x4 matrices or all [x, y, z, qx, qy, qz, qw]"
        ) from None
    n = arr.shape[0]
    if arr.shape[1:] == (4, 4):
        return arr
    if arr.shape[1:] == (16,):
        return arr.reshape(n, 4, 4)
    if arr.shape[1:] == (7,):
        from logogeo.lie import SE3

        q = arr[:, 3:7]
        norm = np.linalg.norm(q, axis=1)
        if not np.all(np.isfinite(norm)) or np.any(norm < 1e-9):
            k = int(np.flatnonzero(~(np.isfinite(norm) & (norm >= 1e-9)))[0])
            raise SequenceError(f"{where}: camera_trajectory[{k}] has a zero or non-finite quaternion")
        q = q / norm[:, None]
        return np.asarray(SE3.from_quat_xyzw(q, arr[:, :3]).as_matrix(), dtype=np.float64)
    raise SequenceError(
        f"{where}: camera_trajectory entries must be 4x4 matrices or [x, y, z, qx, qy, qz, qw], "
        f"got entries of shape {arr.shape[1:]}"
    )


def _upright_score(T_base_cam: np.ndarray) -> float:
    """How well a camera pose in the chassis frame looks forward (z_c . x_b) and stands upright
    (-y_c . z_b): 2 for a level forward camera, about 0 for the transposed rotation."""
    R = T_base_cam[:3, :3]
    return float(R[0, 2] - R[2, 1])


def mount_from_extrinsic(T_base_cam: np.ndarray, tol: float = 1e-3) -> CameraMount | None:
    """The yaw-free :class:`~logogeo.mount.CameraMount` equal to ``T_base_cam`` (within ``tol``
    in rotation-matrix entries and metres), or None when the camera has yaw, roll or a lateral
    offset on the chassis."""
    from logogeo.mount import CameraMount

    T = np.asarray(T_base_cam, dtype=np.float64)
    z_c = T[:3, 2]
    pitch = math.atan2(-z_c[2], z_c[0])  # the optical axis's angle below the chassis x axis
    height, forward = float(T[2, 3]), float(T[0, 3])
    if height <= 0:
        return None
    try:
        mount = CameraMount(height, pitch, forward)
    except ValueError:
        return None
    ref = np.asarray(mount.T_base_cam.as_matrix(), dtype=np.float64)
    if np.abs(ref - T).max() > tol:
        return None
    return mount


def read_interndata(
    path: str | os.PathLike[str],
    *,
    camera: PinholeCamera | None = None,
    fps: float = 10.0,
    depth_scale: float = INTERNDATA_DEPTH_SCALE,
    extrinsic: Literal["auto", "T_cam_base", "T_base_cam"] = "auto",
    name: str | None = None,
    bad_frames: str = "raise",
) -> FileSequence:
    """Open an InternData-N1 trajectory folder (lazy: images are read when a frame is accessed).

    Args:
        path: the folder with ``rgb/``, ``depth/`` and ``data.json``.
        camera: intrinsics override (default: ``camera_intrinsic`` with the first image's size).
        fps: frame rate for timestamps ``n / fps`` when data.json has no ``timestamps``.
        depth_scale: raw depth units per metre (10000).
        extrinsic: how to read ``camera_extrinsic`` (see the module docstring).
        name: the sequence name (default: the folder name).
        bad_frames: ``"raise"`` (default: a frame whose image cannot be read raises, naming the
            file) or ``"lost"`` (the frame comes back black with all-0 depth, which a localizer
            reports as LOST, and ``frame.read_error`` says why).

    ``meta`` holds ``layout="interndata"``, ``platform="ground-robot"``, ``depth_scale``, ``frame_numbers``,
    ``extrinsic_convention`` (what ``camera_extrinsic`` was read as), ``T_cam_base`` (a 4x4
    list, when there is an extrinsic) and ``data_json`` (the other keys of data.json).
    """
    folder = sequence_folder(path, "InternData-N1")
    check_camera_option(camera)
    if extrinsic not in ("auto", "T_cam_base", "T_base_cam"):
        raise ValueError(f"extrinsic must be 'auto', 'T_cam_base' or 'T_base_cam', got {extrinsic!r}")
    check_fps(fps)
    json_path = folder / "data.json"
    require_files(folder, ("data.json",), "not an InternData-N1 folder")
    data = load_json_object(json_path)
    require_keys(data, ("camera_trajectory", "camera_intrinsic"), str(json_path))
    numbers, rgb_files, depth_files = _frame_files(folder)
    mats, poses = _frame_poses(data["camera_trajectory"], numbers, rgb_files[-1], json_path)
    timestamps = _timestamps(data.get("timestamps"), numbers, mats.shape[0], fps, json_path)
    if camera is None:
        from ._images import image_size

        width, height = image_size(rgb_files[0])
        camera = camera_from_intrinsics(data["camera_intrinsic"], width, height, f"{json_path}: camera_intrinsic")
    meta: dict[str, Any] = {
        "layout": "interndata",
        "platform": "ground-robot",
        "depth_scale": float(depth_scale),
        "frame_numbers": numbers,
        "trajectory_poses": int(mats.shape[0]),
        "data_json": {k: v for k, v in data.items() if k not in _KNOWN_KEYS},
    }
    mount = None
    if data.get("camera_extrinsic") is not None:
        convention, T_base_cam = _read_extrinsic(data["camera_extrinsic"], extrinsic, json_path)
        meta["extrinsic_convention"] = convention
        meta["T_cam_base"] = rigid_inverse(T_base_cam).tolist()
        mount = mount_from_extrinsic(T_base_cam)
    return FileSequence(
        rgb_files=rgb_files,
        depth_files=depth_files,
        depth_scale=depth_scale,
        name=name or folder.resolve().name,
        camera=camera,
        timestamps=timestamps,
        poses=poses,
        mount=mount,
        meta=meta,
        path=folder,
        bad_frames=bad_frames,
    )


def _frame_files(folder: Path) -> tuple[list[int], list[Path], list[Path]]:
    """The frame numbers of ``rgb/<n>.jpg`` in order, with each frame's colour and depth file."""
    colors = numbered_files(folder / "rgb", _NUM_RE, "images")
    if not colors:
        raise SequenceError(f"{folder}: no colour images rgb/<n>.jpg")
    return numbered_frames(colors, lambda n: folder / "depth" / f"{n}.png", folder)


def _frame_poses(value: Any, numbers: list[int], last_rgb: Path, json_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """All of ``camera_trajectory``'s 4x4 matrices, and the checked poses of the frames' numbers."""
    mats = _trajectory_matrices(value, str(json_path))
    if numbers[-1] >= mats.shape[0]:
        raise SequenceError(
            f"{json_path}: camera_trajectory has {mats.shape[0]} poses but there are images up to "
            f"rgb/{numbers[-1]}{last_rgb.suffix}"
        )
    return mats, check_pose_matrices(mats[numbers], [f"{json_path}: camera_trajectory[{n}]" for n in numbers])


def _timestamps(value: Any, numbers: list[int], n_poses: int, fps: float, json_path: Path) -> np.ndarray:
    """The frames' times: data.json's ``timestamps`` (one per trajectory pose, finite and increasing over the
    frames), or ``n / fps`` without them."""
    if value is None:
        return np.asarray(numbers, dtype=np.float64) / float(fps)
    try:
        stamps_all = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise SequenceError(f"{json_path}: timestamps must be a list of numbers") from None
    if stamps_all.shape[0] != n_poses:
        raise SequenceError(f"{json_path}: {stamps_all.shape[0]} timestamps for {n_poses} camera_trajectory poses")
    timestamps = stamps_all[numbers]
    if not np.all(np.isfinite(timestamps)) or np.any(np.diff(timestamps) <= 0):
        raise SequenceError(f"{json_path}: timestamps must be finite and increasing")
    return timestamps


def _read_extrinsic(value: Any, extrinsic: str, json_path: Path) -> tuple[str, np.ndarray]:
    """``camera_extrinsic`` checked (a finite rigid 4x4, or its 16 numbers) and read as ``extrinsic`` says:
    the convention it was read as and ``T_base_cam``."""
    try:
        E = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SequenceError(f"{json_path}: camera_extrinsic must be a 4x4 matrix") from None
    if E.shape == (16,):
        E = E.reshape(4, 4)
    if E.shape != (4, 4):
        raise SequenceError(f"{json_path}: camera_extrinsic must be a 4x4 matrix, got shape {E.shape}")
    E = check_pose_matrices(E[None], [f"{json_path}: camera_extrinsic"])[0]
    if not np.isfinite(E).all():
        raise SequenceError(f"{json_path}: camera_extrinsic has non-finite entries")
    E_inv = rigid_inverse(E)
    if extrinsic == "auto":
        # As T_cam_base, the camera in the chassis frame is inv(E); as T_base_cam it is E.
        convention = "T_cam_base" if _upright_score(E_inv) >= _upright_score(E) else "T_base_cam"
    else:
        convention = extrinsic
    return convention, E_inv if convention == "T_cam_base" else E
