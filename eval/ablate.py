"""``logogeo ablate auxiliary|backbone``: the LoGoPlanner paper's Tables II and III as commands.

Each table is a list of rows; a row is one way of training the geometry backbone (stage 1 of
``logoplanner``). For every row and training seed the command, top to bottom:

1. trains stage 1, the implicit backbone (:func:`localizers.implicit.train.train`, fixed
   ``--backbone-steps``), into ``<out>/<row>/seed<k>/stage1``;
2. trains stage 2, logoplanner's query encoders, diffusion head and critic on the frozen backbone
   (:func:`planners.train.train`, fixed ``--planner-steps``), into ``<out>/<row>/seed<k>/planner``;
3. runs logoplanner end to end (no external localizer) on the held-out test split
   (:func:`eval.navigate.run_navigation`) into ``<out>/<row>/seed<k>/navigate``;

then pools the seeds (:mod:`eval.ablate_report`) into ``<out>/table.md``, ``<out>/results.json``
and ``<out>/ablation.png``. Everything resumes: a stage whose checkpoint says it finished the
recipe's steps is not retrained (an unfinished one resumes from its ``last.pt``), navigation
resumes from its episode rows; a folder holding a run of another recipe is a usage error.

What the planner reads of the backbone (:mod:`planners.logoplanner`), i.e. how a switch can
reach the plan: the **pose features** of every window frame (the state queries), the last frame's
**point features** (the geometry queries, over a memory of the windows 0, 4 and 8 frames back) with
each patch's mean **world point** from the point head (their position embedding), and the
**odometry** (the chassis head; the camera head's relative pose for a ``no-odometry`` backbone;
the wheel odometry for a single-frame one) that moves the goal and the memory's points into the
current chassis frame. The goal head and its features are *not* read: ``no-goal`` reaches the
plan only through the shared trunk.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import typer

from eval.closed_loop import NavSettings
from eval.dataclass_cli import dataclass_command
from localizers.implicit.data import DataConfig as BackboneData
from logogeo.config import ConfigError
from logogeo.dataclass_fields import check_options, option
from logogeo.sim.sensor import DEFAULT_SENSOR

__all__ = ["Row", "TABLES", "Recipe", "Evaluation", "run_ablation", "ablate", "ablate_app", "FEATURES_HELP",
           "finished_run"]


@dataclass(frozen=True)
class Row:
    """One way of training the backbone: the implicit trainer's switches and ModelConfig overrides."""

    name: str
    what: str
    heads: dict[str, bool] = field(default_factory=dict)  # points / goal / odometry: False switches it off
    model: dict[str, Any] = field(default_factory=dict)  # ModelConfig overrides (window, depth_input)


_FULL = Row("full", "the full backbone: 4-frame RGB-D window, every auxiliary task")
TABLES: dict[str, tuple[Row, ...]] = {
    "auxiliary": (  # the paper's Table II
        _FULL,
        Row("no-odometry", "no chassis-odometry supervision: the planner's pose chain comes from the camera "
                           "head's relative pose", {"odometry": False}),
        Row("no-goal", "no goal supervision: the goal head is untrained (the planner never reads it; only the "
                       "shared trunk changes)", {"goal": False}),
        Row("no-points", "no local/world point supervision: the patch points the geometry tokens embed come "
                         "from an untrained head", {"points": False}),
    ),
    "backbone": (  # the paper's Table III
        Row("single-frame", "a single-frame RGB-D backbone (window 1): no motion cues and no learned odometry; "
                            "the planner chains the wheel odometry (frame.odometry)",
            {"odometry": False}, {"window": 1}),
        Row("rgb-only", "a 4-frame backbone without the metric depth prior: the depth input channels are zeroed "
                        "(depth still supervises the point heads)", {}, {"depth_input": False}),
        _FULL,
    ),
}
"""The rows of each table, in the order of the table."""

FEATURES_HELP = (
    "What logoplanner reads of the backbone: the pose features of every window frame (state queries), the last "
    "frame's point features (geometry queries, over the windows 0, 4 and 8 frames back) with each patch's mean "
    "world point from the point head, and the odometry (chassis head; camera head for no-odometry; wheel odometry "
    "for single-frame) that moves the goal and the memory into the current frame. The goal head is not read.")


