"""A registry of classes by name, imported lazily: the one mechanism behind ``localizers.create``
and ``planners.create``.

Each entry maps a name to a ``"module:Class"`` path and the optional modules it needs; nothing is
imported until :meth:`Registry.resolve` (so ``available()`` and ``--help`` stay cheap). A
registered class takes ``(config=None, **overrides)`` and has a ``Config`` dataclass (its
constructor builds the config with :func:`logogeo.config.make_config`)::

    REGISTRY = Registry("localizer", {"oracle": ("localizers.oracle:OracleLocalizer", ())})
    loc = REGISTRY.create("oracle", estimate_mount=False)
    REGISTRY.config_class("oracle")   # -> OracleConfig

``localizers`` and ``planners`` expose the methods of their instance as module functions
(``localizers.create = REGISTRY.create``, ...).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import Any

__all__ = ["Registry"]


def _module_exists(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


class Registry:
    """Names -> ``("module:Class", (optional dependency modules,))`` for one ``kind`` of component.

    Args:
        kind: what is registered ("localizer", "planner"), for the error messages.
        entries: the initial entries; the dict is kept (and shared) as :attr:`entries`.
    """

    def __init__(self, kind: str, entries: dict[str, tuple[str, tuple[str, ...]]]) -> None:
        self.kind = kind
        self.entries = entries

    def register(self, name: str, target: str, requires: tuple[str, ...] = ()) -> None:
        """Register (or replace) a class by ``"module:Class"`` path, imported on first use."""
        if ":" not in target:
            raise ValueError(f"target must be 'module:Class', got {target!r}")
        self.entries[name] = (target, tuple(requires))

    def unregister(self, name: str) -> None:
        """Remove an entry (no error when ``name`` is not registered)."""
        self.entries.pop(name, None)

    def resolve(self, name: str) -> type:
        """The class registered as ``name``: KeyError for an unknown name, ImportError for a missing
        module or dependency (with the pip extra to install)."""
        if name not in self.entries:
            raise KeyError(f"unknown {self.kind} {name!r}; registered: {', '.join(sorted(self.entries))}")
        target, requires = self.entries[name]
        module, cls = target.split(":")
        if not _module_exists(module):
            raise ImportError(f"{self.kind} {name!r} is registered as {target!r} but module {module!r} does not "
                              f"exist (not built yet?); available: {', '.join(self.available())}")
        missing = [r for r in requires if not _module_exists(r)]
        if missing:
            raise ImportError(f"{self.kind} {name!r} needs {', '.join(missing)}: "
                              f"pip install 'logogeo[{missing[0].replace('_', '-')}]'")
        return getattr(importlib.import_module(module), cls)

    def create(self, name: str, config: Any = None, **overrides: Any) -> Any:
        """Make the component registered as ``name``: ``cls(config, **overrides)``.

        ``config`` may be the class's config dataclass or a dict; keyword ``overrides`` go on top.
        Unknown config keys raise :class:`~logogeo.config.ConfigError` listing the valid ones; an
        unknown name raises KeyError listing the registered ones; a missing module or optional
        dependency raises ImportError (see :meth:`resolve`).
        """
        return self.resolve(name)(config, **overrides)

    def config_class(self, name: str) -> type:
        """The config dataclass (``cls.Config``) of the class registered as ``name``."""
        cls = self.resolve(name)
        config = getattr(cls, "Config", None)
        if config is None:
            raise TypeError(f"{self.kind} {name!r} ({cls.__module__}.{cls.__qualname__}) has no Config dataclass")
        return config

    def weights_digest(self, name: str, config: dict[str, Any] | None = None) -> str | None:
        """Digest of the checkpoint that ``name`` loads with ``config`` (None: no learned weights)."""
        from logogeo.checkpoint import weights_digest

        return weights_digest(self.resolve(name), config)

    def registered(self) -> list[str]:
        """All registered names, whether or not their modules and dependencies exist."""
        return sorted(self.entries)

    def available(self) -> list[str]:
        """Registered names whose module and optional dependencies exist (checked without importing)."""
        return sorted(n for n, (target, req) in self.entries.items()
                      if _module_exists(target.split(":")[0]) and all(_module_exists(r) for r in req))
