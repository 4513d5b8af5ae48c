"""Which episodes the navigation benchmark runs: held-out scenes, seeded mounts and start/goal pairs.

Two splits with disjoint scene seeds (:data:`SPLITS`; :func:`split_scene_seed`):

- ``test`` (the default, the figures the docs report): scene ``i`` of family ``f`` is
  ``make_scene(f, scene_seed(seed + HELDOUT_SEED_OFFSET, i))``, the benchmark's held-out scenes as
  they have always been (:func:`heldout_scene_seed`);
- ``val`` (tuning and model selection): ``scene_seed(seed + VAL_SEED_OFFSET, i) | VAL_SCENE_SEED_BIT``.
  :func:`logogeo.sim.scene_seed` gives 31-bit seeds, so bit 31 set keeps every validation seed apart
  from every seed it can give: the test scenes, the training scenes (``logogeo.sim.generate`` and the
  learned methods' data builders) and the evaluation sequences (a second hashed run seed alone would
  not: over run seeds 0-99 and scenes 0-999 four of its seeds fall among the test seeds).

``train`` (:data:`TRAIN_SPLIT`, not a benchmark split), :class:`eval.gym_env.NavEnv`'s default, is the planners'
training namespace ``scene_seed(seed + planners.train_config.TRAIN_SEED, i)`` (seed 0: 70707, build_data's scenes).

Pair ``j`` draws its camera mount (:func:`logogeo.sim.sample_mount`) and its start/goal
(:func:`logogeo.sim.sample_episode`, 4-10 m geodesic) from
``default_rng(SeedSequence([seed, family_index, i, j]))`` on the test split (``[..., j, 2]`` on val).

A job is one planner with one localizer on one episode (:class:`NavJob`); the localizer label
``drifted@S`` is the oracle with a random-walk drift of ``S`` percent per metre
(:mod:`localizers.drifted`), and :data:`NO_LOCALIZER` labels the rows of end-to-end planners.

A manifest (:func:`episode_record`, :func:`manifest_dict`, :func:`read_manifest`) lists a run's
episodes (scene seeds, starts, goals, mounts), its split and closed-loop settings, so that the
benchmark can be rerun exactly, inside the library (``logogeo navigate --manifest``) or outside it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from logogeo.config import ConfigError

if TYPE_CHECKING:
    from eval.closed_loop import NavSettings

__all__ = [
    "HELDOUT_SEED_OFFSET",
    "VAL_SEED_OFFSET",
    "VAL_SCENE_SEED_BIT",
    "SPLITS",
    "TRAIN_SPLIT",
    "ALL_SPLITS",
    "DEFAULT_SPLIT",
    "MANIFEST_FORMAT",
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
    "episode_record",
    "manifest_dict",
    "NavManifest",
    "check_against_manifest",
    "episode_records",
    "read_manifest",
    "check_records",
    "check_manifest",
    "manifest_settings",
    "DERIVED_FIELDS",
]

HELDOUT_SEED_OFFSET = 1 << 20
"""Scene seeds of the test split are ``scene_seed(seed + HELDOUT_SEED_OFFSET, i)``: held out from training."""

VAL_SEED_OFFSET = 2 << 20
"""Scene seeds of the val split are ``scene_seed(seed + VAL_SEED_OFFSET, i) | VAL_SCENE_SEED_BIT``."""

VAL_SCENE_SEED_BIT = 1 << 31
"""Set in every val scene seed and in no seed of :func:`logogeo.sim.scene_seed` (31 bits): disjoint by construction."""

SPLITS = ("val", "test")
"""``val``: tuning and model selection; ``test``: the reported figures (today's held-out scenes)."""

TRAIN_SPLIT = "train"
ALL_SPLITS = (TRAIN_SPLIT, *SPLITS)
"""Every split an :class:`EpisodeSpec` may name; ``train`` is the env's, not the benchmark's (``--split``)."""

DEFAULT_SPLIT = "test"

_SPLIT_STREAM = {"test": (), "val": (2,), TRAIN_SPLIT: (3,)}
"""Extra entropy of a split's mount/pair and noise draws (none on test: its episodes stay as they were)."""

MANIFEST_FORMAT = "logogeo-navigate-manifest"
"""The ``format`` field of ``manifest.json``."""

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
    """The scene seed of test-split scene ``scene`` for run seed ``seed`` (held out from training seeds)."""
    from logogeo.sim import scene_seed

    return scene_seed(int(seed) + HELDOUT_SEED_OFFSET, int(scene))


def split_scene_seed(split: str, seed: int, scene: int) -> int:
    """The scene seed of scene ``scene`` of ``split`` for run seed ``seed`` (test: :func:`heldout_scene_seed`;
    train: the planners' training scenes, see the module docstring)."""
    from logogeo.sim import scene_seed

    if check_split(split, ALL_SPLITS) == "test":
        return heldout_scene_seed(seed, scene)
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
def episode_record(spec: EpisodeSpec, scene: Any, ep: Any, mount: Any) -> dict[str, Any]:
    """One episode of the manifest: what it is (family, scene, pair, run seed, split) and what it gives
    (the scene seed for ``logogeo.sim.make_scene(family, scene_seed)``, the start chassis pose
    ``[x, y, theta]`` and the goal ``[x, y]`` in the world, the goal in the start chassis frame, the
    camera mount: height and pitch down in metres and radians, forward offset), from :func:`make_episode`."""
    goal = np.asarray(ep.goal, float).reshape(2)
    return {"family": spec.family, "scene": int(spec.scene), "pair": int(spec.pair), "seed": int(spec.seed),
            "split": spec.split, "scene_seed": int(scene.seed), "layout": scene.layout,
            "start": [float(v) for v in np.asarray(ep.start, float).reshape(3)],
            "goal": [float(v) for v in goal],
            "goal_start": [float(v) for v in np.asarray(ep.to_start_frame(goal), float).reshape(2)],
            "mount": {"height": float(mount.height), "pitch": float(mount.pitch),
                      "forward": float(getattr(mount, "forward", 0.0))},
            "geodesic_m": float(ep.geodesic)}


def manifest_dict(*, split: str, seed: int, settings: dict[str, Any], records: Sequence[dict[str, Any]],
                  planners: Sequence[str], localizers: Sequence[str], configs: dict[str, Any]) -> dict[str, Any]:
    """The content of ``manifest.json``: the schema version (:data:`eval.results.RESULTS_SCHEMA`), the
    split, the closed-loop settings (:class:`eval.closed_loop.NavSettings` as a dict), the sensor profile
    (its name and every knob's value, :class:`logogeo.sim.sensor.SensorProfile`), the episodes
    (:func:`episode_record`) and, for information, the methods of the run."""
    from eval.results import RESULTS_SCHEMA

    return {"format": MANIFEST_FORMAT, "schema": RESULTS_SCHEMA, "split": check_split(split), "seed": int(seed),
            "scene_seeds": {"test": f"scene_seed(seed + {HELDOUT_SEED_OFFSET}, scene)",
                            "val": f"scene_seed(seed + {VAL_SEED_OFFSET}, scene) | {VAL_SCENE_SEED_BIT}"},
            "units": "metres and radians; start [x, y, theta] and goal [x, y] in the world (ground plane), "
                     "goal_start in the start chassis frame (x forward, y left); mount pitch is down",
            "settings": settings, "sensor": _sensor_record(settings.get("sensor", "kinect-v1")),
            "planners": list(planners), "localizers": list(localizers), "configs": configs,
            "episodes": list(records)}


def _sensor_record(name: str) -> dict[str, Any]:
    """The sensor profile of a run, by name and knob by knob, so that it can be rebuilt outside the library."""
    import dataclasses

    from logogeo.sim.sensor import get_profile

    return {"name": name, "profile": _plain(dataclasses.asdict(get_profile(name)))}


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value.item() if hasattr(value, "item") else value


@dataclass(frozen=True)
class NavManifest:
    """A manifest read back (:func:`read_manifest`): the run's split, seed, settings and episodes."""

    path: Path
    split: str
    seed: int
    settings: dict[str, Any]
    episodes: tuple[EpisodeSpec, ...]
    records: tuple[dict[str, Any], ...]
    planners: tuple[str, ...]
    localizers: tuple[str, ...]
    configs: dict[str, Any]
    derived: dict[str, Any] = field(default_factory=dict)
    """The manifest's fields that this code derives rather than reads (:data:`DERIVED_FIELDS`: the sensor
    profile, the scene-seed formulas, the units), as written; :func:`check_manifest` compares them."""


DERIVED_FIELDS = ("sensor", "scene_seeds", "units")
"""The top-level fields of ``manifest.json`` that a rerun derives from its settings and this code (never reads):
a manifest whose value differs from the rerun's is a usage error (:func:`check_manifest`)."""


def read_manifest(path: str | Path) -> NavManifest:
    """Read ``manifest.json``; :class:`~logogeo.config.ConfigError` when it cannot be read, is not a
    navigate manifest, was written under another schema than this code's (naming both versions), or its
    settings are not valid closed-loop settings (:meth:`eval.closed_loop.NavSettings.validate`, the check
    of the command-line options, naming the field)."""
    from eval.results import RESULTS_SCHEMA

    path = Path(path)
    try:
        m = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read the manifest {path}: {exc}") from None
    if not isinstance(m, dict) or m.get("format") != MANIFEST_FORMAT:
        raise ConfigError(f"{path} is not a navigate manifest (no \"format\": \"{MANIFEST_FORMAT}\")")
    if m.get("schema") != RESULTS_SCHEMA:
        raise ConfigError(f"the manifest {path} has schema {m.get('schema')!r}, this code has schema "
                          f"{RESULTS_SCHEMA}: its episodes or metrics are defined differently; rerun it with "
                          "the logogeo version that wrote it")
    try:
        split = check_split(m["split"])
        records = tuple(dict(r) for r in m["episodes"])
        specs = tuple(EpisodeSpec(str(r["family"]), int(r["scene"]), int(r["pair"]), int(r["seed"]),
                                  str(r.get("split", split))) for r in records)
        for s in specs:
            family_index(s.family)
        if not specs:
            raise ConfigError("no episodes")
        if any(s.split != split for s in specs):
            raise ConfigError(f"episodes of another split than {split!r}")
        settings = m["settings"]
        manifest = NavManifest(path, split, int(m["seed"]), dict(settings), specs, records,
                               tuple(m.get("planners", ())), tuple(m.get("localizers", ())),
                               dict(m.get("configs", {})), {k: m[k] for k in DERIVED_FIELDS if k in m})
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"the manifest {path} is malformed ({type(exc).__name__}: {exc})") from None
    manifest_settings(manifest)  # ConfigError for settings the command-line options could not give
    return manifest


