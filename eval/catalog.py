"""``logogeo localizers`` and ``logogeo planners``: what the registries hold.

For each registered name: whether it is available (its module and optional dependencies are
installed, checked without importing them), a one-line description (the first paragraph of its
class docstring) and its options, the fields of its config dataclass with their defaults (the keys
that ``--config '{"NAME": {...}}'`` and ``localizers.create(NAME, **options)`` accept).

Only the available entries are imported, and only when the command runs, so ``logogeo --help``
stays light; an entry whose dependencies are missing says what to install.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import textwrap
from dataclasses import dataclass
from typing import Any

import typer

__all__ = ["Entry", "catalog", "format_catalog", "localizers_command", "planners_command"]


@dataclass(frozen=True)
class Entry:
    """One registered name."""

    name: str
    available: bool
    description: str  # for an unavailable entry: what is missing and how to install it
    options: tuple[tuple[str, Any], ...] = ()
    note: str = ""


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return "(required)"


def _description(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    return " ".join(doc.split("\n\n")[0].split())


def catalog(kind: str) -> list[Entry]:
    """The entries of the ``"localizers"`` or ``"planners"`` registry, sorted by name."""
    if kind not in ("localizers", "planners"):
        raise ValueError(f"kind must be 'localizers' or 'planners', got {kind!r}")
    package = importlib.import_module(kind)
    registry = package.REGISTRY  # a logogeo.registry.Registry
    entries = []
    for name in package.registered():
        try:  # checks the module and its dependencies first: an unavailable entry imports nothing
            cls = registry.resolve(name)
        except ImportError as exc:
            entries.append(Entry(name, False, str(exc)))
            continue
        config = package.config_class(name)
        options = tuple((f.name, _default(f)) for f in dataclasses.fields(config) if f.init)
        note = ""
        if kind == "localizers" and name == "drifted":
            note = "in navigate, 'drifted@S' sets strength_pct=S (--drift-sweep adds one per S)"
        if kind == "planners" and not getattr(cls, "uses_localizer", True):
            note = "end to end: runs once per episode beside no localizer (rows labelled 'none')"
        entries.append(Entry(name, True, _description(cls), options, note=note))
    return entries


def format_catalog(entries: list[Entry], width: int = 100) -> str:
    """The text of ``logogeo localizers`` / ``logogeo planners``."""
    lines: list[str] = []
    for e in entries:
        lines.append(f"{e.name}  [{'available' if e.available else 'not available'}]")
        lines.extend(textwrap.wrap(e.description, width, initial_indent="  ", subsequent_indent="  "))
        if e.note:
            lines.extend(textwrap.wrap(e.note, width, initial_indent="  note: ", subsequent_indent="    "))
        if e.options:
            text = ", ".join(f"{k}={v!r}" for k, v in e.options)
            lines.extend(textwrap.wrap(text, width, initial_indent="  options: ", subsequent_indent="    ",
                                       break_on_hyphens=False))
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


_USAGE = ("Set options with --config '{{\"NAME\": {{\"KEY\": VALUE}}}}' (logogeo {cmd}) or "
          "{pkg}.create(NAME, KEY=VALUE).")


def localizers_command() -> None:
    """List the localizers: name, availability, description and options (config keys with defaults)."""
    typer.echo(format_catalog(catalog("localizers")))
    typer.echo(_USAGE.format(cmd="drift / navigate", pkg="localizers"))


def planners_command() -> None:
    """List the planners: name, availability, description and options (config keys with defaults)."""
    typer.echo(format_catalog(catalog("planners")))
    typer.echo(_USAGE.format(cmd="navigate", pkg="planners"))
