"""``logogeo train localizer|planner|reconstruction``: train the learned models (and, for the docs,
evaluate the implicit localizer).

The command functions are registered by ``eval.cli``. :data:`train_localizer` and
:data:`train_planner` are built from the config dataclasses (``localizers.implicit.train_config``,
``planners.train_config``; :func:`eval.dataclass_cli.dataclass_command`), so their options are
the same as those of ``python -m localizers.implicit.train`` and ``python -m planners.train``
(and ``torchrun ... -m ...``). torch is imported inside the commands only.
:func:`mounts` (``logogeo train mounts``) prints the three-mount evaluation; :func:`reconstruction` makes
``docs/figures/implicit_points.png`` (:func:`reconstruction_study`).

:func:`evaluate_implicit` is the study behind docs/implicit.md: held-out embedded sequences at
three mounts, the implicit localizer beside the classical ones, drift of the planar chassis
trajectory and of the camera trajectory (``logogeo.metrics.drift``), ATE, timing, the world-point
reconstruction error and a point-cloud figure.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from eval.dataclass_cli import dataclass_command
from localizers.implicit.train_config import RunOptions as LocalizerRunOptions
from localizers.implicit.train_config import TrainConfig as LocalizerTrainConfig
from planners.train_config import RunOptions as PlannerRunOptions
from planners.train_config import TrainConfig as PlannerTrainConfig

__all__ = ["train_localizer", "train_planner", "reconstruction", "validate", "mounts", "mount_summary",
           "evaluate_implicit", "reconstruction_study", "EVAL_MOUNTS", "EVAL_SEED"]

EVAL_SEED = 60_606
"""Run seed of the held-out evaluation sequences (training scenes use 50505, validation 50506)."""

EVAL_SPLITS: dict[str, tuple[int, int]] = {"test": (EVAL_SEED, 2), "val": (60_607, 4)}
"""The three-mount study's splits: name -> (run seed, scenes per family). ``test`` is the reported one (the
figures in docs/implicit.md, never used for a choice); ``val`` has its own scenes (run seed 60607) and twice
as many, for choices that concern the mounts (the training cache's val episodes are each at one drawn mount,
so they cannot show a cross-mount ratio)."""

EVAL_MOUNTS: dict[str, tuple[float, float]] = {"low": (0.25, 0.0), "mid": (0.75, 15.0), "high": (1.25, 30.0)}
"""Mount extremes and middle: name -> (height m, pitch degrees)."""


def _echo_result(res: dict[str, Any], t0: float) -> None:
    v = res["validation"]
    typer.echo(f"trained {res['step']} steps in {res['train_seconds'] / 60:.1f} min "
               f"(data {res['data_seconds']:.0f} s, total {(time.perf_counter() - t0) / 60:.1f} min): "
               + ", ".join(f"{k} {x:.4g}" for k, x in v.items() if isinstance(x, float)))
    typer.echo(f"weights: {Path(res['out']) / 'model.safetensors'}; curves: {Path(res['out']) / 'curves.png'}")
    if res.get("shipped"):
        typer.echo(f"shipped as {res['shipped']}")


def _train_localizer(cfg: LocalizerTrainConfig, opts: LocalizerRunOptions) -> None:
    """Train the implicit (learned) localizer on windows rendered in the embedded world.

    Resumable (rerun with the same --out), deterministic for a fixed --steps and --seed; run it with
    ``torchrun --nproc_per_node K -m localizers.implicit.train`` for data-parallel training.
    """
    from localizers.implicit.train import run

    t0 = time.perf_counter()
    _echo_result(run(cfg, opts), t0)


def _train_planner(cfg: PlannerTrainConfig, opts: PlannerRunOptions) -> None:
    """Train a learned planner (--variant diffusion|logoplanner) on expert episodes of the embedded world.

    Resumable (rerun with the same --out), seeded, data-parallel with
    ``torchrun --nproc_per_node K -m planners.train --variant ...``.
    """
    from planners.train import run

    t0 = time.perf_counter()
    _echo_result(run(cfg, opts, echo=typer.echo), t0)


train_localizer = dataclass_command(_train_localizer, LocalizerTrainConfig, LocalizerRunOptions)
train_planner = dataclass_command(_train_planner, PlannerTrainConfig, PlannerRunOptions)


def reconstruction(
    checkpoint: str = typer.Option("", help="Implicit checkpoint (default: the shipped one)."),
    data: Path = typer.Option(..., help="Window cache folder (built by `logogeo train localizer`; its "
                              "held-out split is used)."),
    out: Path = typer.Option(Path("docs/figures/implicit_points.png"), help="The figure to write."),
    windows: int = typer.Option(192, help="Held-out windows to measure."),
) -> None:
    """Held-out world-point error of the implicit model and the predicted-vs-true point-cloud figure
    (docs/figures/implicit_points.png)."""
    if not (data / "meta.json").exists():
        raise typer.BadParameter(f"{data} is not a window cache (no meta.json)")
    r = reconstruction_study(checkpoint, data, out, windows)
    typer.echo(", ".join(f"{k} {v:.4g}" for k, v in r.items()) + f"; figure: {out}")


def validate(
    checkpoints: str = typer.Option(..., "--checkpoints", "-c", help="Comma-separated implicit checkpoints "
                                    "(.safetensors; 'shipped' = the one in the package)."),
    data: Path = typer.Option(..., help="Window cache folder (built by `logogeo train localizer`); its "
                              "validation split is used, never test."),
    windows: int = typer.Option(192, min=1, help="Validation windows (evenly spaced, as a training run picks them)."),
) -> None:
    """Validation figures of implicit checkpoints on the same held-out windows, side by side: what a choice
    between checkpoints, variants or seeds reads (docs/implicit.md)."""
    from eval.options import split_names
    from eval.results import markdown_table
    from localizers.implicit.train import validate_checkpoint

    if not (data / "meta.json").exists():
        raise typer.BadParameter(f"{data} is not a window cache (no meta.json)", param_hint="--data")
    rows = []
    for name in split_names(checkpoints):
        path = "" if name == "shipped" else name
        if path and not Path(path).is_file():
            raise typer.BadParameter(f"no checkpoint file at {path}", param_hint="--checkpoints")
        rows.append({"checkpoint": name, **validate_checkpoint(path, data, windows)})
    typer.echo(markdown_table(rows, VALIDATE_COLUMNS))


VALIDATE_COLUMNS = [("checkpoint", "checkpoint", ""), ("val_loss", "val loss", ".4f"),
                    ("inc_trans_mm", "step error (mm)", ".2f"), ("inc_yaw_deg", "step yaw (deg)", ".3f"),
                    ("inc_scale_pct", "step scale (%)", ".2f"), ("window_trans_mm", "window (mm)", ".2f"),
                    ("mount_height_cm", "mount height (cm)", ".2f"), ("mount_pitch_deg", "mount pitch (deg)", ".2f"),
                    ("world_points_median_m", "points median (m)", ".3f"), ("goal_m", "goal (m)", ".3f")]
"""The columns of ``logogeo train validate``."""


def mounts(
    checkpoint: str = typer.Option("", help="Implicit backbone checkpoint, run with pose_head='regression' (default: "
                                   "the default implicit localizer, the solver head)."),
    out: Path = typer.Option(Path("runs/implicit_eval"), "--out", "-o", help="Output folder: rows.json, table.md "
                             "and the held-out sequences (generated once into out/sequences)."),
    localizers_: str = typer.Option("implicit,open3d-rgbd,kiss-icp,dead-reckoning", "--localizers", "-l",
                                    help="Comma-separated localizer names."),
    solver_weights: str = typer.Option("", help="The solver head's weights (.safetensors) for the implicit rows "
                                       "(default: the shipped ones); not with --checkpoint."),
    split: str = typer.Option("test", help="test (the reported sequences: 2 scenes per family, run seed 60606) or "
                              "val (for choices: 4 scenes per family, run seed 60607)."),
    scenes: int = typer.Option(0, min=0, help="Scenes per family (0: the split's). More scenes of a split hold its "
                               "fewer ones: scenes 0..N-1 of its run seed, the same sequences."),
) -> None:
    """The three-mount evaluation of the implicit localizer (docs/implicit.md): held-out embedded sequences at a
    low, middle and high mount, each localizer's chassis and camera drift, ATE and cost, and the low and high
    mounts' chassis drift as a ratio of the middle one's (the cross-mount bar)."""
    from eval.options import split_names
    from eval.results import markdown_table
    from logogeo.atomic import atomic_write

    names = tuple(split_names(localizers_))
    if not names:
        raise typer.BadParameter("--localizers is empty", param_hint="--localizers")
    if checkpoint and solver_weights:
        raise typer.BadParameter("--checkpoint runs the regression head, --solver-weights the solver head: give one",
                                 param_hint="--solver-weights")
    if split not in EVAL_SPLITS:
        raise typer.BadParameter(f"--split must be one of {', '.join(EVAL_SPLITS)}, got {split!r}",
                                 param_hint="--split")
    rows = evaluate_implicit(out, checkpoint, names, out / ("sequences" if split == "test" else f"sequences_{split}"),
                             {"solver_weights": solver_weights} if solver_weights else None, split=split,
                             scenes=scenes or None)
    table = markdown_table(mount_summary(rows), MOUNT_COLUMNS)
    atomic_write(out / "table.md", f"# Implicit localizer at three mounts ({split} split)\n\n" + table + "\n")
    typer.echo(table + f"\nrows: {out / 'rows.json'}, table: {out / 'table.md'}")


MOUNT_COLUMNS = [("localizer", "localizer", ""), ("mount", "mount", ""), ("sequences", "sequences", "d"),
                 ("failed", "failed", "d"), ("drift_pct", "drift (%)", ".2f"),
                 ("drift_deg_per_m", "drift (deg/m)", ".2f"), ("cam_drift_pct", "camera drift (%)", ".2f"),
                 ("cam_drift_deg_per_m", "camera (deg/m)", ".2f"), ("ate_m", "ATE (m)", ".3f"),
                 ("ms_per_frame", "ms/frame", ".1f"), ("ratio", "drift / mid", ".2f")]
"""The columns of :func:`mount_summary`'s table (means over a mount's sequences)."""


def mount_summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per localizer and mount (in :data:`EVAL_MOUNTS` order): the means of the rows' figures, the failed runs
    (a row with an ``error``: counted, never dropped silently) and the chassis drift over the middle mount's."""
    out: list[dict[str, Any]] = []
    for loc in dict.fromkeys(r["localizer"] for r in rows):
        mean: dict[str, dict[str, Any]] = {}
        for mount in EVAL_MOUNTS:
            rs = [r for r in rows if r["localizer"] == loc and r.get("mount") == mount]
            ok = [r for r in rs if "error" not in r]
            m: dict[str, Any] = {"localizer": loc, "mount": mount, "sequences": len(rs), "failed": len(rs) - len(ok)}
            for k in ("drift_pct", "drift_deg_per_m", "cam_drift_pct", "cam_drift_deg_per_m", "ate_m", "ms_per_frame"):
                v = [float(r[k]) for r in ok if r.get(k) is not None]
                m[k] = float(np.mean(v)) if v else None
            mean[mount] = m
        mid = mean.get("mid", {}).get("drift_pct")
        for m in mean.values():
            m["ratio"] = None if not mid or m["drift_pct"] is None else m["drift_pct"] / mid
            out.append(m)
    return out


