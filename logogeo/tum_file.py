"""TUM trajectory files: :func:`read_tum` and :func:`write_tum` (``timestamp tx ty tz qx qy qz qw``).

The format of the TUM RGB-D benchmark and of evo's ``tum`` file interface: one pose per line,
the translation and the unit quaternion (x, y, z, w) of ``T_world_body``. The names are also
exported by :mod:`logogeo.trajectory`, where they were first defined.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Union

import numpy as np

from logogeo._text import read_text
from logogeo._trajectory import Trajectory
from logogeo.atomic import atomic_write

__all__ = ["TUMFormatError", "read_tum", "write_tum"]

PathLike = Union[str, "os.PathLike[str]"]


class TUMFormatError(ValueError):
    """Raised for a malformed TUM trajectory file; the message names the file and line."""


_TUM_COLUMNS = "timestamp tx ty tz qx qy qz qw"


def read_tum(path: PathLike) -> Trajectory:
    """Read a TUM RGB-D trajectory file (``timestamp tx ty tz qx qy qz qw`` per line) as SE3.

    Lines starting with ``#`` (and anything after a ``#``) and blank lines are ignored; values
    are separated by whitespace (commas are accepted too). Accepts ``str`` or ``Path``.
    Quaternions are normalised. Raises :class:`TUMFormatError` (a ``ValueError``) naming the file
    and the 1-based line number for a row with the wrong number of columns, a non-numeric or
    non-finite value, a zero quaternion, a timestamp smaller than the previous one or bytes that
    are not UTF-8 text; ``FileNotFoundError`` / ``IsADirectoryError`` naming the path.
    """
    from logogeo.lie import SE3

    p = Path(path)
    rows: list[list[float]] = []
    linenos: list[int] = []
    text = read_text(p, TUMFormatError, "TUM trajectory file")
    for lineno, raw in enumerate(text.split("\n"), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise TUMFormatError(
                f"{p}:{lineno}: expected 8 columns ({_TUM_COLUMNS}), got {len(fields)}: "
                f"{raw.rstrip()!r}"
            )
        try:
            values = [float(x) for x in fields]
        except ValueError:
            bad = next(x for x in fields if not _is_float(x))
            raise TUMFormatError(
                f"{p}:{lineno}: non-numeric value {bad!r} in column "
                f"{fields.index(bad) + 1} ({_TUM_COLUMNS.split()[fields.index(bad)]})"
            ) from None
        if not all(math.isfinite(v) for v in values):
            col = next(i for i, v in enumerate(values) if not math.isfinite(v))
            raise TUMFormatError(
                f"{p}:{lineno}: non-finite value {fields[col]!r} in column {col + 1} "
                f"({_TUM_COLUMNS.split()[col]})"
            )
        qn = math.sqrt(sum(v * v for v in values[4:]))
        if qn < 1e-12:
            raise TUMFormatError(f"{p}:{lineno}: zero quaternion (qx qy qz qw all 0)")
        if rows and values[0] < rows[-1][0]:
            raise TUMFormatError(
                f"{p}:{lineno}: timestamp {fields[0]} is smaller than the previous one "
                f"{rows[-1][0]!r} (line {linenos[-1]}); timestamps must be non-decreasing"
            )
        rows.append(values)
        linenos.append(lineno)
    if not rows:
        raise TUMFormatError(f"{p}: no poses found (expected lines '{_TUM_COLUMNS}')")
    data = np.asarray(rows, dtype=np.float64)
    q = data[:, 4:8]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return Trajectory(data[:, 0], SE3.from_quat_xyzw(q, data[:, 1:4]))


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def write_tum(path: PathLike, traj: Trajectory) -> None:
    """Write ``traj`` as a TUM file, atomically (:func:`logogeo.atomic.atomic_write`; parent folders
    are created).

    Values are written with Python's shortest round-trip representation, so :func:`read_tum`
    gives back the same timestamps and positions bit for bit (rotations to ~1e-16).
    A planar (SE2) trajectory is written as SE3 on the ground plane ``z = 0``. A header comment
    line names the columns.
    """
    if not isinstance(traj, Trajectory):
        raise TypeError(f"write_tum needs a Trajectory, got {type(traj).__name__}")
    t3 = traj.to_se3()
    poses = t3.poses
    q = np.asarray(poses.quat_xyzw, dtype=np.float64).reshape(len(t3), 4)
    xyz = t3.positions
    table = np.concatenate([t3.timestamps[:, None], xyz, q], axis=1).tolist()
    lines = ["# " + _TUM_COLUMNS + "\n"]
    lines.extend(" ".join(repr(v) for v in row) + "\n" for row in table)
    atomic_write(path, "".join(lines))