@dataclass(frozen=True)
class Recipe:
    """Everything a row's training depends on besides the row itself (the fields with a help are options).

    ``backbone_data`` / ``planner_data``: the two trainers' data configs (None: their defaults, with
    ``planner_scenes`` training scenes for stage 2); ``backbone_model``: ModelConfig overrides of every
    row (a row's own overrides win).
    """

    backbone_steps: int = option(1200, "Stage-1 (backbone) training steps per row and seed.", min=1)
    planner_steps: int = option(3000, "Stage-2 (logoplanner) training steps per row and seed.", min=1)
    planner_scenes: int = option(40, "Training scenes of the stage-2 data.", min=1)
    backbone_model: dict[str, Any] = option(help="ModelConfig overrides of every row as JSON, e.g. '{\"dim\": 64}' "
                                            "(a row's own window/depth_input win).", default_factory=dict)
    backbone_data: Any = None
    planner_data: Any = None
    backbone_batch: int = 16
    planner_batch: int = 64
    device: str = option("auto", "Training device: auto (CUDA when available), cpu or cuda.",
                         choices=("auto", "cpu", "cuda"))
    threads: int = 1

    def __post_init__(self) -> None:
        check_options(self)


@dataclass(frozen=True)
class Evaluation:
    """How the rows are evaluated and where the run writes (the options of ``logogeo ablate`` besides the
    :class:`Recipe`'s); ``sensor`` and ``max_seconds`` are the closed loop's
    (:class:`eval.closed_loop.NavSettings`, which checks them)."""

    out: Path = option(Path("out/ablate"), "Output folder (resumable).", short="-o")
    seeds: int = option(3, "Training seeds per row (0 .. N-1).", min=1)
    episodes: int = option(40, "Test-split episodes per family and seed.", short="-n", min=1)
    families: tuple[str, ...] = option(("home", "commercial"), "Scene families.")
    sensor: str = option(NavSettings.sensor, f"Sensor and base profile of the evaluation ({DEFAULT_SENSOR} or "
                                             "clean).")
    max_seconds: float = option(NavSettings.max_seconds, "Timeout per episode, simulated seconds.")
    workers: int | None = option(None, "Navigation workers.", min=1, show_default="the CPUs")
    quiet: bool = option(False, "No progress bars.", switch=True)

    def __post_init__(self) -> None:
        from eval.options import check_nonempty

        check_options(self)  # seeds, episodes, workers
        check_nonempty(self.families, "--families", "scene family")


# ------------------------------------------------------------------------------------------ training
_RUN_ONLY = ("device", "threads", "minutes", "checkpoint_every_s")
"""Training options that do not change what a fixed-step run computes (beyond float rounding)."""


def _recipe_of(train_config: Any) -> Any:
    d = json.loads(json.dumps(train_config or {}, sort_keys=True, default=str))
    return {k: v for k, v in d.items() if k not in _RUN_ONLY}


def finished_run(model_file: Path, train_config: dict[str, Any], steps_key: Callable[[dict[str, Any]], int],
              steps: int) -> bool:
    """Whether ``model_file`` is a finished run of ``train_config``; ConfigError for another recipe's run."""
    from logogeo.checkpoint import read_metadata

    if not model_file.exists():
        return False
    meta = read_metadata(model_file)
    if _recipe_of(meta.get("train_config")) != _recipe_of(train_config):
        raise ConfigError(f"{model_file.parent} holds a run of another recipe (steps, seed, data or model differ): "
                          "choose another --out or delete that folder")
    return steps_key(meta) >= steps


