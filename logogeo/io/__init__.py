"""Datasets as lazy sequences of RGB-D frames, and the project's own sequence files.

- :class:`RGBDFrame`: timestamp (s), rgb ``(H, W, 3)`` uint8, depth ``(H, W)`` float32 metres
  (0 = invalid), camera, ground-truth ``T_world_cam`` (SE3 or None), index.
- :class:`RGBDSequence`: ``len``, ``seq[i]``, ``seq[a:b]``, iteration (images are read on access),
  ``.name``, ``.camera``, ``.mount``, ``.groundtruth``, ``.meta``, ``.path``, ``.timestamps``;
  :class:`FileSequence` (what the readers return) and :class:`InMemorySequence` (a list of frames).
- :func:`read_sequence` detects the layout of a folder and opens it; the readers for each layout
  (:func:`read_project`, :func:`read_tum_rgbd`, :func:`read_seven_scenes`,
  :func:`read_interndata`) can be called directly.
- :func:`write_sequence` writes frames in the project's layout (TUM RGB-D + ``logogeo.json``)
  atomically; the sidecar schema is documented in :mod:`logogeo.io.project`.

Platform: every reader says what carried the camera, in ``seq.meta["platform"]`` (one of
:data:`PLATFORMS`): "hand-held" for 7-Scenes and the TUM RGB-D sequences, except TUM's
``pioneer`` sequences, which are "ground-robot" like InternData and the project's own sequences
(whose sidecar ``extras`` may say otherwise). Localizers take their defaults from it
(``LocalizerConfig.platform_defaults``).

Image files are read with OpenCV or Pillow, imported on first use (``import logogeo.io``
imports numpy only).

The reader type is :class:`RGBDSequence` (not ``Sequence``, which would shadow
``collections.abc.Sequence``).
"""

from __future__ import annotations

import inspect
import os
from pathlib import Path
from typing import Any

from ._images import ImageReadError
from .frames import BAD_FRAMES, FileSequence, InMemorySequence, RGBDFrame, RGBDSequence, SequenceError
from .interndata import read_interndata
from .project import read_project, write_sequence
from .seven_scenes import read_seven_scenes
from .tum_rgbd import read_tum_rgbd

__all__ = [
    "RGBDFrame",
    "RGBDSequence",
    "FileSequence",
    "InMemorySequence",
    "SequenceError",
    "ImageReadError",
    "BAD_FRAMES",
    "read_sequence",
    "write_sequence",
    "read_project",
    "read_tum_rgbd",
    "read_seven_scenes",
    "read_interndata",
    "detect_layout",
    "LAYOUTS",
    "PLATFORMS",
]

PLATFORMS = ("ground-robot", "hand-held")
"""Values of ``RGBDSequence.meta["platform"]``: what carried the camera."""

LAYOUTS = ("logogeo", "tum", "7scenes", "interndata")
"""Layout names accepted by ``read_sequence(path, layout=...)`` and found in ``RGBDSequence.meta["layout"]``."""

_READERS: dict[str, Any] = {
    "logogeo": read_project,
    "tum": read_tum_rgbd,
    "7scenes": read_seven_scenes,
    "interndata": read_interndata,
}

_LOOKED_FOR = (
    "logogeo.json (logogeo sequence), rgb.txt + depth.txt (TUM RGB-D), "
    "frame-XXXXXX.color.png/.jpg (7-Scenes), data.json + rgb/ (InternData-N1)"
)


def detect_layout(path: str | os.PathLike[str]) -> str:
    """The layout of a sequence folder: ``"logogeo"``, ``"tum"``, ``"7scenes"`` or ``"interndata"``.

    Checked in that order: ``logogeo.json``; ``rgb.txt`` and ``depth.txt``;
    ``frame-XXXXXX.color.*`` files; ``data.json`` with an ``rgb/`` folder.
    Raises FileNotFoundError / NotADirectoryError for a missing folder or a file, and
    SequenceError (a ValueError) naming what was looked for when no layout matches.
    """
    from .interndata import is_interndata
    from .project import SIDECAR_NAME, is_temporary_folder
    from .seven_scenes import is_seven_scenes

    folder = Path(path)
    if not folder.exists():
        raise FileNotFoundError(f"sequence folder not found: {folder}")
    if not folder.is_dir():
        raise NotADirectoryError(f"a sequence is a folder, but {folder} is a file")
    if is_temporary_folder(folder):
        raise SequenceError(
            f"{folder}: a temporary folder of write_sequence (unfinished or interrupted write); "
            "it is not a sequence"
        )
    if (folder / SIDECAR_NAME).is_file():
        return "logogeo"
    if (folder / "rgb.txt").is_file() and (folder / "depth.txt").is_file():
        return "tum"
    if is_seven_scenes(folder):
        return "7scenes"
    if is_interndata(folder):
        return "interndata"
    present = sorted(p.name + ("/" if p.is_dir() else "") for p in folder.iterdir())
    shown = ", ".join(present[:10]) + (f" and {len(present) - 10} more" if len(present) > 10 else "")
    raise SequenceError(
        f"{folder}: unrecognised sequence layout; looked for {_LOOKED_FOR}; found "
        f"{shown or 'an empty folder'}"
    )


def read_sequence(path: str | os.PathLike[str], *, layout: str | None = None, **options: Any) -> RGBDSequence:
    """Open the sequence in folder ``path``, detecting its layout (see :func:`detect_layout`).

    Args:
        path: the sequence folder.
        layout: force a layout (one of :data:`LAYOUTS`) instead of detecting it.
        **options: passed to the layout's reader, e.g. ``camera=PinholeCamera(...)`` (all
            readers), ``max_diff=0.02`` (TUM), ``fps=30.0`` (7-Scenes, InternData),
            ``depth_scale=`` (TUM, 7-Scenes, InternData), ``extrinsic="auto"`` (InternData),
            ``name=`` (all), ``bad_frames="raise"`` or ``"lost"`` (all: a frame whose image is
            missing, truncated or corrupt raises naming the file, or is returned black with
            all-0 depth, a LOST frame for a localizer, with ``frame.read_error`` set).
            An option the reader does not take raises TypeError.

    Returns:
        a lazy :class:`RGBDSequence` (a :class:`FileSequence`); ``seq.meta["layout"]`` says which.
    """
    if layout is None:
        layout = detect_layout(path)
    elif layout not in _READERS:
        raise ValueError(f"unknown layout {layout!r}: expected one of {LAYOUTS}")
    reader = _READERS[layout]
    params = inspect.signature(reader).parameters
    unknown = sorted(k for k in options if k not in params or k == "path")
    if unknown:
        accepted = ", ".join(k for k in params if k != "path")
        raise TypeError(
            f"read_sequence: option(s) {', '.join(unknown)} not supported by the {layout!r} reader "
            f"({reader.__name__} takes {accepted})"
        )
    return reader(path, **options)


def __getattr__(name: str) -> Any:
    if name == "Sequence":
        raise AttributeError("logogeo.io.Sequence is now logogeo.io.RGBDSequence (the old name "
                             "shadowed collections.abc.Sequence)")
    raise AttributeError(f"module 'logogeo.io' has no attribute {name!r}")
