"""``logogeo navigate``: every planner × localizer on held-out scenes of both families, in the closed loop.

Splits (``--split``, :data:`eval.episodes.SPLITS`, split version 2): ``test`` (the default; fresh
scenes no choice has seen, the figures the docs report), ``dev`` (the former test scenes) and ``val``
(tuning and model selection), with disjoint scene seeds, all disjoint from the training scenes
(:mod:`eval.episodes`). Every run writes ``manifest.json`` (its split, settings and
episodes: scene seeds, starts, goals, mounts); ``--manifest FILE`` reruns exactly that benchmark.

:func:`run_navigation` runs a grid of planners × localizers × episodes in the embedded MuJoCo world
(:mod:`logogeo.sim`) and writes its tables; :func:`navigate_command` is the typer command. The parts
live beside it, one job each:

- :mod:`eval.episodes`: which episodes (held-out scene seeds, seeded mounts and start/goal pairs,
  4-10 m geodesic) and the job of one planner with one localizer on one episode;
- :mod:`eval.closed_loop`: the loop at 10 Hz (render, localize, plan, pure pursuit, step) and the
  episode row;
- :mod:`eval.nav_metrics`: the success, stuck and SPL rules, bootstrap intervals, the summary and
  its tables;
- :mod:`eval.plots`: the episode paths, the GIF and the drift sweep;
- :mod:`eval.engines`: where the jobs run (this process, a process pool, Ray) and the resume loop.

Termination (:mod:`eval.stop_rule`, :mod:`eval.nav_metrics`): ``--success stop`` (the default) runs an
episode until the robot **stops** (its planner's REACHED, or 10 steps of standstill): a **success** when it
stops within ``success_radius`` (1.0 m) of the goal with the goal in sight, else ``stopped``;
``--success oracle-stop`` (the old rule, for comparison) ends it as a success on entering that region.
Either way: **collision** (a failure) at the first refused move, unless ``--allow-contacts``; **stuck** when
the robot moved less than 0.1 m over 30 steps while turning less than ``stuck_turn`` (0.5 rad) net, or
over 120 steps whatever it turned; **timeout** after ``max_seconds`` (120 s). Every table names the rule.

Metrics per episode (``episodes/results.json``, written atomically row by row, keyed by planner,
localizer, family, scene, pair and checkpoint digests, so a rerun resumes) and per planner ×
localizer × family (``results.json`` / ``results.csv``):

- SR at 1 m and at 0.5 m (at the same stop; exact Clopper-Pearson 95 % intervals), SPL (Anderson et al.
  2018, with the any-angle shortest path into the success region), NE (final stop to goal), PE (end of the
  last plan to goal, beside that plan's horizon), goal error, pose error and its source:
  :mod:`eval.nav_metrics` defines each column; SPL, NE and PE get ``scipy.stats.bootstrap`` intervals;
  paired differences on the same episodes (each localizer against the oracle, logoplanner against
  diffusion) are the second table and ``paired.json``;
- collisions (contact events), ms per step (planning time; localizer and loop times beside it).

Outputs under ``--out``: ``table.md`` (Table I of the LoGoPlanner paper: planner rows, oracle ✓ /
estimated × localization, Home and Commercial SR and SPL, then every metric), ``results.json``,
``results.csv``, ``episodes/``, ``paths/`` (every episode's path over its map), ``episode.gif`` (one
episode: RGB, depth, map with the plan), and ``drift_sweep.png`` with ``--drift-sweep``.

The localizer name ``drifted@S`` is the oracle with a random-walk drift of ``S`` percent per metre
(:mod:`localizers.drifted`); ``--drift-sweep 0,1,2,5,10`` adds one per strength.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import typer

from eval.batched import DEFAULT_BATCH, run_episodes
from eval.closed_loop import EpisodeRunner, NavSettings
from eval.dataclass_cli import dataclass_command
from eval.engines import default_workers, pending
from eval.episodes import (
    DEFAULT_SPLIT,
    EPISODE_KEY,
    HELDOUT_SEED_OFFSET,
    NO_LOCALIZER,
    SPLITS,
    EpisodeSpec,
    NavJob,
    heldout_scene_seed,
    make_episode,
    parse_localizer,
    split_scene_seed,
)
from eval.manifest import (
    NavManifest,
    check_against_manifest,
    check_manifest,
    episode_records,
    manifest_dict,
    read_manifest,
)
from eval.nav_metrics import bootstrap_ci, paired_differences, report_tables, stuck, summarize, table_one
from eval.nav_plan import (
    DEFAULT_EPISODES,
    MOUNT_NOTE,
    SPLIT_NOTE,
    NavRun,
    check_run,
    check_settings,
    make_jobs,
    resolve_run,
)
from eval.navigate_options import NavigateOptions
from eval.options import (
    bad_parameter,
    load_name_configs,
    output_folder,
    report_failures,
    require_names,
)
from eval.results import FAILED, ResultsTable, failure_row, is_failed, lock_folder
from eval.stop_rule import settings_caption
from logogeo.atomic import atomic_write
from logogeo.sim.sensor import DEFAULT_SENSOR

__all__ = ["HELDOUT_SEED_OFFSET", "NO_LOCALIZER", "NavSettings", "NavJob", "EpisodeSpec", "EpisodeRunner",
           "make_episode", "heldout_scene_seed", "split_scene_seed", "SPLITS", "read_manifest", "parse_localizer",
           "summarize", "bootstrap_ci", "stuck", "run_navigation", "navigate_command", "table_one", "DEFAULT_EPISODES"]

SUMMARY_KEY = ("planner", "localizer", "family")


def run_navigation(
    planner_names: Sequence[str],
    localizer_labels: Sequence[str],
    out: Path,
    *,
    families: Sequence[str] | None = None,
    episodes: int | None = None,
    scenes: int | None = None,
    pairs: int | None = None,
    seed: int | None = None,
    split: str | None = None,
    settings: NavSettings | None = None,
    manifest: NavManifest | str | Path | None = None,
    configs: dict[str, dict[str, Any]] | None = None,
    engine: str = "local",
    workers: int = 1,
    address: str | None = None,
    gif: bool = True,
    fresh: bool = False,
    progress: bool = True,
    retry_failed: bool = False,
    batch: int = DEFAULT_BATCH,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Run planners × localizers × episodes (resuming from ``out/episodes``); returns ``(episodes, summary)`` rows.

    The summary (``out/results.json``, ``out/results.csv``, ``out/table.md``) covers the episodes of
    this grid; ``out/manifest.json`` lists them (:func:`eval.manifest.manifest_dict`). ``episodes`` per
    family and cell are the first ``episodes`` of (scene, pair) for scenes ``0, 1, ...`` and ``pairs`` pairs
    per scene; ``scenes`` instead takes every pair of that many scenes (give one or the other). Left at None,
    ``families``, ``episodes``, ``pairs``, ``seed``, ``split`` and ``settings`` are ``("home",
    "commercial")``, :data:`DEFAULT_EPISODES` (40), 2, 0, ``"test"`` and ``NavSettings()``, or, with ``manifest`` (a
    :class:`~eval.manifest.NavManifest` or its path), the manifest's episodes, seed, split and settings;
    a value given beside a manifest must equal the manifest's (ConfigError otherwise), its settings pass
    :meth:`NavSettings.validate`, and what this code generates must be the manifest's in every field it
    records (:func:`eval.manifest.check_manifest`: each episode's layout, start, ..., the sensor profile).
    A job that fails leaves a failure row
    (``status`` and ``outcome`` "failed", not a success, SPL 0) that counts against its method; a
    rerun retries it only with ``retry_failed``. ``batch``: episodes stepped in lockstep per worker
    (:class:`eval.batched.BatchedRunner`; 1: one at a time, :class:`~eval.closed_loop.EpisodeRunner`).
    Raises :class:`~logogeo.config.ConfigError`, before
    running anything, for empty or unknown names, options of an unused name or an unknown key, a
    non-positive count, a bad split, a bad engine, an ``out`` that cannot be written or holds episodes
    of other settings, a corrupt results file, a manifest that conflicts or does not match.
    """
    m, run = resolve_run(planner_names, families=families, episodes=episodes, scenes=scenes, pairs=pairs, seed=seed,
                         split=split, settings=settings, manifest=manifest, counts={"--workers": workers,
                                                                                     "--batch": batch})
    configs = dict(configs or {})
    check_run(run, planner_names, localizer_labels, configs, engine)
    # a manifest must record what this code generates, in every field: checked before anything is written
    records = (episode_records(run.specs, run.settings) if m is None else
               check_manifest(m, episode_records(run.specs, run.settings), run.settings.to_dict()))
    out = output_folder(Path(out), ("episodes", "trajectories", "paths"), (  # what a run writes, checked up front
        "settings.json", "manifest.json", "results.json", "results.csv", "paired.json", "table.md", "drift_sweep.png",
        "episodes/results.json", "episodes/results.csv", *(("episode.gif",) if gif else ())))
    lock = lock_folder(out)  # held to the end of the run: a second run into this --out stops here  # noqa: F841
    check_settings(out, json.loads(json.dumps(run.stamp(configs))), fresh)
    episodes_table = ResultsTable(out / "episodes", key=EPISODE_KEY)
    for r in episodes_table.rows:  # rows written before there were splits: the held-out scenes are the test split
        r.setdefault("split", DEFAULT_SPLIT)
    all_jobs = make_jobs(run, planner_names, localizer_labels, configs)
    atomic_write(out / "manifest.json", json.dumps(manifest_dict(
        split=run.split, seed=run.seed, settings=run.settings.to_dict(), records=records,
        planners=list(planner_names), localizers=list(localizer_labels), configs=configs), indent=1) + "\n")
    wanted = {j.key for j in all_jobs}
    jobs = pending(all_jobs, episodes_table.done(retry_failed), key=lambda j: j.key)
    if gif and jobs and not (out / "episode.gif").exists():
        jobs[0] = dataclasses.replace(jobs[0], record=True)
    _run_jobs(jobs, episodes_table, list(planner_names), run.settings, configs, out, batch=batch, engine=engine,
              workers=workers, address=address, progress=progress)
    rows = [r for r in episodes_table.rows if episodes_table.key_of(r) in wanted]
    return rows, write_reports(rows, run, out)


