"""The options of ``logogeo navigate`` besides the closed-loop settings, each one field of :class:`NavigateOptions`.

The closed-loop settings' options (``--success``, ``--max-seconds``, ``--stuck-turn``, ``--allow-contacts``,
``--sensor``, ``--mount``) are fields of :class:`eval.nav_settings.NavSettings`; both are rendered to typer by
:func:`eval.dataclass_cli.dataclass_command`, so each default, help and constraint is stated once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from eval.batched import DEFAULT_BATCH
from eval.episodes import DEFAULT_FAMILIES, DEFAULT_SPLIT
from eval.nav_plan import DEFAULT_EPISODES
from logogeo.dataclass_fields import check_options, option

__all__ = ["NavigateOptions", "DEFAULT_PLANNERS", "DEFAULT_LOCALIZERS"]

DEFAULT_PLANNERS = ("astar", "diffusion", "logoplanner")
DEFAULT_LOCALIZERS = ("oracle", "open3d-rgbd", "implicit")


@dataclass(frozen=True)
class NavigateOptions:
    """Which planners, localizers and episodes a ``logogeo navigate`` run measures, how it runs, where it writes."""

    planners: tuple[str, ...] = option(DEFAULT_PLANNERS, "Comma-separated planner names (see `logogeo planners`; "
                                       "learned ones plug in by name; an end-to-end one runs once, without a "
                                       "localizer).", short="-p")
    localizers: tuple[str, ...] = option(DEFAULT_LOCALIZERS, "Comma-separated localizer names (see `logogeo "
                                         "localizers`; kiss-icp and pose-graph on request); 'drifted@S' is the "
                                         "oracle with S % per metre of random-walk drift.", short="-l")
    episodes: int | None = option(None, "Episodes per family and cell: the first N start/goal pairs of scenes 0, "
                                  "1, ... (--pairs per scene).", short="-n", min=1,
                                  show_default=str(DEFAULT_EPISODES))
    scenes: int | None = option(None, "Instead of --episodes: every pair of this many scenes per family.", min=1)
    pairs: int = option(2, "Start/goal pairs per scene.", min=1)
    families: tuple[str, ...] = option(DEFAULT_FAMILIES, "Scene families.")
    seed: int = option(0, "Run seed (scenes, mounts, start/goal pairs, noise).", min=0)
    # the split is checked by eval.episodes.check_split (its message lists the splits and what each is for)
    split: str = option(DEFAULT_SPLIT, "Scene split: test (fresh held-out scenes, the reported figures), dev (the "
                                       "former test scenes) or val (tuning, model selection).")
    manifest: Path | None = option(None, "Rerun exactly the episodes and settings of a run's manifest.json (its "
                                         "planners, localizers and --config unless given); an episode or settings "
                                         "option that differs from it is a usage error.")
    out: Path = option(Path("out/navigate"), "Output folder (resumable).", short="-o")
    engine: str = option("local", "local (in this process, or a process pool with --workers) or ray (one actor "
                                  "per worker, planners loaded once per actor).")
    workers: int | None = option(None, "Parallel workers (processes for local, actors for ray).", min=1,
                                 show_default="the CPUs this process may use")
    batch: int = option(DEFAULT_BATCH, "Episodes stepped in lockstep per worker (the learned planners plan them in "
                                       "one forward); 1: one episode at a time.", min=1)
    address: str | None = option(None, "Ray cluster address for --engine ray (default: a local instance).")
    drift_sweep: tuple[str, ...] = option((), "Comma-separated drift strengths in % per metre (e.g. 0,1,2,5,10): "
                                              "adds the 'drifted' localizer at each and plots SR against drift.")
    config: str | None = option(None, "JSON (or a JSON file) of per-name options, e.g. '{\"astar\": "
                                      "{\"replan_steps\": 1}, \"kiss-icp\": {\"voxel_size\": 0.05}}' (`logogeo "
                                      "planners` and `logogeo localizers` list the keys).")
    gif: bool = option(True, "Write episode.gif for the first episode run.")
    fresh: bool = option(False, "Discard the episodes already in --out.", switch=True)
    retry_failed: bool = option(False, "Rerun the episodes that failed (raised) in --out (by default a failure row "
                                       "is kept and counts as a failed episode).", switch=True)
    noise: bool = option(False, "Deprecated alias of --sensor kinect-v1.", switch=True, hidden=True)

    def __post_init__(self) -> None:
        check_options(self)
