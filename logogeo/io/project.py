"""The project's own sequence layout: TUM RGB-D files plus a JSON sidecar ``logogeo.json``.

Layout of a sequence folder written by :func:`write_sequence`::

    <path>/
      rgb/<ts>.png        colour, lossless 8-bit RGB PNG; <ts> = timestamp "%.6f" in seconds
      depth/<ts>.png      depth, 16-bit grey PNG, metres * depth_scale (5000 by default), 0 = invalid
      rgb.txt, depth.txt  "timestamp filename" per line, the same timestamps line by line
      groundtruth.txt     T_world_cam of the frames that have one, TUM format
                          "timestamp tx ty tz qx qy qz qw" (absent when no frame has a pose)
      logogeo.json        the sidecar below

So any TUM RGB-D tool reads the images and the ground truth; logogeo reads the rest from the
sidecar. Timestamps are stored with 1 µs resolution (the frames read back carry the rounded
times).

Sidecar schema (``logogeo.json``, version 1)::

    {
      "format": "logogeo-sequence",     # identifies the layout
      "version": 1,
      "name": "episode_0001",           # default: the folder name
      "num_frames": 120,                # frames listed in rgb.txt / depth.txt (completeness check)
      "camera": {"fx": .., "fy": .., "cx": .., "cy": .., "width": W, "height": H},  # pixels
      "depth_scale": 5000.0,            # raw depth units per metre in depth/*.png
      "mount": {"height": m, "pitch": rad (positive = down), "forward": m} | null,
      "scene": {"family": "apartment" | null, "seed": 7 | null},
      "goal": [x, y] | [x, y, theta] | null,          # in the start chassis frame, metres/radians
      "expert_path": [[x, y(, theta)], ...] | null,    # waypoints in the start chassis frame
      "chassis_poses": [[x, y, theta], ...] | null,    # T_world_base (SE2) per frame, frame order
      "extras": {...}                   # any other JSON-serialisable metadata
    }

``meta`` given to :func:`write_sequence` is a flat dict: the keys ``name``, ``mount``
(a :class:`~logogeo.mount.CameraMount` or a ``{height, pitch, forward}`` dict), ``scene_family``,
``seed``, ``goal``, ``expert_path`` and ``chassis_poses`` (an ``(N, 3)`` array, a batched
:class:`~logogeo.lie.SE2` or a planar :class:`~logogeo.trajectory.Trajectory`, one pose per
frame) fill the fields above; every other key goes to ``extras`` (numpy arrays and scalars are
converted to lists and numbers); the keys ``layout``, ``format``, ``version``, ``num_frames``,
``camera``, ``depth_scale``, ``rgb_files`` and ``depth_files`` are ignored (they describe the
files and are recomputed). Reading gives back the same flat dict as ``RGBDSequence.meta``:
``layout="logogeo"``, ``platform`` ("ground-robot" unless the extras say otherwise),
``depth_scale``, ``name``, ``scene_family``, ``seed``, ``goal``,
``expert_path``, ``chassis_poses`` (numpy float64 arrays, or None) and the extras' keys;
the mount is ``RGBDSequence.mount``. Recorded wheel odometry (extras ``odometry``, ``(N-1, 3)``
increments, as the simulator writes it) also reaches every frame read back, integrated into the
cumulative ``RGBDFrame.odometry`` pose.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ._sidecar import camera_dict, format_sidecar, sidecar_fields
from ._util import (
    camera_from_intrinsics,
    check_camera_option,
    load_json_object,
    read_list_file,
    require_files,
    require_keys,
    sequence_folder,
)
from .frames import FileSequence, RGBDFrame, SequenceError

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.mount import CameraMount

__all__ = [
    "read_project",
    "write_sequence",
    "SIDECAR_NAME",
    "SIDECAR_FORMAT",
    "SIDECAR_VERSION",
    "PROJECT_DEPTH_SCALE",
    "is_temporary_folder",
]

SIDECAR_NAME = "logogeo.json"
SIDECAR_FORMAT = "logogeo-sequence"
SIDECAR_VERSION = 1
PROJECT_DEPTH_SCALE = 5000.0
"""Default raw depth units per metre (as TUM RGB-D): 0.2 mm steps, up to 13.1 m."""

_TMP_RE = re.compile(r"\.(tmp|old)-\d+$")
_GT_MAX_DIFF = 5e-4  # s; the writer's stamps agree to 1 µs


def is_temporary_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a temporary folder of an unfinished (or interrupted) :func:`write_sequence`."""
    return bool(_TMP_RE.search(Path(path).name))


