"""Which episodes the navigation benchmark runs: held-out scenes, seeded mounts and start/goal pairs.

Scene ``i`` of family ``f`` is ``make_scene(f, scene_seed(seed + HELDOUT_SEED_OFFSET, i))``, a seed
range that training data (``logogeo.sim.generate`` with seeds below 2^20) never uses; pair ``j``
draws its camera mount (:func:`logogeo.sim.sample_mount`) and its start/goal
(:func:`logogeo.sim.sample_episode`, 4-10 m geodesic) from
``default_rng(SeedSequence([seed, family_index, i, j]))``.

A job is one planner with one localizer on one episode (:class:`NavJob`); the localizer label
``drifted@S`` is the oracle with a random-walk drift of ``S`` percent per metre
(:mod:`localizers.drifted`), and :data:`NO_LOCALIZER` labels the rows of end-to-end planners.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from logogeo.config import ConfigError

__all__ = [
    "HELDOUT_SEED_OFFSET",
    "DEFAULT_FAMILIES",
    "EPISODE_KEY",
    "NO_LOCALIZER",
    "EpisodeSpec",
    "NavJob",
    "parse_localizer",
    "family_index",
    "heldout_scene_seed",
    "episode_seed",
    "make_episode",
]

HELDOUT_SEED_OFFSET = 1 << 20
"""Scene seeds of the benchmark are ``scene_seed(seed + HELDOUT_SEED_OFFSET, i)``: held out from training."""

DEFAULT_FAMILIES = ("home", "commercial")

EPISODE_KEY = ("schema", "planner", "localizer", "family", "scene", "pair", "seed", "settings", "config", "weights")
"""The fields that identify an episode job in ``episodes/results.json`` (see :meth:`NavJob.fields`)."""

NO_LOCALIZER = "none"
"""The localizer label of an end-to-end planner's rows (``planners.uses_localizer(name)`` is False): such a
planner runs once per episode whatever ``--localizers`` and ``--drift-sweep`` say, since it never reads
the estimate; the drift-sweep plot draws it as a flat line."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Which episode: family, scene index, pair index and the run seed."""

    family: str
    scene: int
    pair: int
    seed: int = 0


@dataclass(frozen=True)
class NavJob:
    """One planner with one localizer on one episode."""

    planner: str
    localizer: str  # a registry name, or "drifted@S"
    episode: EpisodeSpec
    record: bool = False  # keep the frames for the GIF
    weights: str | None = None  # digests of the learned checkpoints in the loop ("diffusion:1a2b..."), else None
    config: str = "{}"  # the planner's and the localizer's options (canonical JSON)
    settings: str | None = None  # digest of the closed-loop settings (NavSettings) and the held-out offset

    def fields(self) -> dict[str, Any]:
        """The row fields that name the job: its key (:data:`EPISODE_KEY`) and nothing else."""
        from eval.results import RESULTS_SCHEMA

        e = self.episode
        return {"schema": RESULTS_SCHEMA, "planner": self.planner, "localizer": self.localizer, "family": e.family,
                "scene": e.scene, "pair": e.pair, "seed": e.seed, "settings": self.settings, "config": self.config,
                "weights": self.weights}

    @property
    def key(self) -> tuple[Any, ...]:
        """The episode-table key (:data:`EPISODE_KEY`): everything that changes the episode's figures (a
        retrained checkpoint, other options or settings make a new job, never a resume)."""
        f = self.fields()
        return tuple(f[k] for k in EPISODE_KEY)

    @property
    def stem(self) -> str:
        """File stem of the episode's plot and trajectory."""
        e = self.episode
        loc = self.localizer.replace("@", "_at_")
        return f"{self.planner}__{loc}__{e.family}_s{e.scene:03d}_p{e.pair:02d}"


def parse_localizer(label: str) -> tuple[str, dict[str, Any], float | None]:
    """``"kiss-icp"`` -> ``("kiss-icp", {}, None)``; ``"drifted@5"`` -> ``("drifted", {"strength_pct": 5.0}, 5.0)``.

    Raises :class:`~logogeo.config.ConfigError` (a ValueError) for a malformed label.
    """
    if "@" in label:
        name, _, s = label.partition("@")
        if name != "drifted":
            raise ConfigError(f"only the 'drifted' localizer takes a strength ('drifted@5'), got {label!r}")
        try:
            strength = float(s)
        except ValueError:
            raise ConfigError(f"bad drift strength in {label!r}: expected e.g. 'drifted@5' "
                              "(percent per metre)") from None
        return "drifted", {"strength_pct": strength}, strength
    if label == "drifted":
        return "drifted", {}, 1.0
    if label == NO_LOCALIZER:  # an end-to-end planner: the loop runs the oracle beside it, unread
        return "oracle", {}, None
    return label, {}, None


def family_index(family: str) -> int:
    """Index of a scene family in :data:`logogeo.sim.FAMILIES` (ConfigError for an unknown one)."""
    from logogeo.sim import FAMILIES

    if family not in FAMILIES:
        raise ConfigError(f"unknown scene family {family!r}; expected one of {FAMILIES}")
    return FAMILIES.index(family)


def heldout_scene_seed(seed: int, scene: int) -> int:
    """The scene seed of benchmark scene ``scene`` for run seed ``seed`` (held out from training seeds)."""
    from logogeo.sim import scene_seed

    return scene_seed(int(seed) + HELDOUT_SEED_OFFSET, int(scene))


def make_episode(spec: EpisodeSpec, scene: Any = None, world: Any = None) -> tuple[Any, Any, Any]:
    """The ``(scene, episode, mount)`` of a spec (deterministic in the spec).

    ``scene`` may be passed when already built; ``world`` (a :class:`logogeo.sim.World` of that scene)
    lets the start/goal draw reject expert paths that collide in MuJoCo.
    """
    from logogeo.sim import EpisodeError, make_scene, navigation_grid, sample_episode, sample_mount

    if scene is None:
        scene = make_scene(spec.family, heldout_scene_seed(spec.seed, spec.scene))
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), family_index(spec.family), int(spec.scene),
                                                        int(spec.pair)]))
    mount = sample_mount(rng)
    grid = navigation_grid(scene)
    for _ in range(10):
        ep = sample_episode(grid, rng)
        if world is None or not any(world.collides(p) for p in ep.poses[:: max(1, len(ep.poses) // 50)]):
            return scene, ep, mount
    raise EpisodeError(f"{spec}: every sampled expert path collides in MuJoCo")


def episode_seed(spec: EpisodeSpec) -> int:
    """The seed of an episode's sensor noise and of a seeded localizer (deterministic in the spec)."""
    return int(np.random.SeedSequence([int(spec.seed), family_index(spec.family), spec.scene, spec.pair, 7])
               .generate_state(1)[0] >> 1)
