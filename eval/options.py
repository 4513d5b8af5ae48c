"""Command-line option parsing shared by the experiments (``logogeo drift``, ``logogeo navigate``).

Library code raises :class:`~logogeo.config.ConfigError` (a ValueError) for a bad option; a typer
command runs it inside :func:`bad_parameter`, which turns that into ``typer.BadParameter``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer

from logogeo.config import ConfigError

__all__ = ["split_names", "load_name_configs", "bad_parameter"]


def split_names(text: str | None) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``."""
    return [x.strip() for x in (text or "").split(",") if x.strip()]


def load_name_configs(text: str | None) -> dict[str, dict[str, Any]]:
    """Per-name options from JSON text or a JSON file: ``{"astar": {"history": 30}}`` (ConfigError if malformed)."""
    if not text:
        return {}
    p = Path(text)
    raw = p.read_text() if p.exists() else text
    try:
        cfg = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--config must be JSON (or a JSON file) like "
                          f"'{{\"astar\": {{\"history\": 30}}}}': {exc}") from None
    if not isinstance(cfg, dict) or not all(isinstance(v, dict) for v in cfg.values()):
        raise ConfigError("--config must map planner/localizer names to dicts of options")
    return cfg


@contextmanager
def bad_parameter() -> Iterator[None]:
    """Inside a typer command: a :class:`~logogeo.config.ConfigError` from the library becomes
    ``typer.BadParameter`` (a usage error, exit code 2, without a traceback)."""
    try:
        yield
    except ConfigError as exc:
        raise typer.BadParameter(str(exc)) from None