# ----------------------------------------------------------------------------------- evaluation
def eval_sequences(folder: Path, scenes: int = 2, max_frames: int = 200,
                   seed: int = EVAL_SEED) -> dict[str, list[Path]]:
    """Held-out sequences per mount (same scenes and paths at every mount), generated once from run seed ``seed``.
    A folder generated from another seed is an error (its sidecars record the run seed)."""
    from logogeo.sim import generate
    from logogeo.sim.config import MountRange

    out: dict[str, list[Path]] = {}
    for name, (h, p) in EVAL_MOUNTS.items():
        paths: list[Path] = []
        for fam in ("home", "commercial"):
            mr = MountRange(height=(h, h), pitch=(math.radians(p), math.radians(p)))
            have = sorted((folder / name).glob(f"{fam}_s*"))
            if len(have) >= scenes:
                _check_run_seed(have[:scenes], seed)
                paths += have[:scenes]
                continue
            paths += generate(folder / name, family=fam, scenes=scenes, episodes=1, seed=seed, mount_range=mr,
                              previews=False, progress=False, max_frames=max_frames)
        out[name] = paths
    return out


def _check_run_seed(paths: list[Path], seed: int) -> None:
    """ValueError when a generated sequence's sidecar records another run seed than ``seed``."""
    for p in paths:
        side = Path(p) / "logogeo.json"
        if side.exists():
            got = json.loads(side.read_text()).get("extras", {}).get("generator", {}).get("seed")
            if got is not None and int(got) != seed:
                raise ValueError(f"{p} was generated from run seed {got}, not {seed}: another split's sequences; "
                                 "use another --out")


