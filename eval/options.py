"""Command-line option parsing shared by the experiments (``logogeo drift``, ``logogeo navigate``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

__all__ = ["split_names", "load_name_configs"]


def split_names(text: str | None) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``."""
    return [x.strip() for x in (text or "").split(",") if x.strip()]


def load_name_configs(text: str | None) -> dict[str, dict[str, Any]]:
    """Per-name options from JSON text or a JSON file: ``{"astar": {"history": 30}}``."""
    if not text:
        return {}
    p = Path(text)
    raw = p.read_text() if p.exists() else text
    try:
        cfg = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise typer.BadParameter(f"--config must be JSON (or a JSON file) like "
                                 f"'{{\"astar\": {{\"history\": 30}}}}': {exc}") from None
    if not isinstance(cfg, dict) or not all(isinstance(v, dict) for v in cfg.values()):
        raise typer.BadParameter("--config must map planner/localizer names to dicts of options")
    return cfg
