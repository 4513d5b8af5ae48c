"""A navigation run resolved and checked before anything runs: its episodes and settings (from the options or a
manifest), the names and options it uses, and its jobs with their resume keys (:func:`eval.navigate.run_navigation`
calls these in order)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import localizers
import planners
from eval.engines import check_engine
from eval.episodes import (
    DEFAULT_FAMILIES,
    DEFAULT_SPLIT,
    HELDOUT_SEED_OFFSET,
    NO_LOCALIZER,
    EpisodeSpec,
    NavJob,
    check_split,
    family_index,
    parse_localizer,
)
from eval.manifest import NavManifest, check_against_manifest, manifest_settings, read_manifest
from eval.nav_settings import NavSettings
from eval.options import check_config_names, check_configs
from logogeo.atomic import atomic_write
from logogeo.config import ConfigError

__all__ = ["NavRun", "resolve_run", "check_run", "make_jobs", "check_settings", "SPLIT_NOTE", "MOUNT_NOTE",
           "DEFAULT_EPISODES"]

DEFAULT_EPISODES = 40
"""``logogeo navigate --episodes``: episodes per family and cell (20 test scenes x 2 pairs). At 40 a 95 %
Clopper-Pearson interval of an SR near 50 % is about +-16 points, of a paired difference of two methods
on the same episodes narrower (docs/results.md)."""


@dataclass(frozen=True)
class NavRun:
    """What a run measures: its episodes, settings, seed and split."""

    specs: list[EpisodeSpec]
    settings: NavSettings
    seed: int
    split: str

    def stamp(self, configs: dict[str, dict[str, Any]]) -> dict[str, Any]:
        """The run's ``settings.json``: what a resumed run into the same ``--out`` must share."""
        return {"seed": self.seed, "settings": self.settings.to_dict(), "configs": configs,
                "heldout_seed_offset": HELDOUT_SEED_OFFSET}