def _run_jobs(jobs: list[NavJob], table: ResultsTable, planner_names: list[str], settings: NavSettings,
              configs: dict[str, dict[str, Any]], out: Path, **engine: Any) -> None:
    """Run the pending jobs, each result (or failure row) into ``table`` as it lands, with a running success count."""
    seen = {"ok": 0, "n": 0}

    def on_result(job: NavJob, row: dict[str, Any]) -> str:
        table.add(row)
        seen["ok"] += int(row["success"])
        seen["n"] += 1
        return (f"{job.planner}/{job.localizer}/{job.episode.family} {row['outcome']} "
                f"(success {seen['ok']}/{seen['n']})")

    def on_failure(job: NavJob, exc: BaseException) -> None:
        table.add({**failure_row(job.fields(), exc), "outcome": FAILED, "success": False, "spl": 0.0,
                   "drift_pct": parse_localizer(job.localizer)[2]})
        seen["n"] += 1

    run_episodes(jobs, planner_names, settings, configs, out, on_result=on_result, on_failure=on_failure, **engine)


def write_reports(rows: list[dict[str, Any]], run: NavRun, out: Path) -> list[dict[str, Any]]:
    """The summary of ``rows`` (``out/results.json``, ``.csv``), the paired differences (``out/paired.json``), the
    drift sweep's plot and ``out/table.md``; returns the summary rows."""
    from eval.plots import plot_drift_sweep

    settings, split = run.settings, run.split
    summary = [{**r, "split": split} for r in summarize(rows)]
    table = ResultsTable(out, key=SUMMARY_KEY)
    table.rows = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
                  for r in summary]
    table.write()
    diffs = paired_differences(rows)  # the study's differences on the same episodes: out/paired.json
    atomic_write(out / "paired.json", json.dumps([{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                                   for k, v in d.items()} for d in diffs], indent=1) + "\n")
    sweep_png = plot_drift_sweep(summary, out / "drift_sweep.png")
    md = ["# Closed-loop navigation", "",
          f"{len(rows)} episodes; {split} split ({SPLIT_NOTE[split]}; episodes in `manifest.json`); seed {run.seed}; "
          f"{settings_caption(settings)}; mounts `{settings.mount}` ({MOUNT_NOTE[settings.mount]}); "
          f"timeout {settings.max_seconds:.0f} s, "
          f"collisions {'counted' if settings.allow_contacts else 'end the episode'}.",
          "", "Episodes nest: each family's are the first (scene, pair) of the split's scenes for the seed, so a run "
          "with fewer --episodes on the same split and seed holds a subset of these (not independent evidence; "
          "`eval.nav_stats.nesting_note` says how two runs share episodes).",
          "", *report_tables(summary, diffs, markdown=True)]
    if sweep_png is not None:
        md += [f"Drift sweep: `{sweep_png.name}`", ""]
    atomic_write(out / "table.md", "\n".join(md))
    return summary


