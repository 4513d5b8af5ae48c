"""The navigate manifest: a run's episodes, split and settings, written and checked (``logogeo navigate
--manifest`` reruns exactly that benchmark).

:func:`manifest_dict` is what ``manifest.json`` holds, :func:`read_manifest` reads one back (schema,
split version and settings checked), and :func:`check_manifest` / :func:`check_records` compare every
recorded field with what this code generates, so that a manifest that disagrees with the code is a
usage error naming the episode and the field. The episodes themselves are :mod:`eval.episodes`'.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.episodes import (
    DEV_SEED_OFFSET,
    SPLIT_VERSION,
    TEST_SCENE_SEED_BIT,
    TEST_SEED_OFFSET,
    VAL_SCENE_SEED_BIT,
    VAL_SEED_OFFSET,
    EpisodeSpec,
    check_split,
    family_index,
    make_episode,
)
from logogeo.config import ConfigError
from logogeo.sim.sensor import DEFAULT_SENSOR

if TYPE_CHECKING:
    from eval.closed_loop import NavSettings

__all__ = ["MANIFEST_FORMAT", "NavManifest", "DERIVED_FIELDS", "episode_record", "episode_records", "manifest_dict",
           "read_manifest", "check_records", "check_manifest", "manifest_settings", "check_against_manifest"]

MANIFEST_FORMAT = "logogeo-navigate-manifest"
"""The ``format`` field of ``manifest.json``."""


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
            "split_version": SPLIT_VERSION,
            "scene_seeds": {"test": f"scene_seed(seed + {TEST_SEED_OFFSET}, scene) | {TEST_SCENE_SEED_BIT}",
                            "dev": f"scene_seed(seed + {DEV_SEED_OFFSET}, scene)",
                            "val": f"scene_seed(seed + {VAL_SEED_OFFSET}, scene) | {VAL_SCENE_SEED_BIT}"},
            "units": "metres and radians; start [x, y, theta] and goal [x, y] in the world (ground plane), "
                     "goal_start in the start chassis frame (x forward, y left); mount pitch is down",
            "settings": settings, "sensor": _sensor_record(settings.get("sensor", DEFAULT_SENSOR)),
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


DERIVED_FIELDS = ("sensor", "split_version", "scene_seeds", "units")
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
    if m.get("split_version", 1) != SPLIT_VERSION:
        raise ConfigError(f"the manifest {path} has split version {m.get('split_version', 1)!r}, this code has "
                          f"{SPLIT_VERSION}: its 'test' scenes are this code's 'dev' split; rerun it with the logogeo "
                          "version that wrote it, or start a new run with --split dev")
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
