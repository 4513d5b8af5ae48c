"""Command-line options read from config dataclasses: each option and its default live once, in a field.

A field is an option when its metadata has a ``help`` string
(``dataclasses.field(default=..., metadata={"help": "..."})``, optionally a ``flag`` name); a
field whose default factory is itself a dataclass (a nested config) contributes its own option
fields under their leaf names.
:func:`option_fields` lists them, :func:`build` makes the config objects from flat values, and
:func:`argument_parser` / :func:`parse_args` are the tiny argparse front end of the ``python -m``
and ``torchrun`` entry points (the ``logogeo`` command builds typer commands from the same fields,
``eval/dataclass_cli.py``). Standard library only: importing it imports no torch.

Option names are the field names in kebab case (``val_scenes`` -> ``--val-scenes``); a bool field
``x`` is ``--x/--no-x``; a dict field is given as JSON text.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["OptionField", "option_fields", "build", "argument_parser", "parse_args", "parse_value"]


@dataclasses.dataclass(frozen=True)
class OptionField:
    """One command-line option: ``root`` is the index of its config class, ``path`` its attribute path."""

    name: str
    root: int
    path: tuple[str, ...]
    type: type
    optional: bool
    default: Any
    help: str

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")


def _resolve(cls: type, f: dataclasses.Field) -> tuple[type, bool]:
    hint: Any = f.type
    if isinstance(hint, str):
        hint = eval(hint, vars(sys.modules[cls.__module__]))  # noqa: S307 - a field annotation
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{cls.__name__}.{f.name}: only `X | None` unions can be options")
        return inner[0], True
    return (dict if typing.get_origin(hint) is dict else hint), False


def _walk(cls: type, root: int, prefix: tuple[str, ...]) -> list[OptionField]:
    out: list[OptionField] = []
    for f in dataclasses.fields(cls):
        if isinstance(f.default_factory, type) and dataclasses.is_dataclass(f.default_factory):
            out += _walk(f.default_factory, root, prefix + (f.name,))
            continue
        if "help" not in f.metadata:
            continue
        tp, optional = _resolve(cls, f)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        name = f.metadata.get("flag", f.name)  # the option's name where the field's would mislead
        out.append(OptionField(name, root, prefix + (f.name,), tp, optional, default, f.metadata["help"]))
    return out


def option_fields(*classes: type) -> list[OptionField]:
    """The options of config dataclasses (nested configs flattened); names must not collide."""
    fields = [o for i, c in enumerate(classes) for o in _walk(c, i, ())]
    seen: dict[str, OptionField] = {}
    for o in fields:
        if o.name in seen:
            raise TypeError(f"option {o.flag} is defined twice ({'.'.join(seen[o.name].path)}, {'.'.join(o.path)})")
        seen[o.name] = o
    return fields


def parse_value(o: OptionField, value: Any) -> Any:
    """A command-line value converted to the field's type (``None`` stays for optional fields)."""
    if value is None and o.optional:
        return None
    if o.type is dict and isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{o.flag} must be JSON like '{{\"dim\": 32}}': {exc}") from None
        if not isinstance(value, dict):
            raise ValueError(f"{o.flag} must be a JSON object")
        return value
    return o.type(value) if o.type in (int, float, str, Path) else value


def _make(cls: type, values: dict[tuple[str, ...], Any], prefix: tuple[str, ...]) -> Any:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        path = prefix + (f.name,)
        if isinstance(f.default_factory, type) and dataclasses.is_dataclass(f.default_factory):
            if any(p[:len(path)] == path for p in values):
                kw[f.name] = _make(f.default_factory, values, path)
        elif path in values:
            kw[f.name] = values[path]
    return cls(**kw)


def build(classes: Sequence[type], values: dict[str, Any]) -> list[Any]:
    """Config objects of ``classes`` from flat option values (by field name; absent ones keep defaults)."""
    fields = {o.name: o for o in option_fields(*classes)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(unknown)}; valid: {', '.join(sorted(fields))}")
    per_root: list[dict[tuple[str, ...], Any]] = [{} for _ in classes]
    for name, v in values.items():
        o = fields[name]
        per_root[o.root][o.path] = parse_value(o, v)
    return [_make(c, per_root[i], ()) for i, c in enumerate(classes)]


def argument_parser(prog: str, description: str, *classes: type) -> argparse.ArgumentParser:
    """An argparse parser with one option per field (``--x/--no-x`` for bools)."""
    p = argparse.ArgumentParser(prog=prog, description=description,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for o in option_fields(*classes):
        if o.type is bool:
            p.add_argument(o.flag, dest=o.name, action=argparse.BooleanOptionalAction, default=o.default, help=o.help)
        else:
            default = json.dumps(o.default) if o.type is dict else o.default
            p.add_argument(o.flag, dest=o.name, type=str if o.type is dict else o.type, default=default, help=o.help)
    return p


def parse_args(prog: str, description: str, classes: Sequence[type], argv: list[str] | None = None) -> list[Any]:
    """Parse ``argv`` into config objects of ``classes`` (see :func:`argument_parser`)."""
    ns = argument_parser(prog, description, *classes).parse_args(argv)
    return build(classes, vars(ns))