_WHY = ("the manifest was edited, or the scene, episode or sensor code changed since it was written; rerun it "
        "with the logogeo version that wrote it, or start a new run without --manifest")


def check_records(manifest: NavManifest, records: Sequence[dict[str, Any]]) -> None:
    """ConfigError when the episodes this code generates for the manifest's specs (``records``, in order)
    are not the manifest's, in any field the manifest records (:func:`episode_record`: scene seed, layout,
    start, goal, goal in the start frame, mount, geodesic length, ...; a field missing on either side counts
    as a difference): the manifest was edited, or the scene or episode generator changed since it was written.
    Floats compare within 1e-9 + 1e-9 * |value|; strings, ints and bools exactly. The message
    names the episode and the field."""
    for want, got in zip(manifest.records, records, strict=True):
        where = f"episode {got['family']} s{got['scene']} p{got['pair']}"
        diff = _difference(want, got)
        if diff is not None:
            raise ConfigError(f"the manifest {manifest.path}: {where}: {diff} ({_WHY})")


def check_manifest(manifest: NavManifest, records: list[dict[str, Any]], settings: dict[str, Any]
                   ) -> list[dict[str, Any]]:
    """``records`` (this code's episodes for the manifest's specs, :func:`episode_records`), or ConfigError when
    the manifest a rerun with them and ``settings`` (:meth:`NavSettings.to_dict`) writes (:func:`manifest_dict`)
    differs from the one it reruns in a field the rerun derives: every field of every episode record
    (:func:`check_records`) and the top-level :data:`DERIVED_FIELDS` (the sensor profile, knob by knob, the
    scene-seed formulas, the units). The message names the first such field (and the episode)."""
    written = json.loads(json.dumps(manifest_dict(split=manifest.split, seed=manifest.seed, settings=settings,
                                                  records=records, planners=(), localizers=(), configs={})))
    check_records(manifest, written["episodes"])
    for k in DERIVED_FIELDS:
        diff = _difference({k: manifest.derived[k]} if k in manifest.derived else {}, {k: written[k]})
        if diff is not None:
            note = (f"; its settings say sensor {written['sensor']['name']!r}" if k == "sensor" else "")
            raise ConfigError(f"the manifest {manifest.path}: {diff}{note} ({_WHY})")
    return records