def _navigate(opts: NavigateOptions, flags: NavSettings, given: set[str] | frozenset[str] = frozenset()) -> None:
    """Closed-loop navigation benchmark: SR, SPL, NE, PE, collisions, ms/step per planner × localizer × family.

    `logogeo planners` and `logogeo localizers` list the names, their options (for --config) and
    whether their dependencies are installed. Exit code 2 for bad input (options, --config, a corrupt
    results file), 1 when every episode failed (raised); a partial failure lists the failed ones last.
    """
    t0 = time.perf_counter()
    if opts.episodes is not None and opts.scenes is not None:
        raise typer.BadParameter("give --episodes or --scenes, not both", param_hint="--episodes")
    planner_names, localizer_names, config, m = opts.planners, opts.localizers, opts.config, None
    if opts.manifest is not None:
        if opts.episodes is not None:
            raise typer.BadParameter("the manifest fixes the episodes: leave --episodes out", param_hint="--episodes")
        with bad_parameter():
            m = read_manifest(opts.manifest)
        planner_names = planner_names if "planners" in given else tuple(m.planners) or planner_names
        localizer_names = localizer_names if "localizers" in given else tuple(m.localizers)
        config = config if "config" in given else json.dumps(m.configs)
    with bad_parameter():
        names = require_names(",".join(planner_names), "--planners", "planner")
        fams = require_names(",".join(opts.families), "--families", "scene family")
    locs = _localizer_labels(names, localizer_names, opts.drift_sweep)
    if opts.noise:
        typer.echo(f"warning: --noise is deprecated: it means --sensor {DEFAULT_SENSOR} (the default)", err=True)
        flags, given = dataclasses.replace(flags, sensor=DEFAULT_SENSOR), set(given) | {"sensor"}
    settings = _settings(m, flags, given, families=fams, scenes=opts.scenes, pairs=opts.pairs, seed=opts.seed,
                         split=opts.split)
    mine = {} if m else {"families": fams, "episodes": opts.episodes, "scenes": opts.scenes, "pairs": opts.pairs,
                         "seed": opts.seed, "split": opts.split}
    with bad_parameter():
        rows, summary = run_navigation(names, locs, opts.out, **mine, settings=settings, manifest=m,
                                       configs=load_name_configs(config), engine=opts.engine,
                                       workers=default_workers() if opts.workers is None else opts.workers,
                                       address=opts.address, gif=opts.gif, fresh=opts.fresh,
                                       retry_failed=opts.retry_failed, batch=opts.batch)
    _report(rows, summary, opts.out, m.split if m is not None else opts.split, time.perf_counter() - t0)


