"""Small helpers shared by the readers (private): folder and file checks, numbered frame files,
list files, timestamp association, pose checks, JSON, intrinsics."""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from logogeo._text import read_text

from .frames import SequenceError


def sequence_folder(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path; FileNotFoundError ``"<what> folder not found: <path>"`` if it is no folder."""
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"{what} folder not found: {folder}")
    return folder


def check_fps(fps: float) -> None:
    """ValueError unless ``fps`` (the rate of synthesised timestamps) is positive."""
    if not (fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")


def require_files(folder: Path, names: Iterable[str], what: str) -> None:
    """SequenceError ``"<folder>: <what>: <name> is missing"`` for the first of ``names`` that is
    not a file in ``folder``."""
    for name in names:
        if not (folder / name).is_file():
            raise SequenceError(f"{folder}: {what}: {name} is missing")


def numbered_files(folder: Path, pattern: re.Pattern[str], what: str) -> dict[int, Path]:
    """The files of ``folder`` whose name matches ``pattern``, by the frame number in its first
    group (empty if ``folder`` is not a folder); SequenceError when two files share a number."""
    found: dict[int, Path] = {}
    if not folder.is_dir():
        return found
    for entry in os.scandir(folder):
        m = pattern.match(entry.name)
        if m and entry.is_file():
            n = int(m.group(1))
            if n in found:
                raise SequenceError(f"{folder}: two {what} for frame {n}: {found[n].name}, {entry.name}")
            found[n] = Path(entry.path)
    return found


def numbered_frames(
    colors: dict[int, Path], depth_file: Callable[[int], Path], folder: Path
) -> tuple[list[int], list[Path], list[Path]]:
    """``(frame numbers, colour files, depth files)`` in frame-number order, from the colour files
    by number and the depth file of a number; FileNotFoundError naming missing depth files."""
    numbers = sorted(colors)
    rgb_files = [colors[n] for n in numbers]
    depth_files = [depth_file(n) for n in numbers]
    check_files_exist(depth_files, "depth image", folder)
    return numbers, rgb_files, depth_files


def read_list_file(path: Path) -> tuple[np.ndarray, list[str]]:
    """Read a TUM ``rgb.txt`` / ``depth.txt``: ``timestamp filename`` per line, ``#`` comments.

    Returns ``(timestamps (N,), filenames)`` in file order.
    """
    stamps: list[float] = []
    names: list[str] = []
    text = read_text(path, SequenceError, "timestamp list file")
    for lineno, line in enumerate(text.split("\n"), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 2:
            raise SequenceError(f"{path}:{lineno}: expected 'timestamp filename', got {line!r}")
        try:
            ts = float(parts[0])
        except ValueError:
            raise SequenceError(f"{path}:{lineno}: bad timestamp {parts[0]!r}") from None
        if not math.isfinite(ts):
            raise SequenceError(f"{path}:{lineno}: non-finite timestamp {parts[0]!r}")
        stamps.append(ts)
        names.append(parts[1])
    return np.asarray(stamps, dtype=np.float64), names


def associate_timestamps(a: np.ndarray, b: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one association of two timestamp lists, as TUM's ``associate.py`` does.

    Every pair with ``|a_i - b_j| < max_diff`` is a candidate; candidates are taken greedily in
    order of increasing difference, each timestamp used at most once. Returns index arrays
    ``(ia, ib)`` sorted by ``ia``.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.size == 0 or b.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order_b = np.argsort(b, kind="stable")
    bs = b[order_b]
    lo = np.searchsorted(bs, a - max_diff, side="left")
    hi = np.searchsorted(bs, a + max_diff, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(a.size), counts)
    offs = np.arange(ia.size) - np.repeat(np.cumsum(counts) - counts, counts)
    jb_sorted = np.repeat(lo, counts) + offs
    jb = order_b[jb_sorted]
    diff = np.abs(a[ia] - b[jb])
    keep = diff < max_diff
    ia, jb, diff = ia[keep], jb[keep], diff[keep]
    order = np.lexsort((jb, ia, diff))
    used_a = np.zeros(a.size, bool)
    used_b = np.zeros(b.size, bool)
    out_a: list[int] = []
    out_b: list[int] = []
    for k in order:
        i, j = int(ia[k]), int(jb[k])
        if used_a[i] or used_b[j]:
            continue
        used_a[i] = used_b[j] = True
        out_a.append(i)
        out_b.append(j)
    ra = np.asarray(out_a, dtype=np.int64)
    rb = np.asarray(out_b, dtype=np.int64)
    s = np.argsort(ra, kind="stable")
    return ra[s], rb[s]


def check_pose_matrices(poses: np.ndarray, where: list[str], tol: float = 1e-3) -> np.ndarray:
    """Validate ``(N, 4, 4)`` rigid transforms; rows of NaN (no pose) are passed through.

    Non-finite matrices are turned into NaN rows (no ground truth). Raises SequenceError naming
    the first matrix that is not a rotation + translation within ``tol``.
    """
    poses = np.asarray(poses, dtype=np.float64).copy()
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise SequenceError(f"poses must be 4x4 matrices, got shape {poses.shape}")
    finite = np.isfinite(poses).all(axis=(1, 2))
    poses[~finite] = np.nan
    R = poses[finite, :3, :3]
    if R.shape[0]:
        err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(R)
        bottom = np.abs(poses[finite, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
        bad = (err > tol) | (det < 0) | (bottom > 1e-6)
        if bad.any():
            k = int(np.flatnonzero(finite)[np.flatnonzero(bad)[0]])
            raise SequenceError(
                f"{where[k]}: not a rigid transform (R^T R - I up to {err.max():.2g}, det {det.min():.3g})"
            )
    return poses


def load_json(path: Path) -> Any:
    """Parse a JSON file, with a SequenceError that names the file and position on bad JSON."""
    text = read_text(path, SequenceError, "JSON file")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise SequenceError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def load_json_object(path: Path) -> dict[str, Any]:
    """:func:`load_json` of a file that must hold a JSON object at the top level."""
    data = load_json(path)
    if not isinstance(data, dict):
        raise SequenceError(f"{path}: expected a JSON object at the top level")
    return data


def require_keys(data: dict[str, Any], keys: Iterable[str], where: str) -> None:
    """SequenceError ``"<where>: missing key '<key>'"`` for the first of ``keys`` not in ``data``."""
    for key in keys:
        if key not in data:
            raise SequenceError(f"{where}: missing key {key!r}")


def fit_camera(camera: Any, width: int, height: int, where: str) -> Any:
    """``camera`` (intrinsics for ``camera.width x camera.height`` images) for ``width x height``
    images: unchanged at the same size, resized when the sizes differ by the same factor in x and
    y (an exact ratio: ``W * h == H * w``), otherwise a SequenceError naming both sizes."""
    cw, ch = int(camera.width), int(camera.height)
    if (cw, ch) == (int(width), int(height)):
        return camera
    if cw * int(height) == ch * int(width):
        return camera.resized(int(width), int(height))
    raise SequenceError(
        f"{where}: intrinsics for {cw}x{ch} images do not fit the {width}x{height} images "
        f"(x scale {width / cw:.6g}, y scale {height / ch:.6g}; only a uniform rescale is applied): "
        "give intrinsics for that image size"
    )


def _principal_point_fits(cx: float, cy: float, width: int, height: int) -> bool:
    """Whether ``(cx, cy)`` is plausibly the principal point of a ``width x height`` image (within
    a quarter of the image size of its centre; real cameras are within a few per cent)."""
    return abs(cx - (width - 1) / 2) <= 0.25 * width and abs(cy - (height - 1) / 2) <= 0.25 * height


def camera_at_size(
    intrinsics: tuple[float, float, float, float],
    width: int,
    height: int,
    native: tuple[int, int] = (640, 480),
    where: str = "built-in intrinsics",
) -> Any:
    """A PinholeCamera with published ``(fx, fy, cx, cy)`` at the ``native`` size, for
    ``width x height`` images (:func:`fit_camera`: rescaled by an exact ratio, or rejected)."""
    from logogeo.camera import PinholeCamera

    return fit_camera(PinholeCamera(*intrinsics, *native), width, height, where)


def camera_from_intrinsics(
    value: Any, width: int | None, height: int | None, where: str, native: tuple[int, int] | None = None
) -> Any:
    """A PinholeCamera from a 3x3 matrix or a ``{fx, fy, cx, cy[, width, height]}`` mapping, for
    images of ``width x height`` (None: the mapping's size).

    Intrinsics whose own size is known (the mapping's ``width``/``height``) and differs from the
    images' are rescaled by :func:`fit_camera` (exact ratio) or rejected. A bare matrix is taken
    to be for the images' size when its principal point fits them; otherwise for the ``native``
    size of the layout (rescaled by an exact ratio), or rejected when there is none.
    """
    from logogeo.camera import PinholeCamera

    own: tuple[int, int] | None = None
    K: np.ndarray | None = None
    if isinstance(value, dict):
        try:
            fx, fy, cx, cy = (float(value[k]) for k in ("fx", "fy", "cx", "cy"))
        except KeyError as exc:
            raise SequenceError(f"{where}: intrinsics mapping lacks {exc.args[0]!r} (needs fx, fy, cx, cy)") from None
        except (TypeError, ValueError):
            raise SequenceError(f"{where}: intrinsics fx, fy, cx, cy must be numbers") from None
        if value.get("width") or value.get("height"):
            try:
                own = (int(value.get("width") or width or 0), int(value.get("height") or height or 0))
            except (TypeError, ValueError):
                raise SequenceError(f"{where}: intrinsics width and height must be integers") from None
    else:
        try:
            K = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise SequenceError(f"{where}: intrinsics must be a 3x3 matrix or a mapping with fx, fy, cx, cy") from None
        if K.shape != (3, 3):
            raise SequenceError(f"{where}: intrinsic matrix must be 3x3, got shape {K.shape}")
        if not np.isfinite(K).all():
            raise SequenceError(f"{where}: invalid intrinsics: the matrix has non-finite entries {K.tolist()}")
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if own is None:
        if width is None or height is None:
            raise SequenceError(f"{where}: image size unknown")
        own = (int(width), int(height))
        if native is not None and own != native and not _principal_point_fits(float(cx), float(cy), *own):
            own = native
    try:  # a matrix through PinholeCamera.from_K, the one check of its form (no skew, last row 0 0 1)
        cam = (PinholeCamera(float(fx), float(fy), float(cx), float(cy), *own) if K is None
               else PinholeCamera.from_K(K, *own))
    except (TypeError, ValueError) as exc:
        raise SequenceError(f"{where}: invalid intrinsics: {exc}") from None
    if width is None or height is None:
        return cam
    cam = fit_camera(cam, int(width), int(height), where)
    if not _principal_point_fits(cam.cx, cam.cy, cam.width, cam.height):
        raise SequenceError(
            f"{where}: principal point ({cam.cx:g}, {cam.cy:g}) is far from the centre of the "
            f"{cam.width}x{cam.height} images: intrinsics for another image size? give them for "
            f"{cam.width}x{cam.height}"
            + ("" if isinstance(value, dict) else " or as a mapping with width and height")
        )
    return cam


def check_camera_option(camera: Any) -> None:
    if camera is not None and not (hasattr(camera, "fx") and hasattr(camera, "width")):
        raise TypeError(f"camera= must be a logogeo.camera.PinholeCamera, got {type(camera).__name__}")


def check_files_exist(paths: list[Path], what: str, folder: Path) -> None:
    """Raise FileNotFoundError naming (up to 5 of) the missing files."""
    missing = [p for p in paths if not p.is_file()]
    if missing:
        shown = ", ".join(str(p.relative_to(folder)) if p.is_relative_to(folder) else str(p) for p in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise FileNotFoundError(f"{folder}: {len(missing)} {what} file(s) missing: {shown}{more}")