def manifest_settings(manifest: NavManifest) -> NavSettings:
    """The manifest's closed-loop settings as a :class:`eval.closed_loop.NavSettings`, checked by its
    :meth:`~eval.closed_loop.NavSettings.validate` like the command-line options (ConfigError naming the
    manifest and the field)."""
    from eval.closed_loop import NavSettings

    try:
        return NavSettings.from_dict(manifest.settings)
    except ConfigError as exc:
        raise ConfigError(f"the manifest {manifest.path}: {exc}") from None


def _difference(want: Any, got: Any, name: str = "") -> str | None:
    """The first field where the manifest's ``want`` differs from this code's ``got`` (None: the same), as
    ``"field a in the manifest, b from this code"`` with the field's dotted path."""
    if isinstance(got, dict) and isinstance(want, dict):
        for k in [*got, *(k for k in want if k not in got)]:
            path = f"{name}.{k}" if name else str(k)
            if k not in want:
                return f"{path} missing in the manifest ({got[k]!r} from this code)"
            if k not in got:
                return f"{path} {want[k]!r} in the manifest, which this code does not record"
            diff = _difference(want[k], got[k], path)
            if diff is not None:
                return diff
        return None
    return None if _same(want, got) else f"{name} {want!r} in the manifest, {got!r} from this code"


