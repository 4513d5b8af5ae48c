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

if TYPE_CHECKING:  # the head and geometry configs live with their (torch) models
    from planners._learned import HeadConfig
    from planners.diffusion import GeometryConfig

__all__ = ["DataConfig", "TrainConfig", "RunOptions", "TRAIN_SEED", "VARIANTS", "BACKBONE_OFFSETS", "LOGO_MEMORY"]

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
    """What the data cache holds (see :mod:`planners.train`)."""

    scenes: int = _opt(80, "Training scenes (families alternate).")
    val_scenes: int = _opt(6, "Validation scenes.")
    episodes: int = _opt(3, "Expert episodes per scene.")
    sample_every: int = _opt(4, "Every N-th frame of an episode is a sample.")
    perturb: float = _opt(0.5, "Probability that a sample is taken off the expert path (recovery targets).")
    negatives: int = _opt(5, "Rotated negatives per target (the critic's candidates).")
    width: int = 160
    height: int = 120
    fovy_deg: float = 58.0
    seed: int = TRAIN_SEED
    head: HeadConfig = field(default_factory=_head)
    geometry: GeometryConfig = field(default_factory=_geometry)
    memory: tuple[int, ...] = LOGO_MEMORY

    def key(self) -> str:
        return hashlib.sha1(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:10]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (stage 2 for ``logoplanner``)."""

    variant: str = _opt("diffusion", "diffusion (explicit localizer) or logoplanner (end to end).")
    minutes: float = _opt(12.0, "Training time budget (stage 2 for logoplanner), minutes; the step count is fixed "
                                "from the speed of the first steps (a fixed --steps ignores it).")
    steps: int = _opt(0, "Fixed number of steps (0: as many as fit in --minutes).")
    seed: int = _opt(0, "Seed of the initialisation and of the batch order.")
    batch: int = _opt(64, "Global batch size (split across torchrun processes).")
    lr: float = _opt(1e-3, "Peak learning rate (AdamW, linear warm-up then cosine).")
    weight_decay: float = _opt(1e-4, "AdamW weight decay.")
    warmup: int = _opt(200, "Warm-up steps of the learning rate.")
    critic_weight: float = _opt(0.5, "Weight of the critic's loss beside the diffusion loss.")
    threads: int = _opt(1, "torch CPU threads per process.")
    eval_every: int = _opt(250, "Validate every N steps.")
    checkpoint_every_s: float = _opt(60.0, "Write last.pt and model.safetensors every this many seconds.")
    goal_noise: float = _opt(0.05, "logoplanner: relative goal noise (odometry drift) at training.")
    device: str = _opt("auto", "auto (CUDA when available), cpu or cuda; bf16 autocast on CUDA.")
    data: DataConfig = field(default_factory=DataConfig)

    def validate(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {self.variant!r}")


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
    stage1_minutes: float = _opt(0.0, "logoplanner: retrain the geometry backbone (stage 1) for this long (0: use "
                                      "--backbone or the shipped checkpoint, unless an ablation switch is given; "
                                      "then the implicit localizer's default budget).")
    odometry: bool = _opt(True, "logoplanner: stage 1 with the odometry task (--no-odometry: ablation).")
    goal: bool = _opt(True, "logoplanner: stage 1 with the goal task (--no-goal: ablation).")
    points: bool = _opt(True, "logoplanner: stage 1 with the point-cloud tasks (--no-points: ablation).")
    resume: bool = _opt(True, "Resume from <out>/last.pt when present.")
    quiet: bool = _opt(False, "No progress bars.")
    ship: bool = _opt(False, "Copy the result to planners/checkpoints/<variant>.safetensors.")

    @property
    def ablate(self) -> bool:
        return not (self.odometry and self.goal and self.points)

    def out_for(self, variant: str) -> Path:
        return Path(self.out) if self.out else Path(f"runs/planner_{variant}")
