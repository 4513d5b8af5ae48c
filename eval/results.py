"""A results table written atomically row by row, so that an interrupted run resumes.

Every experiment (the drift study, the closed-loop benchmark) appends one row per finished job.
After each row, ``results.json`` and ``results.csv`` are rewritten atomically
(:func:`logogeo.atomic.atomic_write`); a rerun with the same output folder loads them and skips the
jobs whose key is already there.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import weakref
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from logogeo.atomic import atomic_write
from logogeo.config import ConfigError

__all__ = ["RESULTS_SCHEMA", "FAILED", "ResultsFileError", "OutputInUse", "ResultsTable", "failure_row", "is_failed",
           "markdown_table", "lock_folder", "FolderLock"]

RESULTS_SCHEMA = 4
"""Version of the result rows, part of every resume key (the ``schema`` field of a row).

Bump it whenever a figure of an unchanged job would change: a metric's definition (ATE alignment,
RPE segments, SPL, the success or stuck rule), a default that a job does not name in its key (a
localizer's or planner's config default, a closed-loop or reader default), or the meaning of a
row field. Rows of an older schema are then rerun, never reported beside new ones.
History: 1 (no ``schema`` field: keys without the dataset digest and the run options), 2,
3 (navigate: success needs the goal in sight, any-angle SPL, PE and goal error at the final step, the
planner's own pose in end-to-end rows), 4 (open3d-rgbd builds its image pyramid in numpy, so it
repeats bit for bit; the hand-held defaults chosen on every stretch of 7-Scenes).
"""

FAILED = "failed"
"""The ``status`` of a failure row: the job raised (or was lost on most frames); metrics are empty."""


class OutputInUse(ConfigError):
    """Another process is writing to the same output folder (:func:`lock_folder`)."""


_HELD: dict[str, list[int]] = {}  # folder -> [fd, number of holders in this process]


def _release(folder: str) -> None:
    held = _HELD.get(folder)
    if held is None:
        return
    held[1] -= 1
    if held[1] <= 0:
        del _HELD[folder]
        os.close(held[0])  # closing the descriptor releases the lock


class FolderLock:
    """The handle :func:`lock_folder` returns: the lock is held while the handle lives."""

    def __init__(self, folder: str) -> None:
        self.folder = folder


def lock_folder(folder: Path) -> FolderLock:
    """Hold an exclusive lock on ``folder`` (``folder/.lock``, ``fcntl.flock``; the folder is created)
    while the returned handle lives.

    Two runs writing rows into one output folder would each rewrite ``results.json`` from their own
    copy, so one run's rows would vanish, and with the same job in both a row's figures could belong
    to one run and its trajectory file to the other. The second run therefore stops at once with
    :class:`OutputInUse` (a usage error naming the folder and the other run's pid). Holders in one
    process share the lock; the operating system drops it when the process ends, so a crashed run
    never leaves a stale lock. Where ``fcntl`` is missing (Windows) nothing is locked.
    """
    Path(folder).mkdir(parents=True, exist_ok=True)
    key = str(Path(folder).resolve())
    handle = FolderLock(key)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return handle
    if key in _HELD:
        _HELD[key][1] += 1
    else:
        path = Path(key) / ".lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                other = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise OutputInUse(f"{folder} is in use by another run (pid {other}): wait for it to finish, "
                              "or give this run another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        _HELD[key] = [fd, 1]
    weakref.finalize(handle, _release, key)
    return handle


class ResultsFileError(ConfigError):
    """A ``results.json`` that is not a list of rows (truncated, ``{}``, ``[1, 2]``): a usage error."""


def failure_row(fields: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """The row of a failed job: its key and name ``fields``, ``status`` "failed" and the error text."""
    return {**fields, "status": FAILED, "error": f"{type(exc).__name__}: {exc}"}


def is_failed(row: dict[str, Any]) -> bool:
    """Whether a row is a failure row (:func:`failure_row`)."""
    return row.get("status") == FAILED


def _clean(value: Any) -> Any:
    """JSON-safe value: numpy scalars to Python, NaN/inf to None."""
    if hasattr(value, "item") and callable(value.item):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class ResultsTable:
    """Rows of one experiment in ``out/results.json`` and ``out/results.csv``.

    Args:
        out: the output folder (which must exist). The table holds its lock (:func:`lock_folder`)
            while it lives: a second run into the same folder raises :class:`OutputInUse`.
        key: the fields that identify a job (e.g. ``("sequence", "localizer")``).
    """

    def __init__(self, out: Path, key: Sequence[str]) -> None:
        self.out = Path(out)
        self.key = tuple(key)
        self.json_path = self.out / "results.json"
        self.csv_path = self.out / "results.csv"
        self.rows: list[dict[str, Any]] = []
        self._lock = lock_folder(self.out)  # before reading: no other run rewrites the rows under us
        if self.json_path.exists():
            self.rows = self._load()

    def _corrupt(self, why: str) -> ResultsFileError:
        return ResultsFileError(
            f"{self.json_path} is corrupt ({why}); it is left untouched: move it away (or delete it) "
            f"to start afresh, or use a fresh --out")

    def _load(self) -> list[dict[str, Any]]:
        try:
            loaded = json.loads(self.json_path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise self._corrupt(f"not valid JSON: {exc}") from None
        except UnicodeDecodeError:
            raise self._corrupt("not UTF-8 text") from None
        except OSError as exc:
            raise self._corrupt(f"unreadable: {exc.strerror or exc}") from None
        if not isinstance(loaded, list):
            raise self._corrupt(f"a JSON {type(loaded).__name__}, not a list of rows")
        bad = [k for k, r in enumerate(loaded) if not isinstance(r, dict)]
        if bad:
            raise self._corrupt(f"entry {bad[0]} is {json.dumps(loaded[bad[0]])[:40]}, not a row object")
        return [dict(r) for r in loaded]

    def key_of(self, row: dict[str, Any]) -> tuple[Any, ...]:
        """The job key of a row (or of a job description with the key fields)."""
        return tuple(row.get(k) for k in self.key)  # a row from an older key scheme never matches

    def done(self, retry_failed: bool = False) -> set[tuple[Any, ...]]:
        """Keys of the jobs already in the table (without the failed ones if ``retry_failed``)."""
        return {self.key_of(r) for r in self.rows if not (retry_failed and is_failed(r))}

    def add(self, row: dict[str, Any]) -> None:
        """Add (or replace, same key) one row and rewrite both files atomically."""
        row = {k: _clean(v) for k, v in row.items()}
        k = self.key_of(row)
        self.rows = [r for r in self.rows if self.key_of(r) != k] + [row]
        self.write()

    def write(self) -> None:
        """Rewrite ``results.json`` and ``results.csv`` atomically."""
        atomic_write(self.json_path, json.dumps(self.rows, indent=1) + "\n")
        fields: list[str] = []
        for r in self.rows:
            fields.extend(f for f in r if f not in fields)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for r in self.rows:
            writer.writerow({f: "" if r.get(f) is None else r.get(f) for f in fields})
        atomic_write(self.csv_path, buf.getvalue())


def markdown_table(rows: Iterable[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Render rows as a markdown table.

    Args:
        rows: dicts.
        columns: ``(field, header, format)`` triples, e.g. ``("ate_rmse_m", "ATE (m)", ".4f")``;
            a missing or None value prints as an en dash.
    """
    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        cells = []
        for field, _, fmt in columns:
            v = r.get(field)
            cells.append("–" if v is None else format(v, fmt) if fmt else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
