"""Command-line option parsing shared by the experiments (``logogeo drift``, ``logogeo navigate``).

Library code raises :class:`~logogeo.config.ConfigError` (a ValueError) for a bad option; a typer
command runs it inside :func:`bad_parameter`, which turns that into ``typer.BadParameter``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from logogeo.config import ConfigError

__all__ = ["split_names", "require_names", "check_nonempty", "load_name_configs", "NamedConfig", "check_configs",
           "output_folder", "bad_parameter", "check_config_names", "report_failures", "check_output_entries"]


def split_names(text: str | None) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``."""
    return [x.strip() for x in (text or "").split(",") if x.strip()]


_EXAMPLE = {"localizer": "oracle", "planner": "astar", "scene family": "home"}


def require_names(text: str | None, option: str, what: str) -> list[str]:
    """:func:`split_names`, or ConfigError when the list is empty (``-l ""`` would run nothing)."""
    names = split_names(text)
    check_nonempty(names, option, what)
    return names


def check_nonempty(names: Sequence[str], option: str, what: str) -> None:
    """ConfigError when the list of names an option gives is empty (``-l ""`` would run nothing)."""
    if not names:
        raise ConfigError(f"{option} is empty: give at least one {what} name, e.g. {option} {_EXAMPLE.get(what, 'x')}")



def check_output_entries(path: Path, folders: Sequence[str] = (), files: Sequence[str] = ()) -> None:
    """ConfigError when an entry a command will write inside the output folder ``path`` is in the way.

    ``folders`` (relative paths such as ``"plots"``) must be folders or absent: a file, or a link to
    nothing, there would fail the command's ``mkdir`` after it had run its jobs; ``files`` (such as
    ``"results.json"``) must not be folders. The message names the path; nothing is created or changed.
    """
    path = Path(path)
    for rel in folders:
        p = path / rel
        if (p.exists() or p.is_symlink()) and not p.is_dir():
            raise ConfigError(f"{p} exists and is not a folder (this command writes a folder there): "
                              "move it away or choose another --out")
    for rel in files:
        p = path / rel
        if p.is_dir():
            raise ConfigError(f"{p} is a folder (this command writes a file there): "
                              "move it away or choose another --out")


def output_folder(path: Path, folders: Sequence[str] = (), files: Sequence[str] = ()) -> Path:
    """Create the output folder ``path`` (and its parents); ConfigError when it cannot be created or written,
    or when one of the ``folders`` or ``files`` the command writes in it is in the way
    (:func:`check_output_entries`, checked before anything is created)."""
    path = Path(path)
    check_output_entries(path, folders, files)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"--out {path} exists and is not a folder: choose another --out") from None
    except OSError as exc:
        raise ConfigError(f"cannot create --out {path}: {exc.strerror or exc}; choose a writable folder") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {path} is not writable: choose a writable folder")
    return path


@dataclass(frozen=True)
class NamedConfig:
    """One name's ``--config`` options, parsed once: ``given``, what the user wrote (its JSON form: it wins
    over platform defaults and is part of resume keys), and ``config``, the config object it makes."""

    name: str
    given: dict[str, Any]
    config: Any


def check_configs(registry: Any, configs: dict[str, dict[str, Any]], used: Sequence[str]) -> dict[str, NamedConfig]:
    """The config object of each name in ``used`` that ``configs`` (``--config``'s) gives options, checked
    before running: ConfigError for an unknown or bad key or value.

    ``registry`` is :mod:`localizers` or :mod:`planners` (with ``config_class``); ``used`` are the
    names of that kind in this run (see :func:`check_config_names` for options of a name it does not use).
    """
    from logogeo.config import make_config

    return {name: NamedConfig(name, dict(configs[name]),
                              make_config(registry.config_class(name), configs[name], owner=name))
            for name in used if name in configs}


def check_config_names(configs: dict[str, dict[str, Any]], used: Sequence[str]) -> None:
    """ConfigError for a ``--config`` entry that names nothing this run uses (a typo would be ignored)."""
    unused = sorted(set(configs) - set(used))
    if unused:
        raise ConfigError(f"--config has options for {', '.join(map(repr, unused))}, which this run does not use "
                          f"(it runs {', '.join(used)}): check the spelling")


def load_name_configs(text: str | None) -> dict[str, dict[str, Any]]:
    """Per-name options from JSON text or a JSON file: ``{"astar": {"history": 30}}`` (ConfigError if malformed)."""
    if not text:
        return {}
    p = Path(text)
    try:
        raw = p.read_text() if len(text) < 4096 and p.is_file() else text
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"--config file {p} cannot be read: {exc}") from None
    try:
        cfg = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--config must be JSON (or a JSON file) like "
                          f"'{{\"astar\": {{\"history\": 30}}}}': {exc}") from None
    if not isinstance(cfg, dict) or not all(isinstance(v, dict) for v in cfg.values()):
        raise ConfigError("--config must map planner/localizer names to dicts of options")
    return cfg


@contextmanager
def bad_parameter(param_hint: str | None = None) -> Iterator[None]:
    """Inside a typer command: a :class:`~logogeo.config.ConfigError` from the library becomes
    ``typer.BadParameter`` (a usage error, exit code 2, without a traceback), naming the option
    ``param_hint`` when given."""
    try:
        yield
    except ConfigError as exc:
        raise typer.BadParameter(str(exc), param_hint=param_hint) from None


def report_failures(rows: Sequence[dict[str, Any]], label: Callable[[dict[str, Any]], str], what: str) -> None:
    """After a command's summary: print its failure rows last (stderr); exit 1 when every job failed.

    A partial failure keeps exit code 0 (the summary counts the failures against their methods).
    """
    from eval.results import is_failed

    failed = [r for r in rows if is_failed(r)]
    for r in failed:
        typer.echo(f"failed: {label(r)}: {r.get('error')}", err=True)
    if rows and len(failed) == len(rows):
        typer.echo(f"error: all {len(rows)} {what} failed (kept as failure rows in results.json; "
                   "fix the cause and rerun with --retry-failed)", err=True)
        raise typer.Exit(1)
    if failed:
        typer.echo(f"{len(failed)} of {len(rows)} {what} failed (rerun them with --retry-failed)", err=True)


def call_command(command: Callable[..., Any], **given: Any) -> Any:
    """Call a typer command function from Python with ``given`` arguments and every other parameter
    at its command-line default (a typer ``Option``/``Argument`` default is its ``.default``), so a
    command that runs another one (``demo`` runs ``drift``) never passes a stale argument list."""
    import inspect

    kwargs: dict[str, Any] = {}
    for name, p in inspect.signature(command).parameters.items():
        if name in given:
            kwargs[name] = given[name]
        elif p.default is not inspect.Parameter.empty:
            d = p.default
            kwargs[name] = d.default if isinstance(d, (typer.models.OptionInfo, typer.models.ArgumentInfo)) else d
    unknown = set(given) - set(kwargs)
    if unknown:
        raise TypeError(f"{command.__name__} has no parameter(s) {sorted(unknown)}")
    return command(**kwargs)
