"""One drift job: one localizer over one sequence, its metrics, trajectory files and row.

:func:`run_job` is what :mod:`eval.drift` runs for every localizer × sequence (in this process, a
process pool or on Ray, through :func:`eval.engines.run_jobs`); the row's fields are documented in
:mod:`eval.drift`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.results import RESULTS_SCHEMA
from logogeo.config import ConfigError

if TYPE_CHECKING:
    from logogeo.io import RGBDSequence

__all__ = ["DriftJob", "RESUME_KEY", "BAD_FRAMES", "open_sequence", "sequence_digest", "run_job", "effective_config",
           "platform_warning", "platform_line"]

RESUME_KEY = ("schema", "sequence", "sequence_path", "sequence_digest", "first_frame", "max_frames", "bad_frames",
              "localizer", "config", "weights", "mount_mode")
"""The fields that identify a drift job in ``results.json``: everything that changes its figures."""

BAD_FRAMES = ("raise", "lost")
"""``--bad-frames``: a corrupt or unreadable image stops the job (raise), or reaches the localizer as a
frame it reports LOST (lost; the reader's skip mode)."""

MOUNT_MODES = ("given", "estimated")
"""``--mount``: the localizer gets the sequence's true mount (given), or None and estimates it from the
first frame's floor (estimated; ``reset(camera, None)``)."""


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
    mount_mode: str = "given"  # MOUNT_MODES
    first_frame: int = 0  # the job runs on frames first_frame .. first_frame + max_frames - 1
    warning: str | None = None  # :func:`platform_warning` (not part of the key: it follows from it)

    def fields(self) -> dict[str, Any]:
        """The row fields that name the job: its key (:data:`RESUME_KEY`) and nothing else."""
        return {"schema": RESULTS_SCHEMA, "sequence": self.name, "sequence_path": str(self.sequence),
                "sequence_digest": self.sequence_digest, "first_frame": self.first_frame, "max_frames": self.max_frames,
                "bad_frames": self.bad_frames, "localizer": self.localizer, "config": _config_text(self.config),
                "weights": self.weights, "mount_mode": self.mount_mode}

    @property
    def key(self) -> tuple[Any, ...]:
        """The resume key (:data:`RESUME_KEY`)."""
        f = self.fields()
        return tuple(f[k] for k in RESUME_KEY)


def open_sequence(path: str | os.PathLike[str], bad_frames: str = "raise") -> RGBDSequence:
    """``logogeo.read_sequence(path)``, with the reader's skip mode for ``bad_frames="lost"``.

    Raises ConfigError for a reader without the skip mode (the mode itself is an option of
    :class:`eval.drift_config.DriftConfig`, checked there).
    """
    from logogeo import read_sequence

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


def effective_config(localizer: str, platform: str | None,
                     given: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The options a job runs ``localizer`` with on a sequence of ``platform``: class defaults <
    platform defaults (``Config.platform_defaults``) < ``given`` (the user's ``--config``); a dict
    option (the pose graph's ``front_end_config``) is merged key by key. Returns the effective options
    (what the job and its resume key hold) and the platform defaults that were applied (not overridden)."""
    import localizers

    given = dict(given or {})
    defaults = localizers.config_class(localizer).platform_defaults(platform, given)
    effective, applied = dict(defaults), {}
    for k, v in defaults.items():
        if isinstance(v, dict):
            mine = given.get(k) if isinstance(given.get(k), dict) else {}
            applied.update({f"{k}.{kk}": vv for kk, vv in v.items() if kk not in mine})
        elif k not in given:
            applied[k] = v
    for k, v in given.items():
        effective[k] = {**effective[k], **v} if isinstance(v, dict) and isinstance(effective.get(k), dict) else v
    return effective, applied


def platform_line(localizer: str, platform: str | None, sequence: str, applied: dict[str, Any],
                  given: dict[str, Any] | None = None) -> str:
    """The line ``logogeo drift`` prints once per localizer and platform: which defaults it applied."""
    where = f"{platform or 'unknown-platform'} {sequence}"
    if not applied:
        return f"{localizer} on {where}: class defaults (no platform defaults)"
    import localizers

    opts = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in applied.items())
    mine = f"; --config sets {', '.join(sorted(given))}" if given else ""
    why = getattr(localizers.config_class(localizer), "HAND_HELD_WHY", "") if platform == "hand-held" else ""
    return f"{localizer} on {where}: {opts} (platform defaults{': ' + why if why else ''}; --config overrides{mine})"


def platform_warning(localizer: str, platform: str | None, mount: Any) -> str | None:
    """A warning when ``localizer`` declares the platforms it was trained for (``platforms``, e.g. the
    implicit one's ``("ground-robot",)``) and the sequence is not of one (a sequence of unknown platform
    with a mount counts as a ground robot's); None otherwise."""
    import localizers

    wanted = getattr(localizers.REGISTRY.resolve(localizer), "platforms", None)
    if not wanted or platform in wanted or (platform is None and mount is not None and "ground-robot" in wanted):
        return None
    what = platform or "of unknown platform, without a mount"
    return f"trained for a {' or '.join(w.replace('-', ' ') for w in wanted)}; this sequence is {what}"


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

    Frames reach the localizer without ground truth (:func:`localizers.base.feed`: only the oracle and
    ``drifted`` are told it); wheel odometry comes on the frames (the reader fills it from the sidecar).
    The row's ``mount`` says what the localizer used: "given", "estimated" or "none".

    The estimated and ground-truth camera trajectories are written (TUM format) to
    ``out/trajectories/<sequence>/``.
    """
    import localizers

    seq, frames = _job_frames(job)
    loc = localizers.create(job.localizer, **dict(job.config))
    loc.reset(seq.camera, seq.mount if job.mount_mode == "given" else None)
    run = _track(loc, frames)
    _check_run(job, run)
    m = _measure(seq, loc, run)
    stem = _trajectory_stem(job)
    _write_trajectories(Path(out) / "trajectories" / job.name, stem, m)
    return _row(job, run, m, stem)


def _job_frames(job: DriftJob) -> tuple[RGBDSequence, Any]:
    """The job's sequence and the stretch of frames it runs on (its options are checked by the study's config,
    :class:`eval.drift_config.DriftConfig`)."""
    seq: RGBDSequence = open_sequence(job.sequence, job.bad_frames)
    end = None if job.max_frames is None else job.first_frame + job.max_frames
    frames = seq if (job.first_frame, end) == (0, None) else seq[job.first_frame:end]
    if len(frames) == 0:
        raise ValueError(f"{job.name}: the sequence has no frames")
    return seq, frames


@dataclass
class _Tracked:
    """What a localizer did over the frames: per frame its seconds; per frame with ground truth its time,
    estimate and truth (``with_gt``: those frames' indices); its lost frames and the mount it used."""

    stamps: list[float] = field(default_factory=list)
    est_poses: list[Any] = field(default_factory=list)
    gt_poses: list[Any] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    with_gt: list[int] = field(default_factory=list)
    est_mount: Any = None
    lost: int = 0
    mount_estimated: bool = False
    used: str = "none"


def _track(loc: Any, frames: Any) -> _Tracked:
    """Feed every frame to the localizer and keep what the metrics need."""
    from localizers.base import feed

    run = _Tracked()
    for k, frame in enumerate(frames):
        est = feed(loc, frame)  # the truth stays here (the metrics' side); the localizer gets a GT-free copy
        run.used = "none" if est.mount is None else "estimated" if est.mount_estimated else "given"
        run.seconds.append(est.seconds)
        run.lost += int(not est.ok)  # LOST, or any other status that is not a confident estimate
        run.mount_estimated = run.mount_estimated or est.mount_estimated
        run.est_mount = est.mount or run.est_mount
        if frame.T_world_cam is None:
            continue
        run.with_gt.append(k)
        run.stamps.append(frame.timestamp)
        run.est_poses.append(est.T_world_cam)
        run.gt_poses.append(frame.T_world_cam)
    return run


def _check_run(job: DriftJob, run: _Tracked) -> None:
    """ValueError where the run cannot be measured: lost on more than half its frames, or fewer than two
    frames with ground truth."""
    if 2 * run.lost > len(run.seconds):
        raise ValueError(f"{job.name}: {job.localizer} was lost on {run.lost} of {len(run.seconds)} frames (more "
                         "than half); its ATE would describe a constant-velocity guess, so none is reported")
    if len(run.stamps) < 2:
        raise ValueError(f"{job.name}: fewer than two frames with ground truth")


@dataclass(frozen=True)
class _Measured:
    """A run's trajectories (ground truth, online, the measured one: the smoother's final one where there is
    one) and their metrics."""

    ts: np.ndarray
    gt: Any
    online: Any
    est: Any
    smoothed: bool
    ate: Any
    ate_align: str
    drift: Any
    origin: Any
    length: float
    ate_planar: float | None
    drift_planar: Any = None  # RPE of the planar chassis trajectories over 1 m (None without a mount)


def _measure(seq: RGBDSequence, loc: Any, run: _Tracked) -> _Measured:
    """The trajectories (ground truth, online, the one measured) and their metrics."""
    from logogeo import SE3, Trajectory, metrics
    from logogeo.trajectory import AlignmentError

    ts = np.asarray(run.stamps)
    gt = Trajectory(ts, SE3.stack(run.gt_poses))
    online = Trajectory(ts, SE3.stack(run.est_poses))
    # A smoother (the pose graph) revises earlier frames after a loop closure: its final
    # trajectory is what it outputs, as a SLAM system's is; the online one is kept beside it.
    smoothed = hasattr(loc, "trajectory")
    est_traj = Trajectory(ts, loc.trajectory()[np.asarray(run.with_gt)]) if smoothed else online
    try:
        ate, ate_align = metrics.ate(gt, est_traj, align="se3", associate=False), "se3"
    except AlignmentError:  # a straight path leaves the rotation about it undetermined
        ate, ate_align = metrics.ate(gt, est_traj, align="origin", associate=False), "origin"
    dr = _safe(metrics.drift, gt, est_traj, 1.0, associate=False)
    origin = metrics.ate(gt, est_traj, align="origin", associate=False)
    ate_planar = dr_planar = None
    if seq.mount is not None and run.est_mount is not None:
        # each side through its own mount: the localizer's may be estimated (or learned)
        gt_planar = Trajectory(ts, seq.mount.base_from_camera(gt.poses).to_planar())
        est_planar = Trajectory(ts, run.est_mount.base_from_camera(est_traj.poses).to_planar())
        ate_planar = metrics.ate(gt_planar, est_planar, align=ate_align, associate=False).rmse
        dr_planar = _safe(metrics.drift, gt_planar, est_planar, 1.0, associate=False)
    return _Measured(ts, gt, online, est_traj, smoothed, ate, ate_align, dr, origin, gt.path_length(), ate_planar,
                     dr_planar)


def _trajectory_stem(job: DriftJob) -> str:
    """The name of the job's trajectory file: the localizer, then what else tells its runs apart."""
    stem = job.localizer
    if job.config:  # options in the name: runs of one localizer with other options do not collide
        import hashlib

        stem += "-" + hashlib.sha1(_config_text(job.config).encode()).hexdigest()[:8]
    if job.weights:  # so do runs of other checkpoints
        stem += f"-w{job.weights[:8]}"
    if job.first_frame:  # and of other stretches
        stem += f"-s{job.first_frame}"
    if job.max_frames is not None:
        stem += f"-n{job.max_frames}"
    if job.bad_frames != "raise":
        stem += f"-{job.bad_frames}"
    return stem


def _write_trajectories(folder: Path, stem: str, m: _Measured) -> None:
    """The measured trajectory as ``<stem>.txt`` and the ground truth beside it (TUM format)."""
    from logogeo.trajectory import write_tum

    write_tum(folder / f"{stem}.txt", m.est)
    write_tum(folder / "groundtruth.txt", m.gt)  # this run's: the plots draw this run's rows over it


def _row(job: DriftJob, run: _Tracked, m: _Measured, stem: str) -> dict[str, Any]:
    """The job's result row (the fields are documented in :mod:`eval.drift`)."""
    from logogeo import metrics

    period = float(np.median(np.diff(m.ts))) if len(m.ts) > 1 else math.nan
    mean_s = float(np.mean(run.seconds))
    return {
        **job.fields(),
        "status": "ok",
        "frames": len(run.seconds),
        "path_length_m": m.length,
        "ate_rmse_m": m.ate.rmse,
        "ate_alignment": m.ate_align,
        "ate_online_m": getattr(_safe(metrics.ate, m.gt, m.online, align=m.ate_align, associate=False), "rmse", None)
        if m.smoothed else m.ate.rmse,
        "smoothed": m.smoothed,
        "trajectory_file": f"{stem}.txt",
        "ate_planar_m": m.ate_planar,
        "rpe_trans_pct": None if m.drift is None else m.drift.trans_pct,
        "rpe_rot_deg_per_m": None if m.drift is None else m.drift.rot_deg_per_m,
        "rpe_planar_pct": None if m.drift_planar is None else m.drift_planar.trans_pct,
        "rpe_planar_deg_per_m": None if m.drift_planar is None else m.drift_planar.rot_deg_per_m,
        "final_drift_m": float(m.origin.errors[-1]),
        "final_drift_pct": 100.0 * float(m.origin.errors[-1]) / m.length if m.length > 0 else None,
        "ms_per_frame": 1000.0 * mean_s,
        "ms_per_frame_median": 1000.0 * float(np.median(run.seconds)),
        "realtime_factor": period / mean_s if mean_s > 0 else None,
        "lost_frames": run.lost,
        "mount_estimated": run.mount_estimated,
        "mount": run.used,
        "mount_est": None if run.est_mount is None else [float(run.est_mount.height),
                                                          math.degrees(float(run.est_mount.pitch))],
        "warning": job.warning,
    }