navigate_command = dataclass_command(_navigate, NavigateOptions, NavSettings, given=True)


def _localizer_labels(names: list[str], localizer_names: Sequence[str], drift_sweep: Sequence[str]) -> list[str]:
    """The localizer labels of ``--localizers`` and ``--drift-sweep`` (``drifted@S``), in order, without repeats;
    BadParameter for a bad strength or none where a planner reads a localizer."""
    import planners

    locs = [n.strip() for n in localizer_names if n.strip()]
    for s in drift_sweep:
        try:
            v = float(s)
        except ValueError:
            raise typer.BadParameter(f"--drift-sweep takes numbers (percent per metre), got {s!r}") from None
        if not (math.isfinite(v) and v >= 0):
            raise typer.BadParameter(f"--drift-sweep strengths must be finite and >= 0, got {s!r}")
        locs.append(f"drifted@{v:g}")
    if not locs and any(planners.uses_localizer(n) for n in names if n in planners.available()):
        raise typer.BadParameter("--localizers is empty: need one localizer for each planner that reads one, "
                                 "e.g. --localizers oracle")
    return list(dict.fromkeys(locs))


_FLAGS = ("allow_contacts", "sensor", "max_seconds", "stuck_turn", "mount", "success_rule")
"""The closed-loop settings that are ``logogeo navigate`` options (fields of NavSettings with a help)."""


def _settings(m: Any, flags: NavSettings, given: set[str] | frozenset[str], **episode_options: Any
              ) -> NavSettings | None:
    """The run's closed-loop settings: the options' (already checked by NavSettings.validate), or with a manifest:
    only what the command line names is compared with it (BadParameter on a difference; None: the manifest's)."""
    if m is None:
        return flags
    mine = {k: getattr(flags, k) for k in _FLAGS if k in given}
    opts = {k: v for k, v in episode_options.items() if k in given}
    with bad_parameter():
        settings = dataclasses.replace(NavSettings.from_dict(m.settings), **mine) if mine else None
        check_against_manifest(m, **{k: opts.get(k) for k in ("families", "scenes", "pairs", "seed", "split")},
                                settings=settings)
    return settings


def _report(rows: list[dict[str, Any]], summary: list[dict[str, Any]], out: Path, split: str, seconds: float) -> None:
    """Print the tables and where the files are; exit 1 when every episode failed (raised), and list the failed
    ones last."""
    label = lambda r: f"{r['planner']}/{r['localizer']}/{r['family']} s{r['scene']} p{r['pair']}"  # noqa: E731
    if rows and all(is_failed(r) for r in rows):
        report_failures(rows, label, "episodes")  # exits 1
    typer.echo("\n".join(report_tables(summary, paired_differences(rows))))
    typer.echo(f"\n{len(rows)} episodes ({split} split); results: {out / 'results.json'}, {out / 'table.md'}, "
               f"episodes: {out / 'episodes'}, manifest: {out / 'manifest.json'}, paths: {out / 'paths'} "
               f"({seconds:.0f} s)")
    report_failures(rows, label, "episodes")


if __name__ == "__main__":  # pragma: no cover
    typer.run(navigate_command)
