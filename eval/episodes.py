"""Which episodes the navigation benchmark runs: held-out scenes, seeded mounts and start/goal pairs.

Three benchmark splits with disjoint scene seeds (:data:`SPLITS`; :func:`split_scene_seed`), split
version :data:`SPLIT_VERSION` (recorded in every manifest):

- ``test`` (the default, the figures the docs report from split version 2 on): scene ``i`` is
  ``scene_seed(seed + TEST_SEED_OFFSET, i) | TEST_SCENE_SEED_BIT``, scenes that no choice has seen;
  bit 32 keeps them apart by construction from every 31-bit :func:`logogeo.sim.scene_seed` and every
  val seed;
- ``dev``: the benchmark's former test scenes, ``make_scene(f, scene_seed(seed + DEV_SEED_OFFSET, i))``
  (:func:`heldout_scene_seed`), on which earlier choices were made (logoplanner's variants, the
  critic weight) and the figures up to split version 1 were reported; their episodes are unchanged;
- ``val`` (tuning and model selection): ``scene_seed(seed + VAL_SEED_OFFSET, i) | VAL_SCENE_SEED_BIT``.
  :func:`logogeo.sim.scene_seed` gives 31-bit seeds, so bit 31 set keeps every validation seed apart
  from every seed it can give: the dev scenes, the training scenes (``logogeo.sim.generate`` and the
  learned methods' data builders) and the evaluation sequences (a second hashed run seed alone would
  not: over run seeds 0-99 and scenes 0-999 four of its seeds fall among the dev seeds).

``train`` (:data:`TRAIN_SPLIT`, not a benchmark split), :class:`eval.gym_env.NavEnv`'s default, is the planners'
training namespace ``scene_seed(seed + planners.train_config.TRAIN_SEED, i)`` (seed 0: 70707, build_data's scenes).

Pair ``j`` draws its camera mount (:func:`logogeo.sim.sample_mount`) and its start/goal
(:func:`logogeo.sim.sample_episode`, 4-10 m geodesic) from
``default_rng(SeedSequence([seed, family_index, i, j]))`` on the dev split (``[..., j, 2]`` on val,
``[..., j, 4]`` on test).

A job is one planner with one localizer on one episode (:class:`NavJob`); the localizer label
``drifted@S`` is the oracle with a random-walk drift of ``S`` percent per metre
(:mod:`localizers.drifted`), and :data:`NO_LOCALIZER` labels the rows of end-to-end planners.

A manifest (:mod:`eval.manifest`) lists a run's episodes (scene seeds, starts, goals, mounts), its split
and closed-loop settings, so that the benchmark can be rerun exactly, inside the library (``logogeo
navigate --manifest``) or outside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from logogeo.config import ConfigError

__all__ = [
    "HELDOUT_SEED_OFFSET",
    "DEV_SEED_OFFSET",
    "TEST_SEED_OFFSET",
    "TEST_SCENE_SEED_BIT",
    "SPLIT_VERSION",
    "VAL_SEED_OFFSET",
    "VAL_SCENE_SEED_BIT",
    "SPLITS",
    "TRAIN_SPLIT",
    "ALL_SPLITS",
    "DEFAULT_SPLIT",
    "DEFAULT_FAMILIES",
    "EPISODE_KEY",
    "NO_LOCALIZER",
    "EpisodeSpec",
    "NavJob",
    "parse_localizer",
    "family_index",
    "heldout_scene_seed",
    "split_scene_seed",
    "check_split",
    "episode_seed",
    "make_episode",
]

DEV_SEED_OFFSET = 1 << 20
"""Scene seeds of the dev split (the test split up to split version 1) are ``scene_seed(seed + DEV_SEED_OFFSET, i)``."""

TEST_SEED_OFFSET = 5 << 20
"""Scene seeds of the test split are ``scene_seed(seed + TEST_SEED_OFFSET, i) | TEST_SCENE_SEED_BIT``."""

TEST_SCENE_SEED_BIT = 1 << 32
"""Set in every test scene seed and in no other split's (31-bit scene seeds; val sets bit 31 only)."""

HELDOUT_SEED_OFFSET = TEST_SEED_OFFSET
"""The test split's seed offset, as the settings stamp of ``logogeo navigate`` records it."""

SPLIT_VERSION = 2
"""Version of the split namespace, recorded in every manifest: 1 had val and test (today's dev); 2 renamed
that test split ``dev`` and drew a fresh ``test`` that no choice had seen."""

VAL_SEED_OFFSET = 2 << 20
"""Scene seeds of the val split are ``scene_seed(seed + VAL_SEED_OFFSET, i) | VAL_SCENE_SEED_BIT``."""

VAL_SCENE_SEED_BIT = 1 << 31
"""Set in every val scene seed and in no seed of :func:`logogeo.sim.scene_seed` (31 bits): disjoint by construction."""

SPLITS = ("val", "dev", "test")
"""``val``: tuning and model selection; ``dev``: the former test scenes; ``test``: the reported figures."""

TRAIN_SPLIT = "train"
ALL_SPLITS = (TRAIN_SPLIT, *SPLITS)
"""Every split an :class:`EpisodeSpec` may name; ``train`` is the env's, not the benchmark's (``--split``)."""