# ------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------


def _to_raw_depth(depth: np.ndarray, scale: float, overflow: str) -> np.ndarray:
    from logogeo.camera import depth_to_uint16

    if overflow == "invalid":
        limit = (np.iinfo(np.uint16).max + 0.5) / scale
        depth = np.where(depth < limit, depth, np.float32(0.0))
        return depth_to_uint16(depth, scale)
    return depth_to_uint16(depth, scale, overflow=overflow)  # type: ignore[arg-type]


def write_sequence(
    path: str | os.PathLike[str],
    frames: Iterable[RGBDFrame],
    meta: dict[str, Any] | None = None,
    depth_scale: float = PROJECT_DEPTH_SCALE,
    *,
    overwrite: bool = False,
    depth_overflow: Literal["raise", "clip", "invalid"] = "raise",
) -> Path:
    """Write frames as a sequence in the project's layout (see the module docstring), atomically.

    Frames are streamed: each is written as it comes, so a generator of frames never needs to
    fit in memory. Everything is written into the sibling folder ``<path>.tmp-<pid>``, which is
    renamed to ``path`` only once complete; on an error it is removed, and if the process dies
    it is left behind under a name that :func:`read_sequence` refuses. So ``path`` either does
    not exist or holds a whole sequence.

    Args:
        path: the sequence folder to create.
        frames: the frames, in time order (strictly increasing timestamps, at least 1 µs apart),
            all with the same camera. Frames without ``T_world_cam`` are left out of
            groundtruth.txt.
        meta: sidecar metadata (flat dict, see the module docstring), or None.
        depth_scale: raw depth units per metre in the depth PNGs (5000: 0.2 mm steps, 13.1 m
            range).
        overwrite: replace an existing ``path`` (the old folder is removed only after the new
            one is in place); otherwise an existing ``path`` raises FileExistsError.
        depth_overflow: depth beyond the 16-bit range (65535 / depth_scale metres) raises
            ValueError (``"raise"``), saturates (``"clip"``) or is stored as invalid, 0
            (``"invalid"``).

    Returns:
        ``path`` as a Path.
    """
    path = Path(path)
    depth_scale, sidecar_meta = _check_write(path, {} if meta is None else meta, depth_scale, depth_overflow,
                                             overwrite)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        (tmp / "rgb").mkdir(parents=True)
        (tmp / "depth").mkdir()
        camera, stamps, poses = _write_images(tmp, frames, depth_scale, depth_overflow)
        chassis = sidecar_meta["chassis_poses"]
        if chassis is not None and len(chassis) != len(stamps):
            raise ValueError(f"meta['chassis_poses'] has {len(chassis)} poses for {len(stamps)} frames")
        _write_index(tmp, camera, stamps, poses, sidecar_meta, depth_scale)
        _move_into_place(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _check_write(path: Path, meta: dict[str, Any], depth_scale: float, depth_overflow: str,
                 overwrite: bool) -> tuple[float, dict[str, Any]]:
    """The checks of :func:`write_sequence`'s arguments, before any file is written: the depth scale (as a
    float) and the sidecar's fields of ``meta``."""
    depth_scale = float(depth_scale)
    if not (depth_scale > 0 and math.isfinite(depth_scale)):
        raise ValueError(f"depth_scale must be a positive number of units per metre, got {depth_scale}")
    if depth_overflow not in ("raise", "clip", "invalid"):
        raise ValueError(f"depth_overflow must be 'raise', 'clip' or 'invalid', got {depth_overflow!r}")
    if is_temporary_folder(path):
        raise ValueError(f"{path.name}: names ending in .tmp-<n> / .old-<n> are reserved for temporary folders")
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise FileExistsError(f"{path} already exists (pass overwrite=True to replace it)")
    sidecar_meta = sidecar_fields(meta, path.name)  # validate meta before writing any image
    if not path.parent.is_dir():
        raise FileNotFoundError(f"parent folder does not exist: {path.parent}")
    return depth_scale, sidecar_meta


def _write_images(tmp: Path, frames: Iterable[RGBDFrame], depth_scale: float,
                  depth_overflow: str) -> tuple[PinholeCamera, list[str], tuple[list[float], list[np.ndarray]]]:
    """Stream the frames' images into ``tmp/rgb`` and ``tmp/depth``, checking each frame as it comes;
    returns the camera, the timestamps as written and ``(times, T_world_cam matrices)`` of the frames with
    a pose."""
    from ._images import write_depth_png, write_rgb_png

    stamps: list[str] = []
    pose_stamps: list[float] = []
    pose_mats: list[np.ndarray] = []
    camera = None
    for k, frame in enumerate(frames):
        if not isinstance(frame, RGBDFrame):
            raise TypeError(f"frame {k}: expected an RGBDFrame, got {type(frame).__name__}")
        if camera is None:
            camera = frame.camera
        elif frame.camera != camera:
            raise ValueError(f"frame {k}: camera {frame.camera} differs from the first frame's {camera}")
        stamp = f"{frame.timestamp:.6f}"
        if stamps and not float(stamp) > float(stamps[-1]):
            raise ValueError(
                f"frame {k}: timestamp {frame.timestamp!r} s is not after the previous frame's "
                f"{stamps[-1]} s (timestamps must increase by at least 1 µs)"
            )
        write_rgb_png(tmp / "rgb" / f"{stamp}.png", np.asarray(frame.rgb))
        write_depth_png(tmp / "depth" / f"{stamp}.png", _to_raw_depth(frame.depth, depth_scale, depth_overflow))
        stamps.append(stamp)
        if frame.T_world_cam is not None:
            pose_stamps.append(float(stamp))
            pose_mats.append(np.asarray(frame.T_world_cam.as_matrix(), dtype=np.float64))
    if camera is None:
        raise ValueError("write_sequence: no frames to write")
    return camera, stamps, (pose_stamps, pose_mats)


def _write_index(tmp: Path, camera: PinholeCamera, stamps: list[str], poses: tuple[list[float], list[np.ndarray]],
                 sidecar_meta: dict[str, Any], depth_scale: float) -> None:
    """The files beside the images: groundtruth.txt (when a frame has a pose), the sidecar, and last
    rgb.txt and depth.txt (a folder is only complete once they exist)."""
    pose_stamps, pose_mats = poses
    if pose_mats:
        from logogeo.trajectory import Trajectory, write_tum

        write_tum(tmp / "groundtruth.txt", Trajectory.from_matrices(np.asarray(pose_stamps), np.stack(pose_mats)))
    sidecar = {
        "format": SIDECAR_FORMAT,
        "version": SIDECAR_VERSION,
        "name": sidecar_meta["name"],
        "num_frames": len(stamps),
        "camera": camera_dict(camera),
        "depth_scale": depth_scale,
        **{k: sidecar_meta[k] for k in ("mount", "scene", "goal", "expert_path", "chassis_poses", "extras")},
    }
    (tmp / SIDECAR_NAME).write_text(format_sidecar(sidecar))
    for kind, what in (("rgb", "color images"), ("depth", "depth maps")):
        lines = [f"# {what}\n", f"# logogeo sequence {sidecar_meta['name']}\n", "# timestamp filename\n"]
        lines += [f"{s} {kind}/{s}.png\n" for s in stamps]
        (tmp / f"{kind}.txt").write_text("".join(lines))


def _move_into_place(tmp: Path, path: Path) -> None:
    """Rename the complete ``tmp`` to ``path``; an existing ``path`` is moved aside first, put back if the
    rename fails, and removed once the new folder is in place."""
    if path.exists() or path.is_symlink():
        old = path.with_name(f"{path.name}.old-{os.getpid()}")
        if old.exists():
            shutil.rmtree(old)
        os.rename(path, old)
        try:
            os.rename(tmp, path)
        except BaseException:
            os.rename(old, path)
            raise
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()
    else:
        os.rename(tmp, path)


# ------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------


def _array_or_none(value: Any, where: str, ndim: int) -> np.ndarray | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SequenceError(f"{where}: expected numbers") from None
    if arr.ndim != ndim:
        raise SequenceError(f"{where}: expected a {ndim}-D list, got shape {arr.shape}")
    return arr


def _first_image_size(folder: Path) -> tuple[int | None, int | None]:
    """``(width, height)`` of the first colour image rgb.txt lists, or ``(None, None)`` when there
    is none (the reader reports that later)."""
    from ._images import image_size

    _, names = read_list_file(folder / "rgb.txt")
    if not names or not (folder / names[0]).is_file():
        return None, None
    return image_size(folder / names[0])


def read_project(
    path: str | os.PathLike[str],
    *,
    camera: PinholeCamera | None = None,
    name: str | None = None,
    bad_frames: str = "raise",
) -> FileSequence:
    """Open a sequence in the project's own layout (lazy: images are read on access).

    Args:
        path: the folder holding ``logogeo.json`` (see the module docstring).
        camera: intrinsics override (default: the sidecar's camera).
        name: name override (default: the sidecar's name).
        bad_frames: ``"raise"`` (default: a frame whose image cannot be read raises, naming the
            file) or ``"lost"`` (the frame comes back black with all-0 depth, which a localizer
            reports as LOST, and ``frame.read_error`` says why).
    """
    folder = sequence_folder(path, "sequence")
    check_camera_option(camera)
    side_path = folder / SIDECAR_NAME
    side = _read_sidecar(folder, side_path)
    if camera is None:
        camera = _sidecar_camera(side["camera"], folder, side_path)
    depth_scale = _sidecar_depth_scale(side["depth_scale"], side_path)
    mount = _sidecar_mount(side.get("mount"), side_path)
    seq_name = name or side.get("name") or folder.resolve().name
    meta = _sidecar_meta(side, side_path, seq_name, depth_scale)
    from .tum_rgbd import open_tum_layout

    seq = open_tum_layout(
        folder,
        camera=camera,
        depth_scale=depth_scale,
        max_diff=0.0,
        gt_max_diff=_GT_MAX_DIFF,
        layout="logogeo",
        name=seq_name,
        mount=mount,
        meta=meta,
        pair_by_order=True,
        bad_frames=bad_frames,
    )
    for k in ("rgb_files", "depth_files"):
        seq.meta.pop(k, None)
    _check_frame_counts(seq, side["num_frames"], meta["chassis_poses"], folder, side_path)
    seq._set_odometry(_cumulative_odometry(meta.get("odometry"), len(seq), side_path))
    return seq


def _read_sidecar(folder: Path, side_path: Path) -> dict[str, Any]:
    """The sidecar, checked: its format and version, the keys every version has, and the list files."""
    require_files(folder, (SIDECAR_NAME,), "not a logogeo sequence")
    side = load_json_object(side_path)
    if side.get("format") != SIDECAR_FORMAT:
        raise SequenceError(f"{side_path}: 'format' must be {SIDECAR_FORMAT!r}, got {side.get('format')!r}")
    version = side.get("version")
    if not isinstance(version, int) or version < 1 or version > SIDECAR_VERSION:
        raise SequenceError(
            f"{side_path}: unsupported sidecar version {version!r} (this logogeo reads up to {SIDECAR_VERSION})"
        )
    require_keys(side, ("camera", "depth_scale", "num_frames"), str(side_path))
    require_files(folder, ("rgb.txt", "depth.txt"), "incomplete logogeo sequence")
    return side


def _sidecar_camera(cam_value: Any, folder: Path, side_path: Path) -> PinholeCamera:
    """The sidecar's camera, at the size of the first colour image when there is one."""
    if not isinstance(cam_value, dict) or "width" not in cam_value or "height" not in cam_value:
        raise SequenceError(f"{side_path}: 'camera' must be {{fx, fy, cx, cy, width, height}}")
    return camera_from_intrinsics(cam_value, *_first_image_size(folder), f"{side_path}: camera")


def _sidecar_depth_scale(value: Any, side_path: Path) -> float:
    """The sidecar's ``depth_scale``: a positive, finite number."""
    try:
        depth_scale = float(value)
    except (TypeError, ValueError):
        raise SequenceError(f"{side_path}: 'depth_scale' must be a number") from None
    if not (depth_scale > 0 and math.isfinite(depth_scale)):
        raise SequenceError(f"{side_path}: 'depth_scale' must be positive, got {depth_scale}")
    return depth_scale


def _sidecar_mount(mount_value: Any, side_path: Path) -> CameraMount | None:
    """The sidecar's ``mount`` as a :class:`~logogeo.mount.CameraMount`, or None for null."""
    if mount_value is None:
        return None
    from logogeo.mount import CameraMount

    if not isinstance(mount_value, dict):
        raise SequenceError(f"{side_path}: 'mount' must be {{height, pitch, forward}} or null")
    try:
        return CameraMount(
            float(mount_value["height"]), float(mount_value["pitch"]), float(mount_value.get("forward", 0.0))
        )
    except KeyError as exc:
        raise SequenceError(f"{side_path}: 'mount' lacks {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise SequenceError(f"{side_path}: invalid 'mount': {exc}") from None


def _sidecar_meta(side: dict[str, Any], side_path: Path, seq_name: str, depth_scale: float) -> dict[str, Any]:
    """The sequence's flat ``meta`` (see the module docstring): the extras, then the sidecar's fields."""
    scene = side.get("scene") or {}
    if not isinstance(scene, dict):
        raise SequenceError(f"{side_path}: 'scene' must be {{family, seed}} or null")
    extras = side.get("extras") or {}
    if not isinstance(extras, dict):
        raise SequenceError(f"{side_path}: 'extras' must be an object")
    meta: dict[str, Any] = dict(extras)
    meta.update(
        {
            "layout": "logogeo",
            "platform": extras.get("platform") or "ground-robot",
            "depth_scale": depth_scale,
            "name": seq_name,
            "scene_family": scene.get("family"),
            "seed": scene.get("seed"),
            "goal": _array_or_none(side.get("goal"), f"{side_path}: goal", 1),
            "expert_path": _array_or_none(side.get("expert_path"), f"{side_path}: expert_path", 2),
            "chassis_poses": _array_or_none(side.get("chassis_poses"), f"{side_path}: chassis_poses", 2),
        }
    )
    return meta


def _check_frame_counts(seq: FileSequence, n: Any, chassis: np.ndarray | None, folder: Path,
                        side_path: Path) -> None:
    """SequenceError unless the sidecar's frame count and chassis poses match the frames rgb.txt lists."""
    if n != len(seq):
        raise SequenceError(
            f"{folder}: incomplete logogeo sequence: {SIDECAR_NAME} says {n} frames, rgb.txt lists {len(seq)}"
        )
    if chassis is not None and chassis.shape != (len(seq), 3):
        raise SequenceError(
            f"{side_path}: chassis_poses must be {len(seq)} rows of [x, y, theta], got shape {chassis.shape}"
        )


def _cumulative_odometry(increments: Any, n: int, where: Path) -> np.ndarray | None:
    """The sidecar's recorded wheel odometry (extras ``odometry``: ``(N-1, 3)`` measured increments
    ``(dx, dy, dtheta)`` from frame ``i`` to ``i + 1`` in frame ``i``'s chassis frame) as the
    ``(N, 3)`` cumulative odometry poses each frame carries (:attr:`RGBDFrame.odometry`; the first
    is ``(0, 0, 0)``), or None when the sidecar has none."""
    if increments is None:
        return None
    if n <= 1:
        return np.zeros((n, 3))
    from logogeo.lie.matrix import xytheta_compose

    inc = _array_or_none(increments, f"{where}: odometry", 2)
    if inc is None or inc.shape != (max(n - 1, 0), 3) or not np.isfinite(inc).all():
        raise SequenceError(f"{where}: odometry must be {n - 1} finite rows of [dx, dy, dtheta], got "
                            f"shape {None if inc is None else inc.shape}")
    out = np.zeros((n, 3))
    for k in range(n - 1):
        out[k + 1] = xytheta_compose(out[k], inc[k])
    return out
