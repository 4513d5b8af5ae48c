"""Image file I/O for the dataset readers and the sequence writer (private).

Colour images are returned as ``(H, W, 3)`` ``uint8`` arrays in **RGB** order; depth images are
returned raw, as ``(H, W)`` ``uint16`` arrays (the caller converts them to metres with
:func:`logogeo.camera.depth_to_metres` and the layout's scale).

Two backends are supported, imported only when an image is first read or written so that
``import logogeo`` stays numpy-only: OpenCV (``opencv-python-headless``, the ``opencv`` extra;
preferred when installed: fast and exact for 16-bit PNG) and Pillow (a core dependency). The
environment variable ``LOGOGEO_IMAGE_BACKEND`` (``cv2`` or ``pil``) forces one of them.

A truncated JPEG or PNG is rejected before decoding (libjpeg would fill the missing rows with
grey and only print a warning): the JPEG's end-of-image marker after its scan data and the PNG's
IEND chunk must be there. Undecodable, truncated and corrupt files raise :class:`ImageReadError`
(a :class:`~logogeo.io.SequenceError`, so a ValueError) naming the file.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import SequenceError

__all__ = ["ImageReadError", "read_rgb", "read_depth_raw", "write_rgb_png", "write_depth_png", "image_size", "backend"]

_BACKENDS = ("cv2", "pil")


@cache
def _load_backend(name: str) -> Any:
    if name == "cv2":
        import cv2

        return cv2
    from PIL import Image

    return Image


def backend() -> str:
    """The image backend in use: ``"cv2"`` or ``"pil"``.

    Raises ImportError when neither OpenCV nor Pillow is installed, and ValueError when
    ``LOGOGEO_IMAGE_BACKEND`` names an unknown backend.
    """
    forced = os.environ.get("LOGOGEO_IMAGE_BACKEND", "").strip().lower()
    if forced:
        if forced not in _BACKENDS:
            raise ValueError(f"LOGOGEO_IMAGE_BACKEND={forced!r}: expected one of {_BACKENDS}")
        _load_backend(forced)
        return forced
    for name in _BACKENDS:
        try:
            _load_backend(name)
        except ImportError:
            continue
        return name
    raise ImportError(
        "logogeo.io needs an image library to read or write images and found neither OpenCV nor "
        "Pillow: install pillow (a dependency of logogeo: pip install pillow) or OpenCV "
        "(pip install 'logogeo[opencv]')"
    )


class ImageReadError(SequenceError):
    """An image file that cannot be decoded, or is truncated or corrupt; the message names it."""


def _check_file(path: Path) -> None:
    if path.is_dir():
        raise IsADirectoryError(f"expected an image file, but {path} is a folder")
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")


_JPEG_SOI = b"\xff\xd8\xff"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _jpeg_problem(data: bytes) -> str | None:
    """Why a JPEG's bytes are incomplete, or None: the segments before the first scan are walked
    (an EXIF thumbnail's own end marker is skipped over) and the end-of-image marker FFD9 must
    follow that scan (inside entropy-coded data 0xFF is always followed by 0x00 or a restart)."""
    pos, n = 2, len(data)
    while True:
        while pos < n and data[pos] == 0xFF and pos + 1 < n and data[pos + 1] == 0xFF:
            pos += 1  # fill bytes
        if pos + 4 > n:
            return "it ends before the image data"
        if data[pos] != 0xFF:
            return f"no JPEG marker at byte {pos}"
        marker = data[pos + 1]
        if marker == 0xD9:
            return "it ends before the image data"
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            pos += 2
            continue
        length = int.from_bytes(data[pos + 2:pos + 4], "big")
        if marker == 0xDA:  # start of scan: the compressed data follows
            break
        pos += 2 + length
    if data.rfind(b"\xff\xd9") < pos:
        return "no JPEG end-of-image marker (FFD9): the file was cut short"
    return None


def _png_problem(data: bytes) -> str | None:
    """Why a PNG's bytes are incomplete, or None: the chunks are walked up to IEND."""
    pos, n = 8, len(data)
    while pos + 8 <= n:
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        pos += 12 + length
        if pos > n:
            return f"chunk {kind.decode('latin-1')!r} runs past the end of the file: it was cut short"
        if kind == b"IEND":
            return None
    return "no IEND chunk: the file was cut short"


def _read_bytes(path: Path, what: str) -> bytes:
    """The bytes of an existing image file, checked to be complete (JPEG and PNG)."""
    _check_file(path)
    data = path.read_bytes()
    problem = None
    if not data:
        problem = "the file is empty"
    elif data.startswith(_JPEG_SOI):
        problem = _jpeg_problem(data)
    elif data.startswith(_PNG_SIGNATURE):
        problem = _png_problem(data)
    if problem:
        raise ImageReadError(f"truncated or corrupt {what} {path}: {problem}")
    return data


def _cv2_decode(data: bytes, path: Path, what: str) -> np.ndarray:
    """The image as stored (OpenCV, ``IMREAD_UNCHANGED``); ImageReadError naming ``what`` and ``path``."""
    cv2 = _load_backend("cv2")
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ImageReadError(f"cannot decode {what} {path}: not an image OpenCV reads, or corrupt")
    return img


def _decode(path: Path, what: str, from_pil: Callable[[Any], np.ndarray]) -> tuple[str, np.ndarray]:
    """``(backend name, array)`` of an existing image file: OpenCV's as stored, or ``from_pil`` of
    the open Pillow image. FileNotFoundError, IsADirectoryError or ImageReadError (a ValueError:
    undecodable, truncated or corrupt) naming ``what`` and the file."""
    name = backend()
    data = _read_bytes(path, what)
    if name == "cv2":
        return name, _cv2_decode(data, path, what)
    Image = _load_backend("pil")
    try:
        with Image.open(io.BytesIO(data)) as im:
            return name, from_pil(im)
    except Exception as exc:  # Pillow raises OSError, SyntaxError, ValueError or zlib.error here
        raise ImageReadError(f"cannot decode {what} {path}: {exc}") from exc


def _pil_rgb(im: Any) -> np.ndarray:
    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        raw = np.asarray(im)
        return np.repeat((raw.astype(np.uint32) >> 8).astype(np.uint8)[:, :, None], 3, 2)
    return np.asarray(im.convert("RGB"))


def read_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a colour image (JPEG, PNG, ...) as an ``(H, W, 3)`` ``uint8`` RGB array.

    Grey images are replicated to three channels and an alpha channel is dropped. 16-bit colour
    PNGs are reduced to 8 bits (most significant byte).
    """
    path = Path(path)
    name, img = _decode(path, "image", _pil_rgb)
    if name == "cv2":
        cv2 = _load_backend("cv2")
        if img.ndim == 3 and img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
        elif img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        elif img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        else:
            raise ImageReadError(f"{path}: unsupported image layout with shape {img.shape}")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise ImageReadError(f"{path}: unsupported colour image dtype {img.dtype}")
    return np.ascontiguousarray(img)


def read_depth_raw(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a single-channel 16-bit depth PNG as an ``(H, W)`` ``uint16`` array of raw units.

    8-bit or multi-channel images are rejected with a ValueError: depth must be stored as a
    16-bit grey PNG.
    """
    path = Path(path)
    name, img = _decode(path, "depth image", np.asarray)
    if name != "cv2":
        if img.dtype in (np.int32, np.uint32) and img.ndim == 2:
            if img.size and (img.min() < 0 or img.max() > 65535):
                raise ValueError(f"{path}: depth values outside the 16-bit range")
            img = img.astype(np.uint16)
        elif img.dtype == np.dtype(">u2"):
            img = img.astype(np.uint16)
    if img.ndim != 2 or img.dtype != np.uint16:
        raise ValueError(
            f"{path}: expected a single-channel 16-bit depth PNG, got shape {img.shape} dtype {img.dtype}"
        )
    return np.ascontiguousarray(img)


def write_rgb_png(path: str | os.PathLike[str], rgb: np.ndarray) -> None:
    """Write an ``(H, W, 3)`` ``uint8`` RGB array as a lossless PNG."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got shape {rgb.shape} dtype {rgb.dtype}")
    name = backend()
    if name == "cv2":
        cv2 = _load_backend("cv2")
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        if not cv2.imwrite(str(path), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
            raise OSError(f"cannot write {path}")
    else:
        Image = _load_backend("pil")
        Image.fromarray(np.ascontiguousarray(rgb)).save(path, format="PNG", compress_level=1)


def write_depth_png(path: str | os.PathLike[str], raw: np.ndarray) -> None:
    """Write an ``(H, W)`` ``uint16`` array of raw depth units as a 16-bit grey PNG."""
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise ValueError(f"expected an (H, W) uint16 depth image, got shape {raw.shape} dtype {raw.dtype}")
    name = backend()
    if name == "cv2":
        cv2 = _load_backend("cv2")
        if not cv2.imwrite(str(path), np.ascontiguousarray(raw), [cv2.IMWRITE_PNG_COMPRESSION, 1]):
            raise OSError(f"cannot write {path}")
    else:
        Image = _load_backend("pil")
        Image.fromarray(np.ascontiguousarray(raw)).save(path, format="PNG", compress_level=1)


def image_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """``(width, height)`` of an image file, read from the header where the backend allows it."""
    path = Path(path)
    _check_file(path)
    try:
        Image = _load_backend("pil")
    except ImportError:
        Image = None
    if Image is not None and os.environ.get("LOGOGEO_IMAGE_BACKEND", "").strip().lower() != "cv2":
        try:
            with Image.open(path) as im:
                return int(im.size[0]), int(im.size[1])
        except OSError as exc:
            raise ImageReadError(f"cannot read the header of image {path}: {exc}") from exc
    backend()  # the ImportError / ValueError of an unusable backend; past it, the backend is OpenCV
    img = _cv2_decode(_read_bytes(path, "image"), path, "image")
    return int(img.shape[1]), int(img.shape[0])