DEFAULT_SPLIT = "test"

_SPLIT_STREAM = {"dev": (), "val": (2,), TRAIN_SPLIT: (3,), "test": (4,)}
"""Extra entropy of a split's mount/pair and noise draws (none on dev: its episodes stay as they were)."""

DEFAULT_FAMILIES = ("home", "commercial")

EPISODE_KEY = ("schema", "planner", "localizer", "split", "family", "scene", "pair", "seed", "settings", "config",
               "weights")
"""The fields that identify an episode job in ``episodes/results.json`` (see :meth:`NavJob.fields`)."""

NO_LOCALIZER = "none"
"""The localizer label of an end-to-end planner's rows (``planners.uses_localizer(name)`` is False): such a
planner runs once per episode whatever ``--localizers`` and ``--drift-sweep`` say, since it never reads
the estimate; the drift-sweep plot draws it as a flat line."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Which episode: family, scene index, pair index, the run seed and the split (:data:`SPLITS`)."""

    family: str
    scene: int
    pair: int
    seed: int = 0
    split: str = DEFAULT_SPLIT

    def __post_init__(self) -> None:
        check_split(self.split, ALL_SPLITS)

    @property
    def label(self) -> str:
        """``"home s0 p1"`` (``"val home s0 p1"`` on the val split; the run seed when not 0)."""
        pre = "" if self.split == DEFAULT_SPLIT else f"{self.split} "
        return f"{pre}{self.family} s{self.scene} p{self.pair}" + (f" seed {self.seed}" if self.seed else "")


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
        return {"schema": RESULTS_SCHEMA, "planner": self.planner, "localizer": self.localizer, "split": e.split,
                "family": e.family,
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
        """File stem of the episode's plot and trajectory (``val_`` before the family on the val split)."""
        e = self.episode
        loc = self.localizer.replace("@", "_at_")
        pre = "" if e.split == DEFAULT_SPLIT else f"{e.split}_"
        return f"{self.planner}__{loc}__{pre}{e.family}_s{e.scene:03d}_p{e.pair:02d}"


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


def check_split(split: str, splits: Sequence[str] = SPLITS) -> str:
    """``split`` if it is one of ``splits`` (the benchmark's :data:`SPLITS`), else
    :class:`~logogeo.config.ConfigError`."""
    if split not in splits:
        raise ConfigError(f"unknown split {split!r}; expected one of {', '.join(splits)}")
    return split


def heldout_scene_seed(seed: int, scene: int) -> int:
    """The scene seed of dev-split scene ``scene`` for run seed ``seed`` (the test split of split version 1)."""
    from logogeo.sim import scene_seed

    return scene_seed(int(seed) + DEV_SEED_OFFSET, int(scene))


def split_scene_seed(split: str, seed: int, scene: int) -> int:
    """The scene seed of scene ``scene`` of ``split`` for run seed ``seed`` (test: :func:`heldout_scene_seed`;
    train: the planners' training scenes, see the module docstring)."""
    from logogeo.sim import scene_seed

    if check_split(split, ALL_SPLITS) == "dev":
        return heldout_scene_seed(seed, scene)
    if split == "test":
        return scene_seed(int(seed) + TEST_SEED_OFFSET, int(scene)) | TEST_SCENE_SEED_BIT
    if split == TRAIN_SPLIT:
        from planners.train_config import TRAIN_SEED

        return scene_seed(int(seed) + TRAIN_SEED, int(scene))
    return scene_seed(int(seed) + VAL_SEED_OFFSET, int(scene)) | VAL_SCENE_SEED_BIT


def make_episode(spec: EpisodeSpec, scene: Any = None, world: Any = None) -> tuple[Any, Any, Any]:
    """The ``(scene, episode, mount)`` of a spec (deterministic in the spec).

    ``scene`` may be passed when already built; ``world`` (a :class:`logogeo.sim.World` of that scene)
    lets the start/goal draw reject expert paths that collide in MuJoCo.
    """
    from logogeo.sim import EpisodeError, make_scene, navigation_grid, sample_episode, sample_mount

    if scene is None:
        scene = make_scene(spec.family, split_scene_seed(spec.split, spec.seed, spec.scene))
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), family_index(spec.family), int(spec.scene),
                                                        int(spec.pair), *_SPLIT_STREAM[spec.split]]))
    mount = sample_mount(rng)
    grid = navigation_grid(scene)
    for _ in range(10):
        ep = sample_episode(grid, rng)
        if world is None or not any(world.collides(p) for p in ep.poses[:: max(1, len(ep.poses) // 50)]):
            return scene, ep, mount
    raise EpisodeError(f"{spec}: every sampled expert path collides in MuJoCo")


def episode_seed(spec: EpisodeSpec) -> int:
    """The seed of an episode's sensor noise and of a seeded localizer (deterministic in the spec)."""
    return int(np.random.SeedSequence([int(spec.seed), family_index(spec.family), spec.scene, spec.pair, 7,
                                       *_SPLIT_STREAM[spec.split]]).generate_state(1)[0] >> 1)



# ----------------------------------------------------------------------------------- the manifest
