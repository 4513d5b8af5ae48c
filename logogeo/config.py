"""Typed configuration dataclasses: one builder with key and type checks for every registry.

Each localizer and planner has one config dataclass with documented defaults; the registries
(``localizers.create``, ``planners.create``) build it with :func:`make_config` from an instance,
a dict and/or keyword overrides. Unknown keys raise :class:`ConfigError` naming the valid ones;
values are checked against the field annotations (ints are accepted for floats, lists for
tuples); the dataclass's own ``validate()`` (when it has one) checks ranges.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar

import numpy as np

__all__ = ["ConfigError", "check_min", "check_type", "make_config"]

C = TypeVar("C")


class ConfigError(ValueError):
    """An unknown key or a wrongly typed or out-of-range value in a configuration."""


def check_min(cfg: Any, minimum: float, *names: str, strict: bool = False) -> None:
    """Raise :class:`ConfigError` for the first field of ``cfg`` in ``names`` below ``minimum`` (or NaN).

    For a ``validate()``: ``check_min(self, 1, "samples")`` needs ``samples >= 1``; ``strict=True``
    needs ``> minimum``. The message names the field, the bound and the value.
    """
    for name in names:
        value = getattr(cfg, name)
        if not (value > minimum if strict else value >= minimum):
            raise ConfigError(f"{name} must be {'>' if strict else '>='} {minimum}, got {value}")


def check_type(cls: type, name: str, value: Any, hint: Any) -> Any:
    """Check (and lightly coerce: int -> float, list -> tuple) one config value against its hint."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    where = f"{cls.__name__}.{name}"
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is type(None):
                continue
            try:
                return check_type(cls, name, value, a)
            except ConfigError:
                pass
        raise ConfigError(f"{where}: {value!r} does not match {hint}")
    if hint is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{where} must be a bool, got {value!r}")
        return bool(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{where} must be an int, got {value!r}")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be a str, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (tuple, list)):
            raise ConfigError(f"{where} must be a tuple, got {value!r}")
        inner = args[0] if args else Any
        return tuple(v if inner is Any else check_type(cls, name, v, inner) for v in value)
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where} must be a dict, got {value!r}")
        return dict(value)
    return value


def make_config(cls: type[C], config: Any = None, overrides: dict[str, Any] | None = None,
                *, owner: str | None = None) -> C:
    """Build a config of dataclass type ``cls`` from an instance, a dict and/or keyword overrides.

    Args:
        cls: the config dataclass.
        config: None, an instance of ``cls`` or a dict of fields.
        overrides: fields that replace those of ``config``.
        owner: the registry name, for error messages.
    """
    base: dict[str, Any]
    if config is None:
        base = {}
    elif isinstance(config, cls):
        base = dataclasses.asdict(config)  # type: ignore[call-overload]
    elif isinstance(config, dict):
        base = dict(config)
    else:
        raise ConfigError(f"config must be a {cls.__name__} or a dict, got {type(config).__name__}")
    base.update(overrides or {})
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(base) - set(names))
    what = f"{owner!r} ({cls.__name__})" if owner else cls.__name__
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {', '.join(map(repr, unknown))} for {what}; "
            f"valid keys: {', '.join(names)}"
        )
    hints = typing.get_type_hints(cls)
    cfg = cls(**{k: check_type(cls, k, v, hints.get(k, Any)) for k, v in base.items()})
    validate = getattr(cfg, "validate", None)
    if callable(validate):
        validate()
    return cfg
