"""The options of the learned planners' training, each with its default and help (no torch here).

:class:`TrainConfig` (with its :class:`DataConfig`) is stored in the checkpoint's metadata;
:class:`RunOptions` says where a run writes and reads and whether stage 1 of ``logoplanner`` is
retrained. ``logogeo train planner`` (``eval/train.py``) and ``python -m planners.train`` build
their command lines from these fields (:mod:`logogeo.dataclass_fields`): a field with a ``help`` is
an option, named in kebab case. See :mod:`planners.train` for what the data and the training are.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from logogeo.sim.config import FOV_Y_DEG
from logogeo.sim.sensor import DEFAULT_SENSOR

if TYPE_CHECKING:  # the head and geometry configs live with their (torch) models
    from planners._learned import HeadConfig
    from planners.diffusion import GeometryConfig

__all__ = ["DataConfig", "TrainConfig", "RunOptions", "TRAIN_SEED", "VARIANTS", "BACKBONE_OFFSETS", "LOGO_MEMORY",
           "DATA_FORMAT", "RESUME_FREE", "resume_signature"]

DATA_FORMAT = 3
"""Version of the planner data's content rule, part of :meth:`DataConfig.key` and of ``meta.json`` (1: exact
images; 2: every scene through a sensor profile drawn around ``DataConfig.sensor``, frames rendered in time
order so the motion effects apply; 3: logoplanner's memory and goal moved by the backbone's own chained
odometry, patch tokens with their valid fraction and minimum depth, 256 training scenes)."""

TRAIN_SEED = 70_707
"""Run seed of the planners' training scenes (validation: 70708); held-out benchmark scenes use >= 2**20."""
VARIANTS = ("diffusion", "logoplanner")
BACKBONE_OFFSETS = (3, 2, 1, 0)
LOGO_MEMORY = (0, 4, 8)
"""logoplanner's geometry memory: the backbone windows ending 0, 4 and 8 frames back (1.1 s of views),
their point features and patch points moved into the current chassis frame."""


def _opt(default: Any, help: str) -> Any:  # noqa: A002 - the metadata key the CLI builders read
    return field(default=default, metadata={"help": help})


def _head() -> HeadConfig:
    from planners._learned import HeadConfig

    return HeadConfig()


def _geometry() -> GeometryConfig:
    from planners.diffusion import GeometryConfig

    return GeometryConfig()


@dataclass(frozen=True)
class DataConfig:
    """What the data cache holds (see :mod:`planners.train`).

    ``sensor`` / ``sensor_spread``: every scene is rendered through its own profile drawn around the base
    profile (:func:`logogeo.sim.sensor_random.randomized_profile`, the implicit localizer's rule); the inputs (the
    bird's-eye grid, the backbone's windows) are those images, the targets (expert actions, clearance labels)
    come from the true poses and the true occupancy."""

    scenes: int = _opt(256, "Training scenes (families alternate).")
    val_scenes: int = _opt(12, "Validation scenes.")
    episodes: int = _opt(3, "Expert episodes per scene.")
    sample_every: int = _opt(4, "Every N-th frame of an episode is a sample.")
    perturb: float = _opt(0.5, "Probability that a sample is taken off the expert path (recovery targets).")
    negatives: int = _opt(5, "Rotated negatives per target (the critic's candidates).")
    width: int = 160
    height: int = 120
    fovy_deg: float = FOV_Y_DEG
    sensor: str = _opt(DEFAULT_SENSOR, "Base sensor profile of the training data; each scene draws its own profile "
                                    "around it.")
    sensor_spread: float = _opt(0.5, "Per-scene sensor draw: each noise, hole, timing, calibration and shake "
                                     "parameter of the base profile times a factor in [1 - spread, 1 + spread] "
                                     "(0: the base profile on every scene).")
    seed: int = TRAIN_SEED
    head: HeadConfig = field(default_factory=_head)
    geometry: GeometryConfig = field(default_factory=_geometry)
    memory: tuple[int, ...] = LOGO_MEMORY

    def __post_init__(self) -> None:
        from logogeo.sim.sensor import PROFILES
        from logogeo.sim.sensor_random import randomized_ranges

        if self.sensor not in PROFILES:
            from logogeo.config import ConfigError

            raise ConfigError(f"--sensor {self.sensor!r}: expected one of {', '.join(PROFILES)}")
        randomized_ranges(self.sensor, self.sensor_spread)  # ConfigError for a spread outside [0, 1]

    def key(self) -> str:
        return hashlib.sha1(json.dumps({"format": DATA_FORMAT, **asdict(self)}, sort_keys=True).encode()
                            ).hexdigest()[:10]

    def sensor_rule(self) -> dict[str, Any]:
        """The sensor rule of the data, as recorded in checkpoints: base profile and spread."""
        return {"base": self.sensor, "spread": self.sensor_spread, "per": "scene"}


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (stage 2 for ``logoplanner``)."""

    variant: str = _opt("diffusion", "diffusion (explicit localizer) or logoplanner (end to end).")
    minutes: float = _opt(0.0, "An estimate, never a stop (stage 2 for logoplanner): with --steps, print the step "
                               "count that fits in this many minutes beside the run's estimated wall time; with "
                               "--steps 0, the run is the step count estimated to fit (fixed before the first "
                               "step and recorded).")
    steps: int = _opt(8000, "The run's length in steps; the learning-rate schedule spans all of them (0: estimate "
                            "from --minutes).")
    seed: int = _opt(0, "Seed of the initialisation and of the batch order.")
    batch: int = _opt(64, "Global batch size (split across torchrun processes).")
    lr: float = _opt(1e-3, "Peak learning rate (AdamW, linear warm-up then cosine).")
    weight_decay: float = _opt(1e-4, "AdamW weight decay.")
    warmup: int = _opt(200, "Warm-up steps of the learning rate.")
    critic_weight: float = _opt(0.5, "Weight of the critic's loss beside the diffusion loss.")
    threads: int = _opt(1, "torch CPU threads per process.")
    eval_every: int = _opt(250, "Validate every N steps.")
    checkpoint_every_s: float = _opt(60.0, "Write last.pt and model.safetensors every this many seconds.")
    goal_noise: float = _opt(-1.0, "logoplanner: extra goal noise at training, metres per axis per metre travelled, "
                                   "on top of the own odometry's error the data's goal already carries (-1: that "
                                   "odometry's measured error per metre on the training samples).")
    policy_negatives: int = _opt(2, "Critic negatives from the policy's own samples: each training sample's last N "
                                    "rotated negatives give way to N plans drawn from the model being trained, "
                                    "labelled by their true clearance (planners.train_policy; 0: off).")
    policy_every: int = _opt(1000, "Redraw the policy negatives every N steps.")
    policy_start: int = _opt(2000, "The first step that draws policy negatives.")
    policy_refresh: int = _opt(8192, "Training samples whose policy negatives each redraw renews.")
    dagger: str = _opt("", "logoplanner: DAgger rounds (folders of eval.dagger, comma-separated) whose samples "
                           "join the training split.")
    init: str = _opt("", "Start from this checkpoint's weights (a DAgger round fine-tunes the previous round's "
                         "model); '' : a fresh initialisation from --seed.")
    device: str = _opt("auto", "auto (CUDA when available), cpu or cuda; bf16 autocast on CUDA.")
    data: DataConfig = field(default_factory=DataConfig)

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}")
        if self.dagger and self.variant != "logoplanner":
            raise ValueError("--dagger rounds hold logoplanner's inputs; they apply to --variant logoplanner")
        if not 0 <= self.policy_negatives <= self.data.negatives:
            raise ValueError(f"policy_negatives {self.policy_negatives}: expected 0 to the data's "
                             f"{self.data.negatives} rotated negatives (they replace the last ones)")


RESUME_FREE = ("minutes", "steps", "device", "threads", "checkpoint_every_s", "eval_every")
"""The :class:`TrainConfig` fields a resumed run may change; every other one must match ``last.pt``'s."""


