"""The options of the drift study (``logogeo drift``), each one field of :class:`DriftConfig`.

The field's default, help and constraints (``min``, ``choices``: :mod:`logogeo.dataclass_fields`)
are stated once; ``logogeo drift``'s options are rendered from them (:mod:`eval.dataclass_cli`),
:func:`eval.drift.run_study` takes them as keywords, and :meth:`DriftConfig.validate` is the one
check of each (a config is checked when it is made).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from eval.drift_job import BAD_FRAMES, MOUNT_MODES
from eval.options import check_nonempty, load_name_configs
from logogeo.dataclass_fields import check_options, option
from logogeo.sim.sensor import DEFAULT_SENSOR, PROFILES

__all__ = ["DriftConfig", "DEFAULT_LOCALIZERS", "HAND_HELD_LOCALIZERS"]

DEFAULT_LOCALIZERS = ("oracle", "dead-reckoning", "open3d-rgbd", "kiss-icp", "pose-graph", "implicit")
"""The localizers of a run without ``--localizers`` on ground-robot data (the embedded default)."""

HAND_HELD_LOCALIZERS = ("oracle", "open3d-model", "open3d-rgbd", "kiss-icp", "pose-graph", "implicit")
"""Without ``--localizers`` on hand-held data (every sequence's platform "hand-held", e.g. 7-Scenes):
frame-to-model tracking (open3d-model) joins, the way 7-Scenes' own ground truth was made and the
most accurate classical localizer on every stretch of 7-Scenes measured (docs/handheld.md), at about
120 ms per frame at 640x480 on one CPU core; dead reckoning leaves (no wheels, no odometry)."""


@dataclass(frozen=True)
class DriftConfig:
    """A drift study: which sequences and localizers, how it runs, where it writes (see :mod:`eval.drift`).

    ``dataset`` empty is the embedded default (``logogeo drift`` generates it into ``cache``);
    ``localizers`` None is the default set for the sequences; ``configs`` maps a localizer to its
    options (``--config``); ``progress`` (not an option) shows the progress bar.
    """

    dataset: tuple[Path, ...] = option((), "Sequence folder(s): TUM RGB-D, 7-Scenes or logogeo. Default: the "
                                           "embedded default sequences (generated into the cache on first use).",
                                       short="-d")
    localizers: tuple[str, ...] | None = option(
        None, "Comma-separated localizer names (see `logogeo localizers`). Default: "
        f"{','.join(DEFAULT_LOCALIZERS)} on ground-robot data; on hand-held data (7-Scenes) "
        f"{','.join(HAND_HELD_LOCALIZERS)}; the run prints which set it took and why.", short="-l")
    out: Path = option(Path("out/drift"), "Output folder (resumable).", short="-o")
    engine: str = option("local", "local (a process pool) or ray (one task per run).")
    workers: int = option(1, "Processes for --engine local (1 = in this process, which gives the cleanest "
                             "per-frame timings).", min=1)
    address: str | None = option(None, "Ray cluster address for --engine ray (default: a local Ray instance).")
    max_frames: int | None = option(None, "Use only N frames of each sequence (N >= 1), from --start-frame.", min=1)
    start_frame: int = option(0, "Start at this frame of each sequence (e.g. --start-frame 250 --max-frames 250: "
                                 "frames 250-499, a stretch held out from tuning on 0-249).", min=0)
    cache: Path | None = option(None, "Cache folder for the embedded default sequences (default: $LOGOGEO_CACHE "
                                      "or ~/.cache/logogeo).")
    sensor: str = option(DEFAULT_SENSOR, f"Sensor profile of the embedded default sequences: {DEFAULT_SENSOR} or "
                                         "clean (docs/world.md); not used with --dataset.", choices=tuple(PROFILES))
    plots: bool = option(True, "Skip the PNG plots.", flag="no_plots", switch=True)
    configs: dict[str, dict[str, Any]] = option(
        help="JSON (or a JSON file) of per-localizer options, e.g. '{\"open3d-rgbd\": {\"keyframe_translation\": "
        "0}}' (`logogeo localizers` lists each one's options).", default_factory=dict, flag="config",
        parse=load_name_configs)
    bad_frames: str = option("raise", "A corrupt or unreadable image: 'raise' (the run fails, naming the file) or "
                                      "'lost' (the localizer gets a LOST frame).", choices=BAD_FRAMES)
    retry_failed: bool = option(False, "Rerun the runs that failed in --out (by default a failure row is kept, "
                                       "like any finished run).", switch=True)
    mount: str = option("given", "given (each localizer gets the sequence's true mount) or estimated (it gets "
                                 "none and estimates it from the first frame's floor).", choices=MOUNT_MODES)
    progress: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ConfigError for the first option that cannot run (before anything is read or written): a value
        out of range, an unknown engine or localizer, an empty ``--localizers``, a missing ``--dataset``."""
        import localizers
        from eval.engines import check_engine
        from logogeo.config import ConfigError

        check_options(self)  # workers, max_frames, start_frame, sensor, bad_frames, mount
        check_engine(self.engine)
        if self.localizers is not None:
            check_nonempty(self.localizers, "--localizers", "localizer")
            unknown = sorted(set(self.localizers) - set(localizers.available()))
            if unknown:
                raise ConfigError(f"unknown localizer(s) {unknown}; available: {', '.join(localizers.available())} "
                                  "(see `logogeo localizers`)")
        for p in self.dataset:
            if not Path(p).exists():
                raise ConfigError(f"sequence folder {p} does not exist (--dataset)")
            if not Path(p).is_dir():
                raise ConfigError(f"--dataset {p} is not a folder: give a sequence folder")
