"""Command-line options read from config dataclasses: each option and its default live once, in a field.

A field is an option when its metadata has a ``help`` string (:func:`option` writes such a field); a
field whose default factory is itself a dataclass (a nested config) contributes its own option
fields under their leaf names.
:func:`option_fields` lists them, :func:`build` makes the config objects from flat values,
:func:`check_options` checks the constraints the metadata states (for a config's ``validate()``), and
:func:`argument_parser` / :func:`parse_args` are the tiny argparse front end of the ``python -m``
and ``torchrun`` entry points (the ``logogeo`` command builds typer commands from the same fields,
``eval/dataclass_cli.py``). Standard library only: importing it imports no torch.

Option names are the field names in kebab case (``val_scenes`` -> ``--val-scenes``); a bool field
``x`` is ``--x/--no-x``; a dict field is given as JSON text; a ``tuple[str, ...]`` field as
comma-separated text (``"a,b"``); a ``tuple[Path, ...]`` field by repeating the option.
The metadata keys (all optional but ``help``):

- ``flag``: the option's name where the field's would mislead (``"data"`` for ``data_dir``);
- ``short``: a short flag (``"-o"``);
- ``min``: the smallest value (``check_options`` says ``--x must be >= 1, got 0``);
- ``choices``: the values allowed, or a function that returns them (``check_options`` says
  ``--x must be one of a, b, got 'c'``);
- ``switch``: a bool given as one flag that flips the default (``--retry-failed``; a field ``plots``
  defaulting to True with ``flag="no_plots"`` is ``--no-plots``);
- ``off``: the name of a bool's off flag (``"textured"`` for ``--low-texture/--textured``);
- ``parse``: a function that turns the option's text into the value (JSON with files, say);
- ``show_default``: False, or a text to show instead of the default; ``hidden``: not in ``--help``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["OptionField", "option", "option_fields", "build", "check_options", "argument_parser", "parse_args",
           "parse_value"]


def option(default: Any = dataclasses.MISSING, help: str = "", *,  # noqa: A002 - the metadata key
           default_factory: Any = dataclasses.MISSING, **meta: Any) -> Any:
    """A dataclass field that is an option: ``option(1, "Workers.", min=1, short="-w")`` (see the keys above)."""
    return dataclasses.field(default=default, default_factory=default_factory, metadata={"help": help, **meta})


@dataclasses.dataclass(frozen=True)
class OptionField:
    """One command-line option: ``root`` is the index of its config class, ``path`` its attribute path;
    ``item`` is the element type of a tuple field, ``meta`` the field's metadata."""

    name: str
    root: int
    path: tuple[str, ...]
    type: type
    optional: bool
    default: Any
    help: str
    item: type | None = None
    meta: Mapping[str, Any] = dataclasses.field(default_factory=dict, compare=False, hash=False)

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def flags(self) -> list[str]:
        """The option's declarations: ``--x`` (a switch or a value), ``--x/--no-x`` (a bool), then the short flag."""
        decl = self.flag
        if self.type is bool and not self.meta.get("switch"):
            decl += "/--" + self.meta.get("off", "no-" + self.flag[2:]).replace("_", "-")
        return [decl, self.meta["short"]] if self.meta.get("short") else [decl]


def _resolve(cls: type, f: dataclasses.Field) -> tuple[type, bool, type | None]:
    hint: Any = f.type
    if isinstance(hint, str):  # read in the module of the class that declares the field (a subclass may not)
        owner = next(c for c in cls.__mro__ if f.name in vars(c).get("__annotations__", {}))
        hint = eval(hint, vars(sys.modules[owner.__module__]))  # noqa: S307 - a field annotation
    optional = False
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{cls.__name__}.{f.name}: only `X | None` unions can be options")
        hint, optional = inner[0], True
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (tuple, list):
        return tuple, optional, args[0] if args else str
    return (dict if origin is dict else hint), optional, None