def _same(a: Any, b: Any) -> bool:
    """``a`` (read from JSON) equals ``b`` (this code's): strings, bools, None and ints exactly, floats and
    lists of numbers within the tolerance of :func:`check_records`, dicts field by field."""
    if isinstance(b, dict) or isinstance(a, dict):
        return isinstance(a, dict) and isinstance(b, dict) and _difference(a, b) is None
    if b is None or isinstance(b, (str, bool)) or isinstance(a, (str, bool)) or a is None:
        return type(a) is type(b) and a == b
    if isinstance(b, (list, tuple)) and any(isinstance(v, (str, bool, dict, list, tuple)) or v is None for v in b):
        return isinstance(a, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(b, int):  # a seed or a count: exactly
        return isinstance(a, (int, float)) and a == b
    return _close(a, b)


def _close(a: Any, b: Any) -> bool:
    try:
        return bool(np.shape(a) == np.shape(b) and np.allclose(np.asarray(a, float), np.asarray(b, float),
                                                                 rtol=1e-9, atol=1e-9))
    except (TypeError, ValueError):
        return False


def check_against_manifest(m: NavManifest, **given: Any) -> None:
    """ConfigError naming each value given beside a manifest that differs from the manifest's (``families``,
    ``scenes``, ``pairs``, ``seed``, ``split``: None when not given; ``settings``: a NavSettings or None)."""
    have = {"families": list(dict.fromkeys(e.family for e in m.episodes)),
            "scenes": 1 + max(e.scene for e in m.episodes), "pairs": 1 + max(e.pair for e in m.episodes),
            "seed": m.seed, "split": m.split}
    same = lambda k, a, b: sorted(a) == sorted(b) if k == "families" else a == b  # noqa: E731
    bad = [f"--{k} {given[k]!r} (the manifest's: {v!r})" for k, v in have.items()
           if given[k] is not None and not same(k, given[k], v)]
    if given["settings"] is not None:
        mine, theirs = given["settings"].to_dict(), manifest_settings(m).to_dict()
        bad += [f"settings {k} {mine[k]!r} (the manifest's: {theirs[k]!r})" for k in mine if mine[k] != theirs[k]]
    if bad:
        raise ConfigError(f"the manifest {m.path} fixes the episodes and settings; these conflict with it: "
                          f"{'; '.join(bad)}")


def episode_records(specs: Sequence[EpisodeSpec], settings: Any) -> list[dict[str, Any]]:
    """The manifest's episodes, drawn as the loop draws them (the runner's world rejects colliding expert paths)."""
    from eval.closed_loop import EpisodeRunner

    runner = EpisodeRunner([], settings)
    records = []
    try:
        for spec in specs:
            scene, world = runner.world_for(spec)
            records.append(episode_record(spec, *make_episode(spec, scene, world)))
    finally:
        runner.close()
    return records
