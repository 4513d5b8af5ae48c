"""typer commands built from config dataclasses (``logogeo drift``, ``generate``, ``ablate``, ``train``).

:func:`dataclass_command` turns a function taking config objects into a typer command with one
option per field that carries a ``help`` string (see :mod:`logogeo.dataclass_fields`): the option
is ``--kebab-case`` of the field name (or its ``flag``), with its ``short`` flag, the field's type,
default and help; bools are ``--x/--no-x`` (or a ``switch``); dict fields take JSON text, tuple
fields comma-separated text (of paths: the option repeated). A ``min`` is shown as typer shows a
range (``<int range> [x>=1]``) and checked by the config's ``validate()``, not by typer, so each
constraint is checked in one place. A ``ValueError`` raised by the library while building or running
becomes a ``typer.BadParameter`` here, in the CLI layer.
"""

from __future__ import annotations

import functools
import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Optional

import typer

from logogeo.dataclass_fields import OptionField, build, option_fields

__all__ = ["dataclass_command"]


def _parameter(o: OptionField, default: Any) -> inspect.Parameter:
    """The typer parameter of one option (``default``: the field's, or the command's own)."""
    tp: Any = o.type
    if o.type is bool and o.meta.get("switch"):
        default = False  # the flag's presence; the command flips the field's default
    elif o.type is dict or "parse" in o.meta:
        tp, default = str, None if "parse" in o.meta or default is None else json.dumps(default)
    elif o.type is tuple and o.item is str:
        tp, default = str, None if default is None else ",".join(default)
    elif o.type is tuple:
        tp, default = list[o.item], None  # type: ignore[name-defined]
    tp = Optional[tp] if default is None else tp  # noqa: UP045 - typer reads it at runtime
    metavar = f"<{o.type.__name__} range> [x>={o.meta['min']}]" if "min" in o.meta else None
    show = o.meta.get("show_default", not (o.type is bool and o.meta.get("switch")))
    option = typer.Option(default, *o.flags, help=o.help, show_default=show, hidden=o.meta.get("hidden", False),
                          metavar=metavar)
    return inspect.Parameter(o.name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=tp)


def _value(o: OptionField, given: Any) -> Any:
    """The field value of what typer parsed (a switch's presence flips the field's default)."""
    if o.type is bool and o.meta.get("switch"):
        return (not o.default) if given else o.default
    if o.type is tuple and o.item is Path:
        return o.default if not given else tuple(given)
    return given


def dataclass_command(fn: Callable[..., Any], *classes: type,
                      defaults: dict[str, Any] | None = None, given: bool = False) -> Callable[..., None]:
    """A typer command function: parses the options of ``classes`` and calls ``fn(*configs)``.

    ``defaults`` replace fields' defaults in this command (by option name: ``{"out": Path("out/x")}``);
    ``given``: also pass ``given=`` the field names of the options the command line (or the environment) set,
    for a command that compares them with a saved run's (``logogeo navigate --manifest``).
    """
    fields = option_fields(*classes)
    defaults = dict(defaults or {})
    unknown = set(defaults) - {o.name for o in fields}
    if unknown:
        raise TypeError(f"defaults for options that {fn.__name__} does not have: {sorted(unknown)}")
    params = [_parameter(o, defaults.get(o.name, o.default)) for o in fields]

    if given:  # typer hands a Context-annotated parameter the click context
        params.insert(0, inspect.Parameter("ctx", inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context))
    field_of = {o.name: o.path[-1] for o in fields}  # option name -> field name (a ``flag`` renames the option)

    @functools.wraps(fn)
    def command(ctx: typer.Context | None = None, **parsed: Any) -> None:
        # None: not given (an optional field's None is its value); the field keeps its default
        values = {o.name: _value(o, parsed[o.name]) for o in fields
                  if o.name in parsed and (parsed[o.name] is not None or o.optional)}
        try:
            configs = build(classes, values)
        except (ValueError, TypeError) as exc:
            raise typer.BadParameter(str(exc)) from None
        extra: dict[str, Any] = {}
        if given and ctx is not None:
            extra["given"] = {f for k, f in field_of.items() if getattr(ctx.get_parameter_source(k), "name", None)
                              in ("COMMANDLINE", "ENVIRONMENT")}
        try:
            fn(*configs, **extra)
        except ValueError as exc:  # library errors (incl. ConfigError) are the user's input
            raise typer.BadParameter(str(exc)) from None

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    del command.__wrapped__  # typer must read the signature above, not fn's
    return command
