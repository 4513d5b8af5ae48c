"""The drift study: every localizer on every sequence, with evo-style metrics, tables and plots.

``logogeo drift`` (or ``python -m eval.drift``) runs a grid of localizers × sequences. With no
arguments it runs the embedded default: a fixed, seeded set of home, commercial and loop
sequences rendered by :mod:`logogeo.sim` (generated into a cache on first use), with every
classical localizer. ``--dataset`` points it at a TUM RGB-D, 7-Scenes or logogeo folder instead.

Per sequence and localizer it reports (``results.json`` / ``results.csv`` rows):

- ``ate_rmse_m``: ATE RMSE of the camera poses after SE3 Umeyama alignment (the figure TUM
  tables quote), of the localizer's final trajectory: for a smoother (the pose graph, whose loop
  closures revise earlier frames) that is its optimised trajectory; ``ate_online_m`` is the ATE
  of the poses as they were returned frame by frame;
- ``ate_planar_m``: ATE RMSE of the planar chassis poses (SE2 alignment), where a mount exists;
- ``rpe_trans_pct`` and ``rpe_rot_deg_per_m``: the RPE over 1 m segments of travelled path, in
  percent of the distance and degrees per metre (:func:`logogeo.metrics.drift`);
  ``rpe_planar_pct`` and ``rpe_planar_deg_per_m``: the same of the planar chassis trajectories (each
  through its own mount), where a mount exists; ``mount_est``: the mount the localizer used, height
  (m) and pitch (deg);
- ``final_drift_m`` / ``final_drift_pct``: the end-point error with the first poses coinciding;
- ``ms_per_frame`` (mean update time), ``realtime_factor`` (frame period / update time),
  ``lost_frames`` (frames whose estimate is not ``ok``: LOST, or any low-confidence status);
- ``warning``: set where a localizer trained for one platform (the implicit one: a ground robot)
  runs on a sequence of another (``seq.meta["platform"]``, e.g. hand-held 7-Scenes);
- ``mount``: the mount the localizer used, ``"given"`` (the sequence's true one), ``"estimated"``
  (from the first frame's floor, or a learned model's own) or ``"none"``; ``--mount estimated``
  (``mount_mode``) hands no localizer the true mount.

Each localizer's options are its class defaults, then the defaults of the sequence's platform
(``Config.platform_defaults``: on hand-held data the classical odometries drop the floor prior and
open3d-rgbd tracks frame to frame), then ``--config``; the run prints one line per localizer
saying which platform defaults it applied, and the effective options are the row's ``config``.

Every localizer receives the frames without ground truth (:func:`localizers.base.feed`); only the
oracle and ``drifted`` are told the true pose. Wheel odometry comes on the frames.

Rows are written atomically as each job finishes; a rerun with the same ``--out`` resumes. A row's
key (:data:`RESUME_KEY`) holds everything that changes its figures: the results schema
(:data:`eval.results.RESULTS_SCHEMA`), the sequence's resolved path and a digest of its frame list,
camera, mount, sidecar and ground truth (:func:`sequence_digest`), ``--max-frames``,
``--bad-frames``, ``--mount``, the localizer, its options and its weights' digest; rows of an older key scheme
are rerun. A job that raises, or whose localizer was lost on more than half of the frames, leaves a
failure row (``status`` "failed", the error, no metrics) that counts against the localizer in the
summary; a rerun retries it only with ``--retry-failed``.
Estimated trajectories are written in TUM format (readable by evo) under ``trajectories/``, and
plots under ``plots/``: top-down trajectories (over the occupancy map for embedded sequences)
and the position error along the travelled distance.
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import typer

from eval.dataclass_cli import dataclass_command
from eval.drift_config import DEFAULT_LOCALIZERS, HAND_HELD_LOCALIZERS, DriftConfig
from eval.drift_job import (
    BAD_FRAMES,
    RESUME_KEY,
    DriftJob,
    effective_config,
    open_sequence,
    platform_line,
    platform_warning,
    run_job,
    sequence_digest,
)
from eval.engines import pending, run_jobs
from eval.options import NamedConfig, check_config_names, check_configs, output_folder, report_failures
from eval.results import FAILED, ResultsTable, failure_row, is_failed, markdown_table
from logogeo.config import ConfigError
from logogeo.sim.sensor import DEFAULT_SENSOR

__all__ = ["DriftJob", "DriftConfig", "run_job", "run_study", "study", "default_sequences", "drift_command", "COLUMNS",
           "RESUME_KEY", "BAD_FRAMES", "sequence_digest", "default_localizers", "check_odometry", "DEFAULT_LOCALIZERS",
           "HAND_HELD_LOCALIZERS"]

COLUMNS: list[tuple[str, str, str]] = [
    ("sequence", "sequence", ""),
    ("localizer", "localizer", ""),
    ("mount", "mount", ""),  # what the localizer used: given, estimated (from the floor) or none
    ("frames", "frames", "d"),
    ("ate_rmse_m", "ATE (m)", ".4f"),
    ("ate_planar_m", "ATE planar (m)", ".4f"),
    ("rpe_trans_pct", "drift (%)", ".2f"),
    ("rpe_rot_deg_per_m", "drift (deg/m)", ".3f"),
    ("final_drift_m", "final (m)", ".3f"),
    ("ate_online_m", "ATE online (m)", ".4f"),
    ("ms_per_frame", "ms/frame", ".1f"),
    ("realtime_factor", "× real time", ".1f"),
    ("lost_frames", "lost", "d"),
    ("status", "status", ""),
    ("warning", "warning", ""),  # eval.drift_job.platform_warning: a localizer off the platform it was trained for
]
_METRICS = [c[0] for c in COLUMNS[4:-2]]  # averaged in the summary's mean rows


def default_localizers(seqs: Sequence[Any]) -> tuple[list[str], list[str]]:
    """The localizers of a run without ``--localizers`` on these sequences, and one line per choice
    saying why: the hand-held set where every sequence is hand-held, the ground-robot set otherwise,
    less any localizer that needs wheel odometry where a sequence has none."""
    platforms = {s.meta.get("platform") for s in seqs}
    hand_held = bool(seqs) and platforms == {"hand-held"}
    names = list(HAND_HELD_LOCALIZERS if hand_held else DEFAULT_LOCALIZERS)
    reason = ("every sequence is hand-held: frame-to-model tracking (open3d-model) joins" if hand_held
              else "the sequences are not all hand-held")
    why = [f"localizers: the {'hand-held' if hand_held else 'ground-robot'} default set ({reason}; -l chooses others)"]
    for n in list(names):
        missing = _without_odometry(n, seqs)
        if missing is not None:
            names.remove(n)
            why.append(f"localizers: {n} left out: it integrates wheel odometry, and {_seq_label(missing)} has none")
    return names, why


def _seq_label(seq: Any) -> str:
    return Path(seq.path).name if getattr(seq, "path", None) is not None else "a sequence"


def _without_odometry(localizer: str, seqs: Sequence[Any]) -> Any:
    """The first sequence without wheel odometry when ``localizer`` integrates it, else None."""
    import localizers

    if not getattr(localizers.REGISTRY.resolve(localizer), "needs_odometry", False):
        return None
    return next((s for s in seqs if s.odometry(0) is None), None)


def check_odometry(localizer_names: Sequence[str], seqs: Sequence[Any]) -> None:
    """ConfigError where a named localizer integrates wheel odometry and a sequence has none (a setup
    error: every frame would be LOST and read as tracking loss)."""
    for n in localizer_names:
        s = _without_odometry(n, seqs)
        if s is not None:
            platform = s.meta.get("platform") or "unknown platform"
            raise ConfigError(f"{n} integrates wheel odometry, and {_seq_label(s)} ({platform}) has none: "
                              f"leave {n} out of --localizers")


#: The embedded default: (group, family, scenes, loop). Seeds are fixed, so every machine renders
#: the same frames; the loop episodes revisit their start for the pose graph's loop closures.
DEFAULT_SET: tuple[tuple[str, str, int, bool], ...] = (
    ("home", "home", 2, False),
    ("commercial", "commercial", 2, False),
    ("home-loop", "home", 1, True),
    ("commercial-loop", "commercial", 1, True),
)


DEFAULT_SEED = 7


def default_sequences(cache: Path | None = None, progress: bool = True, sensor: Any = DEFAULT_SENSOR) -> list[Path]:
    """The embedded default sequences (:data:`DEFAULT_SET`), generated into ``cache`` on first use.

    ``cache`` defaults to ``$LOGOGEO_CACHE`` or ``~/.cache/logogeo``. Each sequence is written
    atomically, so an interrupted generation is completed by the next call. ``sensor`` (a
    :class:`logogeo.sim.sensor.SensorProfile` or its name) keys the cache folder, so the profiles'
    sets coexist; the sidecar records the profile, so it is in each sequence's digest.
    """
    from logogeo.sim import generate
    from logogeo.sim.dataset import GENERATOR_VERSION
    from logogeo.sim.sensor import get_profile, profile_label

    profile = get_profile(sensor)
    if cache is None:
        cache = Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo"))
    root = Path(cache) / f"drift-default-v{GENERATOR_VERSION}" / profile_label(profile)
    paths: list[Path] = []
    for k, (group, family, scenes, loop) in enumerate(DEFAULT_SET):
        folder = root / group
        expected = [folder / f"{family}_s{i:03d}_e00" for i in range(scenes)]
        if not all((p / "logogeo.json").exists() for p in expected):
            generate(folder, family=family, scenes=scenes, episodes=1, seed=DEFAULT_SEED + k,
                     loop=loop, overwrite=True, progress=progress, sensor=profile)
        paths.extend(expected)
    return paths


def run_study(sequences: Sequence[Path], localizer_names: Sequence[str] | None, out: Path,
              **options: Any) -> list[dict[str, Any]]:
    """Run localizers × sequences, resuming from ``out/results.json``; returns the rows of these jobs.

    ``localizer_names`` None is the default set for the sequences (:func:`default_localizers`);
    ``options`` are the other fields of :class:`~eval.drift_config.DriftConfig` (``max_frames=30``,
    ``configs={...}``, ``plots=False``, ...). What can be checked before running is, and raises
    :class:`~logogeo.config.ConfigError`: no sequence, an option out of range (``DriftConfig.validate``),
    options of an unused localizer or an unknown key, a missing checkpoint, a sequence that cannot be
    opened or is shorter than ``start_frame``, a corrupt ``results.json``. A job that fails while running
    leaves a failure row (``status`` "failed", see :func:`eval.results.failure_row`), rerun only with
    ``retry_failed``.
    """
    if not sequences:
        raise ConfigError("no sequence to run on")
    names = None if localizer_names is None else tuple(localizer_names)
    return study(DriftConfig(dataset=tuple(Path(p) for p in sequences), localizers=names, out=Path(out), **options))


def study(cfg: DriftConfig) -> list[dict[str, Any]]:
    """The study of ``cfg`` (its ``dataset``, or the embedded default where it is empty): checks, the jobs, the
    plots; returns the rows of these jobs (see :func:`run_study`)."""
    import localizers

    paths = [Path(p).resolve() for p in cfg.dataset or default_sequences(cfg.cache, cfg.progress, cfg.sensor)]
    names = _unique_names(paths)
    seqs, digests = _open_sequences(paths, names, cfg)
    localizer_names = list(cfg.localizers) if cfg.localizers is not None else _default_set(seqs)
    check_config_names(cfg.configs, localizer_names)
    named = check_configs(localizers, cfg.configs, localizer_names)  # each --config entry's checked config object
    weights = {loc: _weights_digest(loc, named.get(loc)) for loc in localizer_names}
    check_odometry(localizer_names, seqs)
    out = output_folder(cfg.out, *_output_entries(names, cfg.plots))  # a file named plots/ etc.: before any job
    table = ResultsTable(out, key=RESUME_KEY)
    jobs = _jobs(cfg, zip(paths, names, seqs, digests, strict=True), localizer_names, named, weights)
    _run(cfg, jobs, table, out)
    wanted = {j.key for j in jobs}
    rows = [r for r in table.rows if table.key_of(r) in wanted]  # not older runs with other options or weights
    if cfg.plots:
        from eval.plots import plot_drift_study

        plot_drift_study([r for r in rows if not is_failed(r)], out)
    return rows


def _open_sequences(paths: Sequence[Path], names: Sequence[str], cfg: DriftConfig) -> tuple[list[Any], list[str]]:
    """The sequences and their digests (opening reads the lists and the ground truth only, no images);
    ConfigError for one that cannot be read or has no frame ``cfg.start_frame``."""
    seqs, digests = [], []
    for p, n in zip(paths, names, strict=True):
        try:
            seqs.append(open_sequence(p, cfg.bad_frames))
            digests.append(sequence_digest(seqs[-1]))
        except ConfigError:
            raise
        except (ValueError, OSError) as exc:
            raise ConfigError(f"cannot read the sequence {p}: {exc}") from None
        if cfg.start_frame >= len(seqs[-1]):
            raise ConfigError(f"{n}: --start-frame {cfg.start_frame} is past its last frame ({len(seqs[-1])} frames)")
    return seqs, digests


def _default_set(seqs: Sequence[Any]) -> list[str]:
    """:func:`default_localizers`, saying why (one line per choice)."""
    names, why = default_localizers(seqs)
    for line in why:
        typer.echo(line)
    return names


def _weights_digest(localizer: str, named: NamedConfig | None) -> str | None:
    """The digest of the weights ``localizer`` loads with its ``--config`` (ConfigError: a missing checkpoint)."""
    import dataclasses

    import localizers

    try:
        return localizers.weights_digest(localizer, dataclasses.asdict(named.config) if named else {})
    except FileNotFoundError as exc:
        raise ConfigError(f"{localizer}: {exc}: point its 'checkpoint' option at a trained model") from None


def _jobs(cfg: DriftConfig, sequences: Iterable[tuple[Path, str, Any, str]], localizer_names: Sequence[str],
          named: dict[str, NamedConfig], weights: dict[str, str | None]) -> list[DriftJob]:
    """One job per sequence (path, name, sequence, digest) and localizer, with its effective options (class <
    platform < --config); prints once per localizer and platform which platform defaults it applied, and
    each platform warning."""
    jobs, said = [], set()
    for p, n, seq, digest in sequences:
        platform = seq.meta.get("platform")
        for loc in localizer_names:
            given = named[loc].given if loc in named else {}
            options, applied = effective_config(loc, platform, given)
            warning = platform_warning(loc, platform, seq.mount if cfg.mount == "given" else None)
            if (loc, platform) not in said:
                said.add((loc, platform))
                typer.echo(platform_line(loc, platform, n, applied, given))
            if warning and (loc, n, "w") not in said:
                said.add((loc, n, "w"))
                typer.echo(f"warning: {loc} on {n}: {warning}", err=True)
            jobs.append(DriftJob(str(p), n, loc, cfg.max_frames, tuple(sorted(options.items())), weights[loc],
                                 digest, cfg.bad_frames, cfg.mount, int(cfg.start_frame), warning))
    return jobs


def _run(cfg: DriftConfig, jobs: Sequence[DriftJob], table: ResultsTable, out: Path) -> None:
    """Run the jobs ``table`` has no row of (or only a failure row, with ``retry_failed``), adding their rows."""

    def on_result(job: DriftJob, row: dict[str, Any]) -> str:
        table.add(row)
        return f"{job.name} {job.localizer} ATE {row['ate_rmse_m']:.3f} m"

    def on_failure(job: DriftJob, exc: BaseException) -> None:
        table.add({**failure_row(job.fields(), exc), "warning": job.warning})

    run_jobs(functools.partial(run_job, out=str(out)), pending(jobs, table.done(cfg.retry_failed), key=_key),
             engine=cfg.engine, workers=cfg.workers, address=cfg.address, on_result=on_result,
             on_failure=on_failure, report=False, label=lambda j: f"{j.name} × {j.localizer}", desc="drift",
             unit="run", progress=cfg.progress)


def _key(job: DriftJob) -> tuple[Any, ...]:
    """The resume key (:data:`RESUME_KEY`) of a job."""
    return job.key


def _output_entries(names: Sequence[str], plots: bool) -> tuple[list[str], list[str]]:
    """The folders and files a study writes in ``--out`` (for :func:`eval.options.output_folder`'s check):
    ``trajectories/<sequence>/``, ``plots/<sequence>.png`` (with plots), ``results.json``, ``results.csv``."""
    folders = ["trajectories", *(f"trajectories/{n}" for n in names)]
    files = ["results.json", "results.csv"]
    if plots:
        folders.append("plots")
        files.extend(f"plots/{n}.png" for n in names)
    return folders, files


def _unique_names(paths: Sequence[Path]) -> list[str]:
    names: list[str] = []
    for p in paths:
        resolved = Path(p).resolve()
        base = resolved.name
        if resolved.parent.name.endswith("-loop"):
            base = f"{base}-loop"
        name, k = base, 2
        while name in names:
            name, k = f"{base}-{k}", k + 1
        names.append(name)
    return names


def summarize(rows: list[dict[str, Any]]) -> str:
    """The terminal report: every row (failure rows with their status), then the mean per localizer.

    A failed run counts against its localizer: its mean row says how many failed and gives no mean
    metric (a mean over the runs that succeeded would flatter a localizer that fails on the hard ones).
    """
    rows = sorted(rows, key=lambda r: (r["sequence"], r["localizer"]))
    text = markdown_table(rows, COLUMNS)
    by_loc: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_loc.setdefault(r["localizer"], []).append(r)
    means = []
    for loc, rs in by_loc.items():
        failed = sum(is_failed(r) for r in rs)
        mounts = {r.get("mount") for r in rs if r.get("mount")}
        m: dict[str, Any] = {"sequence": f"mean of {len(rs)}", "localizer": loc,
                             "mount": mounts.pop() if len(mounts) == 1 else "mixed" if mounts else None,
                             "frames": int(sum(r.get("frames") or 0 for r in rs)),
                             "status": f"{failed} of {len(rs)} {FAILED}" if failed else "ok"}
        warnings = {r.get("warning") for r in rs if r.get("warning")}
        m["warning"] = "; ".join(sorted(warnings)) or None
        for f in _METRICS:
            vals = [r[f] for r in rs if r.get(f) is not None]
            m[f] = (int(sum(vals)) if f == "lost_frames" else float(np.mean(vals))) if vals and not failed else None
        means.append(m)
    return text + "\n\n" + markdown_table(means, COLUMNS)


def _drift(cfg: DriftConfig) -> None:
    """Localization drift of each localizer on each sequence: ATE, RPE per metre, timing.

    Exit code 2 for bad input (options, paths, --config, a corrupt results.json), 1 when every run
    failed; a partial failure lists the failed runs last.
    """
    t0 = time.perf_counter()
    rows = study(cfg)
    label = lambda r: f"{r['sequence']} × {r['localizer']}"  # noqa: E731
    if rows and all(is_failed(r) for r in rows):
        report_failures(rows, label, "runs")  # exits 1
    typer.echo(summarize(rows))
    out = cfg.out
    typer.echo(f"\nresults: {out / 'results.json'}, {out / 'results.csv'}; "
               f"trajectories: {out / 'trajectories'}; plots: {out / 'plots'} "
               f"({time.perf_counter() - t0:.0f} s)")
    report_failures(rows, label, "runs")


drift_command = dataclass_command(_drift, DriftConfig)
"""The ``logogeo drift`` command: one option per :class:`~eval.drift_config.DriftConfig` field."""


if __name__ == "__main__":  # pragma: no cover
    typer.run(drift_command)