def _walk(cls: type, root: int, prefix: tuple[str, ...]) -> list[OptionField]:
    out: list[OptionField] = []
    for f in dataclasses.fields(cls):
        if isinstance(f.default_factory, type) and dataclasses.is_dataclass(f.default_factory):
            out += _walk(f.default_factory, root, prefix + (f.name,))
            continue
        if "help" not in f.metadata:
            continue
        tp, optional, item = _resolve(cls, f)
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        name = f.metadata.get("flag", f.name)  # the option's name where the field's would mislead
        out.append(OptionField(name, root, prefix + (f.name,), tp, optional, default, f.metadata["help"], item,
                               dict(f.metadata)))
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
    if "parse" in o.meta and isinstance(value, str):
        return o.meta["parse"](value)
    if o.type is dict and isinstance(value, str):
        try:
            value = json.loads(value) if value.strip() else {}
        except json.JSONDecodeError as exc:
            raise ValueError(f"{o.flag} must be JSON like '{{\"dim\": 32}}': {exc}") from None
        if not isinstance(value, dict):
            raise ValueError(f"{o.flag} must be a JSON object")
        return value
    if o.type is tuple:
        if isinstance(value, str):
            value = [x.strip() for x in value.split(",") if x.strip()] if o.item is str else [value]
        return tuple(o.item(v) if o.item in (int, float, str, Path) else v for v in value)  # type: ignore[misc]
    return o.type(value) if o.type in (int, float, str, Path) else value


def check_options(cfg: Any) -> None:
    """ConfigError for the first option field of ``cfg`` (not of its nested configs) outside its ``min`` or
    ``choices`` (``None`` passes for an optional field): the message names the option and the value."""
    from logogeo.config import ConfigError

    for o in _walk(type(cfg), 0, ()):
        if len(o.path) > 1:
            continue
        value = getattr(cfg, o.path[0])
        if value is None and o.optional:
            continue
        if "min" in o.meta and not value >= o.meta["min"]:
            raise ConfigError(f"{o.flag} must be >= {o.meta['min']}, got {value}")
        choices = o.meta.get("choices")
        choices = choices() if callable(choices) else choices  # a function: the values, read when checked
        if choices is not None and value not in choices:
            raise ConfigError(f"{o.flag} must be one of {', '.join(map(str, choices))}, got {value!r}")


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


def _add_argument(p: argparse.ArgumentParser, o: OptionField) -> None:
    short = [o.meta["short"]] if o.meta.get("short") else []
    if o.type is bool and o.meta.get("switch"):
        p.add_argument(o.flag, *short, dest=o.name, action="store_const", const=not o.default, default=o.default,
                       help=o.help)
    elif o.type is bool and "off" not in o.meta:
        p.add_argument(o.flag, *short, dest=o.name, action=argparse.BooleanOptionalAction, default=o.default,
                       help=o.help)
    elif o.type is bool:
        on, off = o.flags[0].split("/")
        p.add_argument(on, *short, dest=o.name, action="store_true", default=o.default, help=o.help)
        p.add_argument(off, dest=o.name, action="store_false", help=f"the opposite of {on}")
    elif o.type is tuple and o.item is not str:
        p.add_argument(o.flag, *short, dest=o.name, action="append", type=o.item, help=o.help)
    elif "parse" in o.meta:
        p.add_argument(o.flag, *short, dest=o.name, type=str, default=None, help=o.help)  # None: the field's default
    else:
        default = json.dumps(o.default) if o.type is dict else ",".join(o.default) if o.type is tuple and o.default \
            else o.default
        tp = str if o.type in (dict, tuple) else o.type
        p.add_argument(o.flag, *short, dest=o.name, type=tp, default=default, help=o.help)


def argument_parser(prog: str, description: str, *classes: type) -> argparse.ArgumentParser:
    """An argparse parser with one option per field (``--x/--no-x`` for bools)."""
    p = argparse.ArgumentParser(prog=prog, description=description,
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for o in option_fields(*classes):
        _add_argument(p, o)
    return p


def parse_args(prog: str, description: str, classes: Sequence[type], argv: list[str] | None = None) -> list[Any]:
    """Parse ``argv`` into config objects of ``classes`` (see :func:`argument_parser`)."""
    values = vars(argument_parser(prog, description, *classes).parse_args(argv))
    optional = {o.name for o in option_fields(*classes) if o.optional}
    return build(classes, {k: v for k, v in values.items() if v is not None or k in optional})  # None: not given
