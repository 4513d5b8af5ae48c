"""typer commands built from config dataclasses (the options of ``logogeo train localizer|planner``).

:func:`dataclass_command` turns a function taking config objects into a typer command with one
option per field that carries a ``help`` string (see :mod:`logogeo.dataclass_fields`): the option
is ``--kebab-case`` of the field name, with the field's type, default and help; bools are
``--x/--no-x``; dict fields take JSON text. A ``ValueError`` raised by the library while building
or running becomes a ``typer.BadParameter`` here, in the CLI layer.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, Optional

import typer

from logogeo.dataclass_fields import build, option_fields

__all__ = ["dataclass_command"]


def dataclass_command(fn: Callable[..., Any], *classes: type) -> Callable[..., None]:
    """A typer command function: parses the options of ``classes`` and calls ``fn(*configs)``."""
    fields = option_fields(*classes)
    params = []
    annotations: dict[str, Any] = {}
    for o in fields:
        decl = f"{o.flag}/--no-{o.flag[2:]}" if o.type is bool else o.flag
        tp: Any = str if o.type is dict else o.type
        tp = Optional[tp] if o.optional else tp  # noqa: UP045 - typer reads it at runtime
        default = str(o.default).replace("'", '"') if o.type is dict else o.default
        option = typer.Option(default, decl, help=o.help, show_default=True)
        params.append(inspect.Parameter(o.name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=tp))
        annotations[o.name] = tp

    @functools.wraps(fn)
    def command(**values: Any) -> None:
        try:
            configs = build(classes, values)
        except (ValueError, TypeError) as exc:
            raise typer.BadParameter(str(exc)) from None
        try:
            fn(*configs)
        except ValueError as exc:  # library errors (incl. ConfigError) are the user's input
            raise typer.BadParameter(str(exc)) from None

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = annotations
    del command.__wrapped__  # typer must read the signature above, not fn's
    return command

