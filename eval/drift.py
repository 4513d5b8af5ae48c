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
- ``final_drift_m`` / ``final_drift_pct``: the end-point error with the first poses coinciding;
- ``ms_per_frame`` (mean update time), ``realtime_factor`` (frame period / update time),
  ``lost_frames`` (frames whose estimate is not ``ok``: LOST, or any low-confidence status).

Rows are written atomically as each job finishes; a rerun with the same ``--out`` resumes. A row's
key (:data:`RESUME_KEY`) holds everything that changes its figures: the results schema
(:data:`eval.results.RESULTS_SCHEMA`), the sequence's resolved path and a digest of its frame list,
camera, mount, sidecar and ground truth (:func:`sequence_digest`), ``--max-frames``,
``--bad-frames``, the localizer, its options and its weights' digest; rows of an older key scheme
are rerun. A job that raises, or whose localizer was lost on more than half of the frames, leaves a
failure row (``status`` "failed", the error, no metrics) that counts against the localizer in the
summary; a rerun retries it only with ``--retry-failed``.
Estimated trajectories are written in TUM format (readable by evo) under ``trajectories/``, and
plots under ``plots/``: top-down trajectories (over the occupancy map for embedded sequences)
and the position error along the travelled distance.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import typer

from eval.engines import check_engine, pending, run_jobs
from eval.options import (
    bad_parameter,
    check_config_names,
    check_configs,
    load_name_configs,
    output_folder,
    report_failures,
    require_names,
)
from eval.results import FAILED, RESULTS_SCHEMA, ResultsTable, failure_row, is_failed, markdown_table
from logogeo.config import ConfigError

if TYPE_CHECKING:
    from logogeo.io import RGBDSequence

__all__ = ["DriftJob", "run_job", "run_study", "default_sequences", "drift_command", "COLUMNS", "RESUME_KEY",
           "BAD_FRAMES", "sequence_digest"]

COLUMNS: list[tuple[str, str, str]] = [
    ("sequence", "sequence", ""),
    ("localizer", "localizer", ""),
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
]

RESUME_KEY = ("schema", "sequence", "sequence_path", "sequence_digest", "max_frames", "bad_frames", "localizer",
              "config", "weights")
"""The fields that identify a drift job in ``results.json``: everything that changes its figures."""

BAD_FRAMES = ("raise", "lost")
"""``--bad-frames``: a corrupt or unreadable image stops the job (raise), or reaches the localizer as a
frame it reports LOST (lost; the reader's skip mode)."""

DEFAULT_LOCALIZERS = ("oracle", "dead-reckoning", "open3d-rgbd", "kiss-icp", "pose-graph", "implicit")


@dataclass(frozen=True)
class DriftJob:
    """One localizer on one sequence."""

    sequence: str  # folder of the sequence
    name: str  # short name of the sequence in tables
    localizer: str
    max_frames: int | None = None
    config: tuple[tuple[str, Any], ...] = ()
    weights: str | None = None  # digest of a learned localizer's checkpoint (part of the resume key)
    sequence_digest: str | None = None  # :func:`sequence_digest` of the sequence when the study was planned
    bad_frames: str = "raise"

    def fields(self) -> dict[str, Any]:
        """The row fields that name the job: its key (:data:`RESUME_KEY`) and nothing else."""
        return {"schema": RESULTS_SCHEMA, "sequence": self.name, "sequence_path": str(self.sequence),
                "sequence_digest": self.sequence_digest, "max_frames": self.max_frames,
                "bad_frames": self.bad_frames, "localizer": self.localizer, "config": _config_text(self.config),
                "weights": self.weights}

    @property
    def key(self) -> tuple[Any, ...]:
        """The resume key (:data:`RESUME_KEY`)."""
        f = self.fields()
        return tuple(f[k] for k in RESUME_KEY)


def open_sequence(path: str | os.PathLike[str], bad_frames: str = "raise") -> RGBDSequence:
    """``logogeo.read_sequence(path)``, with the reader's skip mode for ``bad_frames="lost"``.

    Raises ConfigError for an unknown ``bad_frames`` or a reader without the skip mode.
    """
    from logogeo import read_sequence

    if bad_frames not in BAD_FRAMES:
        raise ConfigError(f"--bad-frames must be one of {', '.join(BAD_FRAMES)}, got {bad_frames!r}")
    if bad_frames == "raise":
        return read_sequence(path)
    try:
        return read_sequence(path, bad_frames=bad_frames)
    except TypeError as exc:
        if "bad_frames" not in str(exc):
            raise
        raise ConfigError(f"--bad-frames {bad_frames}: the reader of {path} has no skip mode; "
                          "use --bad-frames raise") from None


