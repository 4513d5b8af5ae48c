"""Planners behind one protocol (see ``planners.base``).

``planners.create("astar")`` makes a planner by name; ``planners.available()`` lists the names
whose modules and dependencies are present. Only ``planners.base`` (numpy) is imported here;
each planner's module is imported by :func:`create`. The module functions are the methods of
``planners.REGISTRY`` (a :class:`logogeo.registry.Registry`), plus :func:`uses_localizer`;
``docs/extending.md`` says how to add a planner.
"""

from planners.base import (
    REGISTRY,
    BasePlanner,
    ConfigError,
    Plan,
    Planner,
    PlannerConfig,
    PlanStatus,
    available,
    config_class,
    create,
    register,
    registered,
    uses_localizer,
    weights_digest,
)

__all__ = [
    "REGISTRY",
    "BasePlanner",
    "ConfigError",
    "Plan",
    "Planner",
    "PlannerConfig",
    "PlanStatus",
    "available",
    "config_class",
    "create",
    "register",
    "registered",
    "uses_localizer",
    "weights_digest",
]