def resolve_run(planner_names: Sequence[str], *, families: Sequence[str] | None, episodes: int | None,
                scenes: int | None, pairs: int | None, seed: int | None, split: str | None,
                settings: NavSettings | None, manifest: NavManifest | str | Path | None,
                counts: dict[str, int]) -> tuple[NavManifest | None, NavRun]:
    """The run's manifest (None without one) and episodes: the manifest's, or the first ``episodes`` (scene,
    pair) per family (``scenes``: every pair of that many scenes); ConfigError for a conflict with the manifest,
    both ``episodes`` and ``scenes``, a count below 1 (``counts`` adds the engine's, by option name) or a bad
    split."""
    m = read_manifest(manifest) if isinstance(manifest, (str, Path)) else manifest
    if m is not None:
        if episodes is not None:
            raise ConfigError("the manifest fixes the episodes: --episodes cannot be given beside it")
        check_against_manifest(m, families=families, scenes=scenes, pairs=pairs, seed=seed, split=split,
                                settings=settings)
        settings, seed, split = manifest_settings(m), m.seed, m.split  # validated as the CLI options are
        families = list(dict.fromkeys(e.family for e in m.episodes))
    settings = settings if settings is not None else NavSettings()
    families = list(DEFAULT_FAMILIES if families is None else families)
    if scenes is not None and episodes is not None:
        raise ConfigError(f"--episodes {episodes} and --scenes {scenes}: give one (episodes per family and cell, "
                          "or every pair of that many scenes)")
    pairs = 2 if pairs is None else pairs
    if scenes is None:
        episodes = DEFAULT_EPISODES if episodes is None else episodes
        scenes = -(-int(episodes) // max(int(pairs), 1))  # the fewest scenes that hold them
    else:
        episodes = int(scenes) * int(pairs)
    seed, split = (0 if seed is None else seed), check_split(DEFAULT_SPLIT if split is None else split)
    if not planner_names or not families:
        raise ConfigError("need at least one planner and one scene family")
    for what, n in {"--episodes": episodes, "--scenes": scenes, "--pairs": pairs, **counts}.items():
        if int(n) < 1:
            raise ConfigError(f"{what} must be >= 1, got {n}")
    if int(seed) < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed}")
    specs = (list(m.episodes) if m is not None else
             [EpisodeSpec(fam, k // pairs, k % pairs, int(seed), split) for fam in families for k in range(episodes)])
    return m, NavRun(specs, settings, int(seed), split)


def check_run(run: NavRun, planner_names: Sequence[str], localizer_labels: Sequence[str],
              configs: dict[str, dict[str, Any]], engine: str) -> None:
    """ConfigError for an unknown or unavailable name, options of an unused name or an unknown key, a bad engine."""
    _check_names(planner_names, localizer_labels, sorted({s.family for s in run.specs}))
    check_engine(engine)
    loc_names = sorted({parse_localizer(lab)[0] for lab in localizer_labels})
    check_config_names(configs, [*planner_names, *loc_names])
    check_configs(planners, configs, planner_names)
    check_configs(localizers, configs, loc_names)


def make_jobs(run: NavRun, planner_names: Sequence[str], localizer_labels: Sequence[str],
              configs: dict[str, dict[str, Any]]) -> list[NavJob]:
    """Every job of the grid (an end-to-end planner once per episode, beside no localizer), keyed by everything
    that changes its figures: the learned checkpoints' digests (hashed once; ConfigError for a missing one), the
    options and the settings."""
    labels_of = {p: (list(localizer_labels) if planners.uses_localizer(p) else [NO_LOCALIZER]) for p in planner_names}
    weights: dict[tuple[str, str], str | None] = {}
    for p in planner_names:
        for loc in labels_of[p]:
            try:
                weights[p, loc] = _weights_of(p, loc, configs)
            except FileNotFoundError as exc:
                raise ConfigError(f"{p} / {loc}: {exc}: point the 'checkpoint' option at a trained model") from None
    settings_digest = _digest({"settings": run.settings.to_dict(), "heldout_seed_offset": HELDOUT_SEED_OFFSET})
    job_configs = {(p, loc): _job_config(p, loc, configs) for p in planner_names for loc in labels_of[p]}
    return [NavJob(p, loc, spec, weights=weights[p, loc], config=job_configs[p, loc], settings=settings_digest)
            for spec in run.specs for p in planner_names for loc in labels_of[p]]


def _weights_of(planner: str, localizer_label: str, configs: dict[str, dict[str, Any]]) -> str | None:
    """``"planner:digest|localizer:digest"`` over the learned checkpoints a job loads (None: none)."""

    parts = []
    d = planners.weights_digest(planner, configs.get(planner, {}))
    if d:
        parts.append(f"{planner}:{d}")
    if localizer_label != NO_LOCALIZER:
        name, _, _ = parse_localizer(localizer_label)
        d = localizers.weights_digest(name, configs.get(name, {}))
        if d:
            parts.append(f"{name}:{d}")
    return "|".join(parts) or None


def _digest(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _job_config(planner: str, localizer_label: str, configs: dict[str, dict[str, Any]]) -> str:
    """Every option of a job's planner and localizer, the class defaults filled in, as canonical JSON (part of
    the episode key: a changed default is a new job, never a stale resume)."""
    loc = parse_localizer(localizer_label)[0] if localizer_label != NO_LOCALIZER else None
    used = {planner: _resolved(planners, planner, configs.get(planner, {}))}
    if loc is not None:
        used[loc] = _resolved(localizers, loc, configs.get(loc, {}))
    return json.dumps(used, sort_keys=True, default=str)


def _resolved(registry: Any, name: str, given: dict[str, Any]) -> dict[str, Any]:
    """``name``'s config with ``given`` over its class defaults, as a plain dict (``given`` itself for a
    component without a config dataclass)."""
    from dataclasses import asdict

    from logogeo.config import make_config

    try:
        cls = registry.config_class(name)
    except (TypeError, KeyError):
        return dict(given)
    return asdict(make_config(cls, dict(given), None, owner=name))


def _check_names(planner_names: Sequence[str], localizer_labels: Sequence[str], families: Sequence[str]) -> None:
    """ConfigError for an unknown or unavailable planner, localizer or scene family."""

    bad_p = sorted(set(planner_names) - set(planners.available()))
    if bad_p:
        raise ConfigError(f"unknown or unavailable planner(s) {bad_p}; "
                          f"available: {', '.join(planners.available())}"
                          f" (registered: {', '.join(planners.registered())}; see `logogeo planners`)")
    for lab in localizer_labels:
        if lab == NO_LOCALIZER:
            raise ConfigError(f"{NO_LOCALIZER!r} is not a localizer: it labels the rows of end-to-end planners "
                              "(e.g. logoplanner), which run beside no localizer whatever --localizers says")
        name, _, _ = parse_localizer(lab)
        if name not in localizers.available():
            raise ConfigError(f"unknown or unavailable localizer {lab!r}; available: "
                              f"{', '.join(localizers.available())} (and drifted@S; see `logogeo localizers`)")
    for fam in families:
        family_index(fam)


MOUNT_NOTE = {"estimated": "no method is given the true mount: each row on the same information",
               "given": "localizers and planners are given the true mount; the mount columns say which used it"}
SPLIT_NOTE = {"test": "fresh held-out scenes, split version 2: the reported figures",
               "dev": "the former test scenes (split version 1), seen by earlier choices",
               "val": "validation scenes: for tuning only"}


def check_settings(out: Path, stamp: dict[str, Any], fresh: bool) -> None:
    """Refuse an ``out`` whose ``settings.json`` holds other settings (ConfigError naming them), unless ``fresh``
    (then its episode tables are discarded); write this run's."""

    path = out / "settings.json"
    if path.exists() and not fresh:
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path} is corrupt ({exc}); move it away, use another --out, or --fresh") from None
        if not isinstance(old, dict):
            raise ConfigError(f"{path} is corrupt (not a JSON object); move it away, use another --out, or --fresh")
        if old != stamp:
            diff = sorted(k for k in set(old) | set(stamp) if old.get(k) != stamp.get(k))
            raise ConfigError(
                f"{out} holds episodes run with other settings ({', '.join(diff)} differ); "
                "use another --out, or --fresh to discard them")
    if fresh:
        for p in (out / "episodes" / "results.json", out / "episodes" / "results.csv"):
            p.unlink(missing_ok=True)
    atomic_write(path, json.dumps(stamp, indent=1, sort_keys=True) + "\n")