def sequence_digest(seq: RGBDSequence) -> str:
    """A digest of what a sequence gives a localizer, cheap to compute: the frame file names, the
    timestamps, the camera, the mount, the ``logogeo.json`` sidecar and the ground-truth poses
    (not the image bytes). Two datasets in folders of one name, or a dataset edited in place, differ."""
    import hashlib

    h = hashlib.sha1()
    h.update(repr((len(seq), seq.meta.get("layout"), repr(seq.camera), repr(seq.mount))).encode())
    h.update(np.ascontiguousarray(seq.timestamps, dtype=np.float64).tobytes())
    files = getattr(seq, "files", None)
    if callable(files):
        for i in range(len(seq)):
            rgb, depth = files(i)
            h.update(f"{Path(rgb).name}|{Path(depth).name}\n".encode())
    gt = seq.groundtruth
    if gt is not None:
        h.update(np.ascontiguousarray(gt.timestamps, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(np.asarray(gt.poses.as_matrix()), dtype=np.float64).tobytes())
    sidecar = None if seq.path is None else Path(seq.path) / "logogeo.json"
    if sidecar is not None and sidecar.is_file():
        h.update(sidecar.read_bytes())
    return h.hexdigest()[:16]


def _config_text(config: tuple[tuple[str, Any], ...]) -> str:
    """The job's localizer options as canonical JSON (part of the resume key)."""
    import json

    return json.dumps(dict(config), sort_keys=True)


def _safe(fn: Any, *args: Any, **kwargs: Any) -> Any:
    """Call a metric; None where the trajectory is too short for it."""
    try:
        return fn(*args, **kwargs)
    except ValueError:
        return None


def run_job(job: DriftJob, out: str | os.PathLike[str]) -> dict[str, Any]:
    """Run one localizer over one sequence and measure it; returns the result row.

    The estimated and ground-truth camera trajectories are written (TUM format) to
    ``out/trajectories/<sequence>/``.
    """
    import localizers
    from logogeo import SE3, Trajectory, metrics
    from logogeo.trajectory import write_tum

    if job.max_frames is not None and job.max_frames < 1:
        raise ConfigError(f"max_frames must be >= 1, got {job.max_frames}")
    seq: RGBDSequence = open_sequence(job.sequence, job.bad_frames)
    frames = seq if job.max_frames is None else seq[: job.max_frames]
    if len(frames) == 0:
        raise ValueError(f"{job.name}: the sequence has no frames")
    loc = localizers.create(job.localizer, **dict(job.config))
    loc.reset(seq.camera, seq.mount)
    odometry = seq.meta.get("odometry")
    if odometry is not None and hasattr(loc, "set_odometry"):
        loc.set_odometry(odometry)  # the world's recorded (noisy) wheel odometry
    stamps: list[float] = []
    est_poses: list[Any] = []
    gt_poses: list[Any] = []
    seconds: list[float] = []
    est_mount = None
    lost = 0
    mount_estimated = False
    with_gt: list[int] = []
    for k, frame in enumerate(frames):
        est = loc.update(frame)
        seconds.append(est.seconds)
        lost += int(not est.ok)  # LOST, or any other status that is not a confident estimate
        mount_estimated = mount_estimated or est.mount_estimated
        est_mount = est.mount or est_mount
        if frame.T_world_cam is None:
            continue
        with_gt.append(k)
        stamps.append(frame.timestamp)
        est_poses.append(est.T_world_cam)
        gt_poses.append(frame.T_world_cam)
    if 2 * lost > len(seconds):
        raise ValueError(f"{job.name}: {job.localizer} was lost on {lost} of {len(seconds)} frames (more than half); "
                         "its ATE would describe a constant-velocity guess, so none is reported")
    if len(stamps) < 2:
        raise ValueError(f"{job.name}: fewer than two frames with ground truth")
    ts = np.asarray(stamps)
    gt = Trajectory(ts, SE3.stack(gt_poses))
    online = Trajectory(ts, SE3.stack(est_poses))
    # A smoother (the pose graph) revises earlier frames after a loop closure: its final
    # trajectory is what it outputs, as a SLAM system's is; the online one is kept beside it.
    smoothed = hasattr(loc, "trajectory")
    est_traj = Trajectory(ts, loc.trajectory()[np.asarray(with_gt)]) if smoothed else online

    from logogeo.trajectory import AlignmentError

    try:
        ate, ate_align = metrics.ate(gt, est_traj, align="se3", associate=False), "se3"
    except AlignmentError:  # a straight path leaves the rotation about it undetermined
        ate, ate_align = metrics.ate(gt, est_traj, align="origin", associate=False), "origin"
    dr = _safe(metrics.drift, gt, est_traj, 1.0, associate=False)
    origin = metrics.ate(gt, est_traj, align="origin", associate=False)
    length = gt.path_length()
    ate_planar = None
    if seq.mount is not None and est_mount is not None:
        # each side through its own mount: the localizer's may be estimated (or learned)
        gt_planar = Trajectory(ts, seq.mount.base_from_camera(gt.poses).to_planar())
        est_planar = Trajectory(ts, est_mount.base_from_camera(est_traj.poses).to_planar())
        ate_planar = metrics.ate(gt_planar, est_planar, align=ate_align, associate=False).rmse

    period = float(np.median(np.diff(ts))) if len(ts) > 1 else math.nan
    mean_s = float(np.mean(seconds))
    folder = Path(out) / "trajectories" / job.name
    stem = job.localizer
    if job.config:  # options in the name: runs of one localizer with other options do not collide
        import hashlib

        stem += "-" + hashlib.sha1(_config_text(job.config).encode()).hexdigest()[:8]
    if job.weights:  # so do runs of other checkpoints
        stem += f"-w{job.weights[:8]}"
    if job.max_frames is not None:  # and of other lengths
        stem += f"-n{job.max_frames}"
    if job.bad_frames != "raise":
        stem += f"-{job.bad_frames}"
    write_tum(folder / f"{stem}.txt", est_traj)
    write_tum(folder / "groundtruth.txt", gt)  # this run's: the plots draw this run's rows over it
    return {
        **job.fields(),
        "status": "ok",
        "frames": len(seconds),
        "path_length_m": length,
        "ate_rmse_m": ate.rmse,
        "ate_alignment": ate_align,
        "ate_online_m": _safe(metrics.ate, gt, online, align=ate_align, associate=False).rmse
        if smoothed else ate.rmse,
        "smoothed": smoothed,
        "trajectory_file": f"{stem}.txt",
        "ate_planar_m": ate_planar,
        "rpe_trans_pct": None if dr is None else dr.trans_pct,
        "rpe_rot_deg_per_m": None if dr is None else dr.rot_deg_per_m,
        "final_drift_m": float(origin.errors[-1]),
        "final_drift_pct": 100.0 * float(origin.errors[-1]) / length if length > 0 else None,
        "ms_per_frame": 1000.0 * mean_s,
        "ms_per_frame_median": 1000.0 * float(np.median(seconds)),
        "realtime_factor": period / mean_s if mean_s > 0 else None,
        "lost_frames": lost,
        "mount_estimated": mount_estimated,
    }


#: The embedded default: (group, family, scenes, loop). Seeds are fixed, so every machine renders
#: the same frames; the loop episodes revisit their start for the pose graph's loop closures.
DEFAULT_SET: tuple[tuple[str, str, int, bool], ...] = (
    ("home", "home", 2, False),
    ("commercial", "commercial", 2, False),
    ("home-loop", "home", 1, True),
    ("commercial-loop", "commercial", 1, True),
)
DEFAULT_SEED = 7


def default_sequences(cache: Path | None = None, progress: bool = True) -> list[Path]:
    """The embedded default sequences (:data:`DEFAULT_SET`), generated into ``cache`` on first use.

    ``cache`` defaults to ``$LOGOGEO_CACHE`` or ``~/.cache/logogeo``. Each sequence is written
    atomically, so an interrupted generation is completed by the next call.
    """
    from logogeo.sim import generate
    from logogeo.sim.dataset import GENERATOR_VERSION

    if cache is None:
        cache = Path(os.environ.get("LOGOGEO_CACHE", Path.home() / ".cache" / "logogeo"))
    root = Path(cache) / f"drift-default-v{GENERATOR_VERSION}"
    paths: list[Path] = []
    for k, (group, family, scenes, loop) in enumerate(DEFAULT_SET):
        folder = root / group
        expected = [folder / f"{family}_s{i:03d}_e00" for i in range(scenes)]
        if not all((p / "logogeo.json").exists() for p in expected):
            generate(folder, family=family, scenes=scenes, episodes=1, seed=DEFAULT_SEED + k,
                     loop=loop, overwrite=True, progress=progress)
        paths.extend(expected)
    return paths


def run_study(
    sequences: Sequence[Path],
    localizer_names: Sequence[str],
    out: Path,
    engine: str = "local",
    workers: int = 1,
    address: str | None = None,
    max_frames: int | None = None,
    plots: bool = True,
    progress: bool = True,
    configs: dict[str, dict[str, Any]] | None = None,
    bad_frames: str = "raise",
    retry_failed: bool = False,
) -> list[dict[str, Any]]:
    """Run localizers × sequences, resuming from ``out/results.json``; returns the rows of these jobs.

    What can be checked before running is, and raises :class:`~logogeo.config.ConfigError`: an
    empty list, an unknown localizer or engine, options of an unused localizer or an unknown key,
    a missing checkpoint, a sequence that cannot be opened, a non-positive ``max_frames`` or
    ``workers``, a corrupt ``results.json``. A job that fails while running leaves a failure row
    (``status`` "failed", see :func:`eval.results.failure_row`), rerun only with ``retry_failed``.
    """
    import localizers

    configs = dict(configs or {})
    if not localizer_names:
        raise ConfigError("no localizer to run: name at least one (see `logogeo localizers`)")
    if not sequences:
        raise ConfigError("no sequence to run on")
    unknown = sorted(set(localizer_names) - set(localizers.available()))
    if unknown:
        raise ConfigError(
            f"unknown localizer(s) {unknown}; available: {', '.join(localizers.available())} "
            "(see `logogeo localizers`)"
        )
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames must be a positive number of frames, got {max_frames}")
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    check_engine(engine)
    check_config_names(configs, localizer_names)
    check_configs(localizers, configs, localizer_names)
    digests: dict[str, str | None] = {}
    for loc in localizer_names:
        try:
            digests[loc] = localizers.weights_digest(loc, configs.get(loc, {}))
        except FileNotFoundError as exc:
            raise ConfigError(f"{loc}: {exc}: point its 'checkpoint' option at a trained model") from None
    paths = [Path(p).resolve() for p in sequences]
    seq_digests = []
    for p in paths:  # opening reads the lists and the ground truth only, no images
        try:
            seq_digests.append(sequence_digest(open_sequence(p, bad_frames)))
        except ConfigError:
            raise
        except (ValueError, OSError) as exc:
            raise ConfigError(f"cannot read the sequence {p}: {exc}") from None
    out = output_folder(out)
    table = ResultsTable(out, key=RESUME_KEY)
    names = _unique_names(paths)
    all_jobs = [DriftJob(str(p), n, loc, max_frames, tuple(sorted(configs.get(loc, {}).items())), digests[loc],
                         d, bad_frames)
                for p, n, d in zip(paths, names, seq_digests, strict=True) for loc in localizer_names]
    wanted = {j.key for j in all_jobs}

    def on_result(job: DriftJob, row: dict[str, Any]) -> str:
        table.add(row)
        return f"{job.name} {job.localizer} ATE {row['ate_rmse_m']:.3f} m"

    def on_failure(job: DriftJob, exc: BaseException) -> None:
        table.add(failure_row(job.fields(), exc))

    run_jobs(functools.partial(run_job, out=str(out)), pending(all_jobs, table.done(retry_failed), key=_key),
             engine=engine, workers=workers, address=address, on_result=on_result, on_failure=on_failure,
             report=False, label=lambda j: f"{j.name} × {j.localizer}", desc="drift", unit="run",
             progress=progress)
    rows = [r for r in table.rows if table.key_of(r) in wanted]  # not older runs with other options or weights
    if plots:
        from eval.plots import plot_drift_study

        plot_drift_study([r for r in rows if not is_failed(r)], out)
    return rows


def _key(job: DriftJob) -> tuple[Any, ...]:
    """The resume key (:data:`RESUME_KEY`) of a job."""
    return job.key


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
        m: dict[str, Any] = {"sequence": f"mean of {len(rs)}", "localizer": loc,
                             "frames": int(sum(r.get("frames") or 0 for r in rs)),
                             "status": f"{failed} of {len(rs)} {FAILED}" if failed else "ok"}
        for f, _, _ in COLUMNS[3:-1]:
            vals = [r[f] for r in rs if r.get(f) is not None]
            m[f] = (int(sum(vals)) if f == "lost_frames" else float(np.mean(vals))) if vals and not failed else None
        means.append(m)
    return text + "\n\n" + markdown_table(means, COLUMNS)


def drift_command(
    dataset: list[Path] = typer.Option(
        None, "--dataset", "-d", help="Sequence folder(s): TUM RGB-D, 7-Scenes or logogeo. "
        "Default: the embedded default sequences (generated into the cache on first use)."),
    localizers_: str = typer.Option(
        ",".join(DEFAULT_LOCALIZERS), "--localizers", "-l",
        help="Comma-separated localizer names (see `logogeo localizers`)."),
    out: Path = typer.Option(Path("out/drift"), "--out", "-o", help="Output folder (resumable)."),
    engine: str = typer.Option("local", help="local (a process pool) or ray (one task per run)."),
    workers: int = typer.Option(1, min=1, help="Processes for --engine local (1 = in this process, "
                                "which gives the cleanest per-frame timings)."),
    address: str = typer.Option(None, help="Ray cluster address for --engine ray (default: a "
                                "local Ray instance)."),
    max_frames: int = typer.Option(None, min=1, help="Use only the first N frames of each sequence (N >= 1)."),
    cache: Path = typer.Option(None, help="Cache folder for the embedded default sequences "
                               "(default: $LOGOGEO_CACHE or ~/.cache/logogeo)."),
    no_plots: bool = typer.Option(False, "--no-plots", help="Skip the PNG plots."),
    config: str = typer.Option(None, "--config", help="JSON (or a JSON file) of per-localizer "
                               "options, e.g. '{\"open3d-rgbd\": {\"keyframe_translation\": 0}}' "
                               "(`logogeo localizers` lists each one's options)."),
    bad_frames: str = typer.Option("raise", "--bad-frames", help="A corrupt or unreadable image: 'raise' "
                                   "(the run fails, naming the file) or 'lost' (the localizer gets a LOST "
                                   "frame)."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Rerun the runs that failed in --out "
                                      "(by default a failure row is kept, like any finished run)."),
) -> None:
    """Localization drift of each localizer on each sequence: ATE, RPE per metre, timing.

    Exit code 2 for bad input (options, paths, --config, a corrupt results.json), 1 when every run
    failed; a partial failure lists the failed runs last.
    """
    t0 = time.perf_counter()
    if bad_frames not in BAD_FRAMES:
        raise typer.BadParameter(f"must be one of {', '.join(BAD_FRAMES)}, got {bad_frames!r}",
                                 param_hint="--bad-frames")
    with bad_parameter():
        names = require_names(localizers_, "--localizers", "localizer")
        configs = load_name_configs(config)
    for p in dataset or []:
        if not Path(p).exists():
            raise typer.BadParameter(f"sequence folder {p} does not exist", param_hint="--dataset")
        if not Path(p).is_dir():
            raise typer.BadParameter(f"{p} is not a folder: give a sequence folder", param_hint="--dataset")
    sequences = list(dataset) if dataset else default_sequences(cache)
    with bad_parameter():
        rows = run_study(sequences, names, out, engine=engine, workers=workers, address=address,
                         max_frames=max_frames, plots=not no_plots, configs=configs, bad_frames=bad_frames,
                         retry_failed=retry_failed)
    label = lambda r: f"{r['sequence']} × {r['localizer']}"  # noqa: E731
    if rows and all(is_failed(r) for r in rows):
        report_failures(rows, label, "runs")  # exits 1
    typer.echo(summarize(rows))
    typer.echo(f"\nresults: {out / 'results.json'}, {out / 'results.csv'}; "
               f"trajectories: {out / 'trajectories'}; plots: {out / 'plots'} "
               f"({time.perf_counter() - t0:.0f} s)")
    report_failures(rows, label, "runs")

if __name__ == "__main__":  # pragma: no cover
    typer.run(drift_command)