def run_localizer(name: str, seq_path: Path, out: Path | None = None, **config: Any) -> dict[str, Any]:
    """One localizer over one sequence through the drift engine (:func:`eval.drift_job.run_job`, frames fed
    without ground truth, the sequence's true mount given): ATE and drift of the camera and of the planar
    chassis trajectory, in this study's keys (``drift_pct``: the chassis RPE, ``cam_drift_pct``: the camera's).
    ``out``: where the trajectories go (default: a temporary folder)."""
    import tempfile

    from eval.drift_job import DriftJob, run_job

    seq = f"{Path(seq_path).parent.name}/{Path(seq_path).name}"
    job = DriftJob(str(seq_path), seq.replace("/", "__"), name, config=tuple(sorted(config.items())))
    with tempfile.TemporaryDirectory() as tmp:
        r = run_job(job, out if out is not None else tmp)
    return {"sequence": seq, "localizer": name, "frames": r["frames"], "path_m": r["path_length_m"],
            "ate_m": r["ate_rmse_m"], "ate_planar_m": r["ate_planar_m"],
            "drift_pct": r["rpe_planar_pct"], "drift_deg_per_m": r["rpe_planar_deg_per_m"],
            "cam_drift_pct": r["rpe_trans_pct"], "cam_drift_deg_per_m": r["rpe_rot_deg_per_m"],
            "ms_per_frame": r["ms_per_frame"], "lost": r["lost_frames"], "mount_est": r["mount_est"]}


