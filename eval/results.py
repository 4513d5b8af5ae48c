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
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from logogeo.atomic import atomic_write
from logogeo.config import ConfigError

__all__ = ["RESULTS_SCHEMA", "FAILED", "ResultsFileError", "ResultsTable", "failure_row", "is_failed",
           "markdown_table"]

RESULTS_SCHEMA = 3
"""Version of the result rows, part of every resume key (the ``schema`` field of a row).

Bump it whenever a figure of an unchanged job would change: a metric's definition (ATE alignment,
RPE segments, SPL, the success or stuck rule), a default that a job does not name in its key (a
localizer's or planner's config default, a closed-loop or reader default), or the meaning of a
row field. Rows of an older schema are then rerun, never reported beside new ones.
History: 1 (no ``schema`` field: keys without the dataset digest and the run options), 2,
3 (navigate: success needs the goal in sight, any-angle SPL, PE and goal error at the final step, the
planner's own pose in end-to-end rows).
"""

FAILED = "failed"
"""The ``status`` of a failure row: the job raised (or was lost on most frames); metrics are empty."""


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
        out: the output folder.
        key: the fields that identify a job (e.g. ``("sequence", "localizer")``).
    """

    def __init__(self, out: Path, key: Sequence[str]) -> None:
        self.out = Path(out)
        self.key = tuple(key)
        self.json_path = self.out / "results.json"
        self.csv_path = self.out / "results.csv"
        self.rows: list[dict[str, Any]] = []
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