def resume_signature(cfg: TrainConfig) -> dict[str, Any]:
    """The part of ``cfg`` that must match across a resume (everything but :data:`RESUME_FREE`)."""
    return {k: v for k, v in asdict(cfg).items() if k not in RESUME_FREE}


@dataclass(frozen=True)
class RunOptions:
    """Where a run writes and reads, and logoplanner's stage 1 (not stored in the checkpoint)."""

    out: Path | None = _opt(None, "Output folder (default runs/planner_<variant>): model.safetensors, last.pt "
                                  "(resume), metrics.jsonl, curves.png.")
    data_dir: Path | None = field(default=None, metadata={
        "help": "Data cache folder (default $LOGOGEO_CACHE/planners/<key>; built once; a stage-1 retrain uses "
                "<out>/data).", "flag": "data"})
    backbone: Path | None = _opt(None, "logoplanner: stage-1 backbone checkpoint (default: the shipped "
                                       "localizers/implicit/default.safetensors).")
    stage1_steps: int = _opt(0, "logoplanner: retrain the geometry backbone (stage 1) for this many steps (0: use "
                                "--backbone or the shipped checkpoint, unless --stage1-minutes or an ablation switch "
                                "is given; then the implicit localizer's default --steps).")
    stage1_minutes: float = _opt(0.0, "logoplanner: retrain the geometry backbone (stage 1) for the step count "
                                      "estimated to fit in this many minutes (fixed at its start, never cut short; "
                                      "--stage1-steps wins).")
    odometry: bool = _opt(True, "logoplanner: stage 1 with the odometry task (--no-odometry: ablation).")
    goal: bool = _opt(True, "logoplanner: stage 1 with the goal task (--no-goal: ablation).")
    points: bool = _opt(True, "logoplanner: stage 1 with the point-cloud tasks (--no-points: ablation).")
    resume: bool = _opt(True, "Resume from <out>/last.pt when present (a copied --out resumes on another machine; "
                              "the data digest and the config must match).")
    stop_at: int = _opt(0, "Stop this process at step N with last.pt written (0: run to --steps); a rerun with the "
                           "same --out goes on where it stopped.")
    shard: str = _opt("", "K/N: render only every N-th scene of the data from the K-th into the --data folder's "
                          "per-scene parts and stop (N processes with K = 0 .. N-1 share a build; a run without "
                          "--shard then reads their parts).")
    quiet: bool = _opt(False, "No progress bars.")
    ship: bool = _opt(False, "Copy the result to planners/checkpoints/<variant>.safetensors.")

    @property
    def stage1(self) -> bool:
        """Whether logoplanner's stage 1 is retrained."""
        return self.ablate or self.stage1_steps > 0 or self.stage1_minutes > 0

    @property
    def ablate(self) -> bool:
        return not (self.odometry and self.goal and self.points)

    def shard_pair(self) -> tuple[int, int] | None:
        """``--shard K/N`` as ``(K, N)`` (None without it); ValueError for another form (the range of K is
        checked where the scenes are split, :func:`planners.train_data.build_data`)."""
        if not self.shard:
            return None
        try:
            k, n = (int(v) for v in self.shard.split("/"))
        except ValueError:
            raise ValueError(f"--shard {self.shard!r}: expected K/N, e.g. 0/2") from None
        return k, n

    def out_for(self, variant: str) -> Path:
        return Path(self.out) if self.out else Path(f"runs/planner_{variant}")
