"""Planners behind one protocol (see ``planners.base``).

``planners.create("astar")`` makes a planner by name; ``planners.available()`` lists the names
whose modules and dependencies are present. The classical rows are ``astar`` (Nav2-style: persistent
costmap, A*, recovery behaviours; ``planners/astar.py``) and ``dijkstra`` (the simpler one: the last
frames' local grid and one Dijkstra field; ``planners/dijkstra.py``). Only ``planners.base`` (numpy) is imported here;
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

if "dijkstra" not in REGISTRY.entries:  # the simple classical row (registered here beside base.py's names)
    register("dijkstra", "planners.dijkstra:DijkstraPlanner")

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
