"""Reading a text file with an error that names the file, the line and the byte (private).

Every text format logogeo reads (TUM trajectories, rgb.txt / depth.txt lists, JSON sidecars,
7-Scenes matrices) is UTF-8 (ASCII in practice). A file with another encoding, or a binary file,
raises the caller's error class (a ValueError) as ``"<path>:<line>: not UTF-8 text (byte 0x.. at
column ..)"`` instead of a bare ``UnicodeDecodeError``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["read_text"]


def read_text(path: str | os.PathLike[str], error: type[Exception] = ValueError, what: str = "text file") -> str:
    """The text of a UTF-8 file (a leading byte-order mark is dropped; newlines as in the file).

    Raises FileNotFoundError or IsADirectoryError naming ``path``, and ``error`` naming the path,
    the 1-based line and column and the offending byte when the file is not UTF-8.
    """
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a folder, expected a {what}")
    if not p.exists():
        raise FileNotFoundError(f"{what} not found: {p}")
    data = p.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line_start = data.rfind(b"\n", 0, exc.start) + 1
        lineno = data.count(b"\n", 0, exc.start) + 1
        byte = data[exc.start]
        raise error(
            f"{p}:{lineno}: not UTF-8 text (byte 0x{byte:02x} at column {exc.start - line_start + 1}); "
            f"a {what} must be UTF-8 (ASCII) text"
        ) from None
