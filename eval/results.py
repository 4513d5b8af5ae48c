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

__all__ = ["ResultsTable", "markdown_table"]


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
            try:
                loaded = json.loads(self.json_path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(
                    f"{self.json_path} is not valid JSON ({exc}); move it away to start afresh"
                ) from exc
            if not isinstance(loaded, list):
                raise ValueError(f"{self.json_path} must hold a list of rows")
            self.rows = [dict(r) for r in loaded]

    def key_of(self, row: dict[str, Any]) -> tuple[Any, ...]:
        """The job key of a row (or of a job description with the key fields)."""
        return tuple(row.get(k) for k in self.key)  # a row from an older key scheme never matches

    def done(self) -> set[tuple[Any, ...]]:
        """Keys of the jobs already in the table."""
        return {self.key_of(r) for r in self.rows}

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
