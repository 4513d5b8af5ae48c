"""``logogeo train localizer|planner|reconstruction``: train the learned models (and, for the docs,
evaluate the implicit localizer).

The command functions are registered by ``eval.cli``. :data:`train_localizer` and
:data:`train_planner` are built from the config dataclasses (``localizers.implicit.train_config``,
``planners.train_config``; :func:`eval.dataclass_cli.dataclass_command`), so their options are
the same as those of ``python -m localizers.implicit.train`` and ``python -m planners.train``
(and ``torchrun ... -m ...``). torch is imported inside the commands only.
:func:`reconstruction` makes ``docs/figures/implicit_points.png`` (:func:`reconstruction_study`).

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

__all__ = ["train_localizer", "train_planner", "reconstruction", "evaluate_implicit", "reconstruction_study",
           "EVAL_MOUNTS", "EVAL_SEED"]

EVAL_SEED = 60_606
"""Run seed of the held-out evaluation sequences (training scenes use 50505, validation 50506)."""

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


# ----------------------------------------------------------------------------------- evaluation
def eval_sequences(folder: Path, scenes: int = 2, max_frames: int = 200) -> dict[str, list[Path]]:
    """Held-out sequences per mount (same scenes and paths at every mount), generated once."""
    from logogeo.sim import generate
    from logogeo.sim.config import MountRange

    out: dict[str, list[Path]] = {}
    for name, (h, p) in EVAL_MOUNTS.items():
        paths: list[Path] = []
        for fam in ("home", "commercial"):
            mr = MountRange(height=(h, h), pitch=(math.radians(p), math.radians(p)))
            have = sorted((folder / name).glob(f"{fam}_s*"))
            if len(have) >= scenes:
                paths += have[:scenes]
                continue
            paths += generate(folder / name, family=fam, scenes=scenes, episodes=1, seed=EVAL_SEED, mount_range=mr,
                              previews=False, progress=False, max_frames=max_frames)
        out[name] = paths
    return out


def _ate(gt: Any, est: Any) -> float | None:
    """SE3-aligned ATE RMSE; None where the alignment is degenerate (a straight path leaves the roll
    about it unobservable), so that the drift figures of such a sequence are still reported."""
    from logogeo import metrics
    from logogeo.trajectory import AlignmentError

    try:
        return metrics.ate(gt, est, align="se3", associate=False).rmse
    except AlignmentError:
        return None


def run_localizer(name: str, seq_path: Path, **config: Any) -> dict[str, Any]:
    """One localizer over one sequence: ATE and drift of the camera and of the planar chassis trajectory."""
    import localizers
    from localizers.base import register
    from logogeo import SE2, SE3, Trajectory, metrics, read_sequence

    register("implicit", "localizers.implicit:ImplicitLocalizer", ("torch", "safetensors"))
    seq = read_sequence(seq_path)
    loc = localizers.create(name, **config)
    loc.reset(seq.camera, seq.mount)
    ts, est_c, gt_c, est_p, secs, lost = [], [], [], [], [], 0
    for fr in seq:
        e = loc.update(fr)
        secs.append(e.seconds)
        lost += int(e.status.name == "LOST")
        ts.append(fr.timestamp)
        est_c.append(e.T_world_cam)
        gt_c.append(fr.T_world_cam)
        est_p.append(e.planar if e.planar is not None else seq.mount.planar_from_camera(e.T_world_cam))
    t = np.asarray(ts)
    gt = Trajectory(t, SE3.stack(gt_c))
    est = Trajectory(t, SE3.stack(est_c))
    gtp = Trajectory(t, seq.mount.base_from_camera(gt.poses).to_planar())
    estp = Trajectory(t, SE2.stack(est_p))
    dc = metrics.drift(gt, est, 1.0, associate=False)
    dp = metrics.drift(gtp, estp, 1.0, associate=False)
    return {"sequence": f"{Path(seq_path).parent.name}/{Path(seq_path).name}", "localizer": name, "frames": len(t),
            "path_m": gt.path_length(),
            "ate_m": _ate(gt, est),
            "ate_planar_m": _ate(gtp, estp),
            "drift_pct": dp.trans_pct, "drift_deg_per_m": dp.rot_deg_per_m,
            "cam_drift_pct": dc.trans_pct, "cam_drift_deg_per_m": dc.rot_deg_per_m,
            "ms_per_frame": 1000 * float(np.mean(secs[1:] if len(secs) > 1 else secs)), "lost": lost,
            "mount_est": None if getattr(loc, "mount", None) is None else
            [float(loc.mount.height), float(math.degrees(loc.mount.pitch))]}


def evaluate_implicit(out: Path = Path("runs/implicit_eval"), checkpoint: str = "",
                      localizer_names: tuple[str, ...] = ("implicit", "dead-reckoning", "open3d-rgbd", "kiss-icp"),
                      sequences: Path = Path("runs/implicit_eval/sequences")) -> list[dict[str, Any]]:
    """The docs/implicit.md study (see the module docstring); rows also go to ``out/rows.json``."""
    import localizers

    out.mkdir(parents=True, exist_ok=True)
    seqs = eval_sequences(sequences)
    rows: list[dict[str, Any]] = []
    avail = set(localizers.available()) | {"implicit"}
    for mount, paths in seqs.items():
        for p in paths:
            for name in localizer_names:
                if name not in avail:
                    continue
                cfg = {"checkpoint": checkpoint} if name == "implicit" and checkpoint else {}
                try:
                    r = run_localizer(name, p, **cfg)
                except Exception as exc:  # a failing classical backend is reported, not fatal
                    r = {"sequence": f"{mount}/{Path(p).name}", "localizer": name, "error": repr(exc)}
                r["mount"] = mount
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