def evaluate_implicit(out: Path = Path("runs/implicit_eval"), checkpoint: str = "",
                      localizer_names: tuple[str, ...] = ("implicit", "dead-reckoning", "open3d-rgbd", "kiss-icp"),
                      sequences: Path = Path("runs/implicit_eval/sequences"),
                      implicit: dict[str, Any] | None = None, split: str = "test",
                      scenes: int | None = None) -> list[dict[str, Any]]:
    """The docs/implicit.md study (see the module docstring); rows also go to ``out/rows.json``. ``implicit``:
    options of the implicit localizer (``checkpoint`` runs a backbone with ``pose_head="regression"``);
    ``split``: the sequences of :data:`EVAL_SPLITS` (each row records it); ``scenes``: per family, instead of the
    split's number."""
    import localizers

    out.mkdir(parents=True, exist_ok=True)
    seed, n = EVAL_SPLITS[split]
    seqs = eval_sequences(sequences, scenes=scenes or n, seed=seed)
    rows: list[dict[str, Any]] = []
    avail = set(localizers.available()) | {"implicit"}
    for mount, paths in seqs.items():
        for p in paths:
            for name in localizer_names:
                if name not in avail:
                    continue
                cfg = {}
                if name == "implicit":
                    cfg = dict(implicit or {}) | ({"checkpoint": checkpoint, "pose_head": "regression"}
                                                  if checkpoint else {})
                try:
                    r = run_localizer(name, p, **cfg)
                except Exception as exc:  # a failing classical backend is reported, not fatal
                    r = {"sequence": f"{mount}/{Path(p).name}", "localizer": name, "error": repr(exc)}
                r["mount"], r["split"] = mount, split
                rows.append(r)
                (out / "rows.json").write_text(json.dumps(rows, indent=1))
    return rows


def reconstruction_study(checkpoint: str, cache: Path, out_png: Path, windows: int = 192) -> dict[str, float]:
    """World-point error on held-out windows (median metres) and a predicted-vs-true point-cloud figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from localizers.implicit.checkpoint import load_model
    from localizers.implicit.data import WindowCache, make_batch

    model, _ = load_model(checkpoint or None)
    c = WindowCache(cache, model.config.window)
    st = c.windows(1)
    st = st[np.linspace(0, len(st) - 1, min(windows, len(st))).astype(int)]
    errs, rel = [], []
    with torch.inference_mode():
        for i in range(0, len(st), 32):
            b = make_batch(c, st[i:i + 32], rng=None)
            o = model(torch.from_numpy(b["rgb"]), torch.from_numpy(b["depth"]), torch.from_numpy(b["rays"]),
                      torch.from_numpy(b["goal_in"]))
            e = np.linalg.norm(o["world_points"].numpy() - b["world_points"], axis=-1)
            errs.append(e[b["valid"]])
            rng_ = np.linalg.norm(b["world_points"], axis=-1)[b["valid"]]
            rel.append(e[b["valid"]] / np.maximum(rng_, 0.1))
            if i == 0:
                first = (o["world_points"][0].numpy(), b["world_points"][0], b["valid"][0], b["rgb"][0])
    errs_a, rel_a = np.concatenate(errs), np.concatenate(rel)
    pred, true, valid, rgb = first
    fig = plt.figure(figsize=(11, 4.2))
    for k, (pts, title) in enumerate(((true, "true (unprojected depth)"), (pred, "predicted (world-point head)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        P = pts[valid]
        C = rgb[valid]
        s = slice(None, None, 2)
        ax.scatter(P[s, 1] * -1, P[s, 0], c=C[s], s=2)  # top-down: x forward up, y left to the left
        ax.set_xlabel("-y (m, right)")
        ax.set_ylabel("x (m, forward)")
        ax.set_title(f"{title}, last chassis frame, {model.config.window} frames")
        ax.set_aspect("equal")
    fig.suptitle(f"held-out window: median world-point error {np.median(errs_a):.3f} m")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return {"median_m": float(np.median(errs_a)), "mean_m": float(errs_a.mean()),
            "p90_m": float(np.percentile(errs_a, 90)), "median_rel": float(np.median(rel_a))}
