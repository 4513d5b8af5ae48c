"""The options of the implicit localizer's training, each with its default and help (no torch here).

:class:`TrainConfig` is stored in every checkpoint's metadata; :class:`RunOptions` says where a run
writes and reads. ``logogeo train localizer`` (``eval/train.py``) and ``python -m
localizers.implicit.train`` build their command lines from these fields
(:mod:`logogeo.dataclass_fields`): a field with a ``help`` is an option, named in kebab case.
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from localizers.implicit.data import DataConfig

__all__ = ["TrainConfig", "RunOptions", "RESUME_FREE", "resume_signature"]


def _opt(default: Any, help: str) -> Any:  # noqa: A002 - the metadata key the CLI builders read
    return field(default=default, metadata={"help": help})


@dataclass
class TrainConfig:
    """Options of a training run (stored in the checkpoint metadata)."""

    minutes: float = _opt(0.0, "An estimate, never a stop: with --steps, print the step count that fits in this "
                               "many minutes beside the run's estimated wall time; with --steps 0, the run is the "
                               "step count estimated to fit (measured on dry steps before the first one, fixed and "
                               "recorded in last.pt).")
    steps: int = _opt(17000, "The run's length in steps (batch --batch); the learning-rate schedule spans all of "
                             "them. 17000 steps of batch 16 are about 2 CPU-hours (stage 1 of logoplanner); 0: "
                             "estimate from --minutes.")
    batch: int = _opt(16, "Global batch size (split across torchrun processes).")
    lr: float = _opt(1.5e-3, "Peak learning rate (AdamW, linear warm-up then cosine down to 3 %).")
    weight_decay: float = _opt(0.05, "AdamW weight decay.")
    warmup: int = _opt(100, "Warm-up steps of the learning rate.")
    seed: int = _opt(0, "Seed of the initialisation and of the batch order.")
    points: bool = _opt(True, "Train the local/world point heads (--no-points: ablation).")
    goal: bool = _opt(True, "Train the goal head (--no-goal: ablation).")
    odometry: bool = _opt(True, "Train the chassis-odometry head (--no-odometry: ablation; the localizer then "
                                "derives the chassis motion from the camera poses).")
    point_weight: float = _opt(0.1, "Weight of the point losses.")
    goal_weight: float = _opt(0.1, "Weight of the goal loss.")
    turn_weight: float = _opt(2.0, "Draw training windows that end in a turn on the spot this much more often "
                                   "(1: uniform).")
    eval_every: int = _opt(200, "Validate every N steps.")
    eval_windows: int = _opt(192, "Held-out windows per validation.")
    checkpoint_every_s: float = _opt(60.0, "Write last.pt and model.safetensors every this many seconds.")
    threads: int = _opt(1, "torch CPU threads per process (1 is fastest on a shared 2-core machine).")
    device: str = _opt("auto", "auto (CUDA when available), cpu or cuda; bf16 autocast on CUDA.")
    model: dict[str, Any] = field(default_factory=dict, metadata={
        "help": "Model size: overrides of ModelConfig fields as JSON, e.g. '{\"dim\": 32, \"pairs\": 1}'."})
    data: DataConfig = field(default_factory=DataConfig)

    def __post_init__(self) -> None:
        if dataclasses.is_dataclass(self.model):  # a ModelConfig is kept as its fields
            self.model = asdict(self.model)  # type: ignore[arg-type]

    def model_config(self) -> Any:
        """The :class:`~localizers.implicit.model.ModelConfig` (imports torch)."""
        from localizers.implicit.model import ModelConfig

        return ModelConfig(**self.model)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


RESUME_FREE = ("minutes", "steps", "device", "threads", "checkpoint_every_s", "eval_every")
"""The :class:`TrainConfig` fields a resumed run may change (how it runs, not what it computes; ``steps``
changes the length from the resumed step on). Every other field must match ``last.pt``'s."""


def resume_signature(cfg: TrainConfig) -> dict[str, Any]:
    """The part of ``cfg`` that must match across a resume (everything but :data:`RESUME_FREE`)."""
    return {k: v for k, v in cfg.to_dict().items() if k not in RESUME_FREE}


@dataclass
class RunOptions:
    """Where a run writes and reads (not stored in the checkpoint)."""

    out: Path = _opt(Path("runs/implicit"), "Output folder: model.safetensors, last.pt (resume), metrics.jsonl, "
                                            "curves.png.")
    data_dir: Path | None = field(default=None, metadata={
        "help": "Cache folder of the rendered windows (default: $LOGOGEO_CACHE/implicit/<key>); built once.",
        "flag": "data"})
    resume: bool = _opt(True, "Resume from <out>/last.pt when present (a copied --out resumes on another machine; "
                              "the data digest and the config must match).")
    stop_at: int = _opt(0, "Stop this process at step N with last.pt written (0: run to --steps); a rerun with the "
                           "same --out goes on where it stopped: one run over several sessions or machines.")
    quiet: bool = _opt(False, "No progress bars.")
    ship: bool = _opt(False, "Copy the result over the checkpoint shipped in the package.")
