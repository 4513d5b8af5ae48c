"""The embedded world: procedural scenes, occupancy grids, expert paths, a MuJoCo robot with an RGB-D camera.

The project's default data source, on CPU and with no download (see ``docs/world.md``)::

    from logogeo.sim import make_scene, World, sample_episode, generate
    scene = make_scene("home", seed=0)                   # or "commercial"
    ep = sample_episode(scene, np.random.default_rng(0)) # start/goal 4-10 m apart, expert poses at 10 Hz
    world = World(scene, mount=CameraMount(0.6, 0.2))    # 160x120, vertical field of view FOV_Y_DEG
    world.reset(ep.start); rgb, depth = world.render(); hit = world.step(0.3, 0.1)
    generate("out/sequences", family="home", scenes=3, episodes=2, seed=0)  # TUM layout + sidecar

Names are resolved lazily: scenes, grids, planning and episodes need numpy and scipy only; MuJoCo is
imported by :mod:`logogeo.sim.world` when :class:`World` (or :func:`generate`) is first used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS: dict[str, str] = {
    "Scene": "logogeo.sim.scene",
    "SceneOptions": "logogeo.sim.scene",
    "Primitive": "logogeo.sim.scene",
    "make_scene": "logogeo.sim.scene",
    "FAMILIES": "logogeo.sim.scene",
    "LAYOUTS": "logogeo.sim.scene",
    "OccupancyGrid": "logogeo.sim.grid",
    "RobotSpec": "logogeo.sim.config",
    "Limits": "logogeo.sim.config",
    "NoiseSpec": "logogeo.sim.config",
    "WheelSpec": "logogeo.sim.config",
    "SensorProfile": "logogeo.sim.sensor",
    "get_profile": "logogeo.sim.sensor",
    "PROFILES": "logogeo.sim.sensor",
    "MountRange": "logogeo.sim.config",
    "sample_mount": "logogeo.sim.config",
    "PlannedPath": "logogeo.sim.planning",
    "TimedPath": "logogeo.sim.planning",
    "plan_path": "logogeo.sim.planning",
    "shortest_path": "logogeo.sim.planning",
    "shortcut": "logogeo.sim.planning",
    "smooth": "logogeo.sim.planning",
    "time_parameterize": "logogeo.sim.planning",
    "geodesic_from": "logogeo.sim.planning",
    "unicycle": "logogeo.sim.planning",
    "Episode": "logogeo.sim.episode",
    "EpisodeError": "logogeo.sim.episode",
    "navigation_grid": "logogeo.sim.episode",
    "sample_episode": "logogeo.sim.episode",
    "kinect_sigma": "logogeo.sim.noise",
    "noisy_odometry": "logogeo.sim.noise",
    "wheel_odometry": "logogeo.sim.noise",
    "World": "logogeo.sim.world",
    "compile_scene": "logogeo.sim.world",
    "generate": "logogeo.sim.dataset",
    "scene_seed": "logogeo.sim.dataset",
    "render_episode": "logogeo.sim.dataset",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.sim.config import Limits, MountRange, NoiseSpec, RobotSpec, WheelSpec, sample_mount
    from logogeo.sim.dataset import generate, render_episode, scene_seed
    from logogeo.sim.episode import Episode, EpisodeError, navigation_grid, sample_episode
    from logogeo.sim.grid import OccupancyGrid
    from logogeo.sim.noise import kinect_sigma, noisy_odometry, wheel_odometry
    from logogeo.sim.planning import (
        PlannedPath,
        TimedPath,
        geodesic_from,
        plan_path,
        shortcut,
        shortest_path,
        smooth,
        time_parameterize,
        unicycle,
    )
    from logogeo.sim.scene import FAMILIES, LAYOUTS, Primitive, Scene, SceneOptions, make_scene
    from logogeo.sim.sensor import PROFILES, SensorProfile, get_profile
    from logogeo.sim.world import World, compile_scene


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'logogeo.sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