def _stage1(row: Row, seed: int, r: Recipe, folder: Path, progress: bool) -> tuple[Path, bool]:
    """Train (or resume, or skip) the row's backbone; returns ``(model.safetensors, trained now)``."""
    from localizers.implicit.train_config import TrainConfig as BackboneConfig

    cfg = BackboneConfig(steps=r.backbone_steps, seed=seed, batch=r.backbone_batch, device=r.device,
                         threads=r.threads, warmup=min(100, max(1, r.backbone_steps // 10)),
                         model={**r.backbone_model, **row.model}, data=r.backbone_data or BackboneData(),
                         **{"points": True, "goal": True, "odometry": True, **row.heads})
    model = folder / "model.safetensors"
    if finished_run(model, cfg.to_dict(), lambda m: int(m.get("step", 0)), r.backbone_steps):
        return model, False
    from localizers.implicit.train import train

    train(cfg, folder, None, progress=progress)
    return model, True


def _stage2(row: Row, seed: int, r: Recipe, backbone: Path, folder: Path, progress: bool) -> tuple[Path, bool]:
    """Train (or resume, or skip) logoplanner's stage 2 on ``backbone``; returns ``(model.safetensors, trained)``."""
    from planners.train_config import DataConfig as PlannerData
    from planners.train_config import TrainConfig as PlannerConfig

    cfg = PlannerConfig(variant="logoplanner", steps=r.planner_steps, seed=seed, batch=r.planner_batch,
                        device=r.device, threads=r.threads, warmup=min(200, max(1, r.planner_steps // 10)),
                        data=r.planner_data or PlannerData(scenes=r.planner_scenes))
    model = folder / "model.safetensors"
    if finished_run(model, asdict(cfg), lambda m: int(m.get("summary", {}).get("step", 0)), r.planner_steps):
        return model, False
    from planners.train import train

    heads = {"points": True, "goal": True, "odometry": True, **row.heads}
    train(cfg, folder, folder / "data", backbone, heads, progress=progress)
    return model, True


def _check_models(rows: tuple[Row, ...], r: Recipe) -> None:
    """ConfigError, before anything runs, for ModelConfig overrides that do not make a model."""
    from localizers.implicit.model import ModelConfig

    for row in rows:
        try:
            ModelConfig(**{**r.backbone_model, **row.model})
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"--backbone-model {r.backbone_model}: row {row.name}: {exc}") from None


# ------------------------------------------------------------------------------------------ the run
def run_ablation(table: str, out: Path, *, recipe: Recipe | None = None, settings: Any = None, progress: bool = True,
                 echo: Callable[[str], Any] = print, **options: Any) -> dict[str, Any]:
    """:func:`ablate` with the :class:`Evaluation` of ``out`` and ``options`` (its other fields: ``seeds=1``,
    ``episodes=1``, ``families=("home",)``, ...); ``progress=False`` is ``quiet``."""
    return ablate(table, Evaluation(out=Path(out), quiet=not progress, **options), recipe or Recipe(), settings, echo)


def ablate(table: str, ev: Evaluation, recipe: Recipe, settings: Any = None,
           echo: Callable[[str], Any] = print) -> dict[str, Any]:
    """Train and evaluate every row of ``table`` for seeds ``0 .. ev.seeds-1`` (see the module docstring).

    ``settings`` (default: ``NavSettings`` with ``ev.max_seconds``) are the closed loop's, with ``ev.sensor``.
    Returns ``{"rows": the pooled rows, "table": markdown, "trained": [(row, seed, stage), ...] trained by
    this call, "files": {...}}``. ConfigError, before anything is written, for an unknown table, ModelConfig
    overrides that make no model, a bad ``--sensor`` or ``--max-seconds``; while running, for an ``out``
    that holds another recipe's runs.
    """
    from eval.ablate_report import summarize_rows, write_report
    from eval.options import output_folder

    if table not in TABLES:
        raise ConfigError(f"unknown ablation table {table!r}: choose one of {', '.join(TABLES)}")
    _check_models(TABLES[table], recipe)
    settings = replace(settings or NavSettings(max_seconds=ev.max_seconds), sensor=ev.sensor)  # checks both
    out = output_folder(ev.out)
    trained: list[tuple[str, int, str]] = []
    episodes_of: dict[tuple[str, int], list[dict[str, Any]]] = {}
    t0 = time.perf_counter()
    for row in TABLES[table]:
        for seed in range(ev.seeds):
            episodes_of[row.name, seed] = _row_seed(row, seed, ev, recipe, settings, out / row.name / f"seed{seed}",
                                                    trained, echo)
    pooled = summarize_rows(TABLES[table], episodes_of, ev.seeds)
    files, text = write_report(table, pooled, out, recipe, episodes=ev.episodes, families=ev.families,
                               sensor=ev.sensor, seeds=ev.seeds, seconds=time.perf_counter() - t0)
    return {"rows": pooled, "table": text, "trained": trained, "files": files}


def _row_seed(row: Row, seed: int, ev: Evaluation, r: Recipe, settings: Any, base: Path,
              trained: list[tuple[str, int, str]], echo: Callable[[str], Any]) -> list[dict[str, Any]]:
    """One row and seed: stage 1, stage 2 (each trained, resumed or skipped; ``trained`` gets what was trained
    now), then logoplanner's navigation; returns its episode rows."""
    from eval.engines import default_workers
    from eval.episodes import NO_LOCALIZER
    from eval.navigate import run_navigation

    progress = not ev.quiet
    echo(f"[{row.name} seed {seed}] stage 1: backbone, {r.backbone_steps} steps, heads "
         f"{ {**{'points': True, 'goal': True, 'odometry': True}, **row.heads} }, model {row.model or '{}'}")
    bb, did = _stage1(row, seed, r, base / "stage1", progress)
    if did:
        trained.append((row.name, seed, "stage1"))
    echo(f"[{row.name} seed {seed}] stage 2: logoplanner, {r.planner_steps} steps")
    planner, did = _stage2(row, seed, r, bb, base / "planner", progress)
    if did:
        trained.append((row.name, seed, "stage2"))
    echo(f"[{row.name} seed {seed}] navigation: {ev.episodes} episodes per family, {', '.join(ev.families)}, "
         f"sensor {ev.sensor}")
    rows, _ = run_navigation(["logoplanner"], [], base / "navigate", families=list(ev.families),
                             episodes=ev.episodes, split="test", settings=settings,
                             configs={"logoplanner": {"checkpoint": str(planner)}},
                             workers=ev.workers or default_workers(), gif=False, progress=progress)
    # logoplanner runs beside no localizer: its rows are labelled NO_LOCALIZER
    return [x for x in rows if x.get("planner") == "logoplanner" and x.get("localizer") == NO_LOCALIZER]


# ------------------------------------------------------------------------------------------ the commands
ablate_app = typer.Typer(help="The paper's ablations as commands: train each row's backbone and logoplanner, "
                              "evaluate them in closed loop, write the table.", no_args_is_help=True)

_RECIPE = (f"Recipe (the defaults): stage 1 {Recipe.backbone_steps} steps of batch {Recipe.backbone_batch} on the "
           f"implicit trainer's default data ({BackboneData.scenes} scenes, rendered once and shared by every row), "
           f"stage 2 {Recipe.planner_steps} steps of batch {Recipe.planner_batch} on {Recipe.planner_scenes} "
           "training scenes (rendered per row and seed: the backbone features differ), seeds "
           f"{', '.join(map(str, range(Evaluation.seeds)))}, then {Evaluation.episodes} test-split episodes per "
           f"family with the {Evaluation.sensor} sensor. At the shipped models' training speeds that is about 8 min "
           "(stage 1) + 6 min (stage 2) + 8 min (stage-2 data) of one CPU core per row and seed, before the "
           "navigation; half the shipped models' steps (2400 and 6000-8000).")


def _command(table: str, doc: str) -> Callable[..., None]:
    def command(ev: Evaluation, recipe: Recipe) -> None:
        res = ablate(table, ev, recipe, echo=typer.echo)
        typer.echo(res["table"])
        typer.echo("files: " + ", ".join(str(p) for p in res["files"].values()))

    command.__doc__ = f"{doc}\n\n{FEATURES_HELP}\n\n{_RECIPE}"
    return dataclass_command(command, Evaluation, Recipe, defaults={"out": Path(f"out/ablate/{table}")})


_ROWS = {t: "; ".join(f"{r.name}: {r.what}" for r in rows) for t, rows in TABLES.items()}
auxiliary = _command("auxiliary", "Table II: logoplanner with the backbone's auxiliary tasks switched off one at a "
                                  f"time. Rows: {_ROWS['auxiliary']}.")
backbone = _command("backbone", "Table III: logoplanner on other backbones. Rows: " + _ROWS["backbone"] + ".")
ablate_app.command("auxiliary", help=auxiliary.__doc__)(auxiliary)
ablate_app.command("backbone", help=backbone.__doc__)(backbone)
