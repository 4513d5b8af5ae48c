"""``logogeo train scaling``: what more data, a larger model and more steps buy the implicit backbone.

Each point of the grid trains the implicit backbone (:func:`localizers.implicit.train.train`) for
the same fixed number of steps and seed, with everything else at the trainer's defaults:

- **data**: training scenes ``--scenes`` (default 9, 18, 36) at the default model (``dim`` 128);
- **model**: token width ``--dims`` (default 64, 128, 192) on 36 scenes (the point shared with the
  data axis is trained once);
- **steps**: the validation curve of every run (``metrics.jsonl``, every ``--eval-every`` steps);
- **seeds**: the default point (36 scenes, dim 128) again for seeds ``1 .. --seeds - 1``, and the
  spread (min - max) of every figure over the seeds.

Figures per run, all on data no run trained on: the held-out validation loss and per-step odometry
error (``inc_scale_pct``: the error of the last window step in percent of the step's length, from
the trainer's validation on its held-out scenes, seed 50506), and the chassis drift (RPE over 1 m,
percent) of the implicit localizer with that checkpoint on the held-out evaluation sequences of
docs/implicit.md at the middle mount (0.75 m, 15 deg; seed 60606, two home and two commercial
sequences), and at the low mount (0.25 m, 0 deg) with the ratio low / mid (the cross-mount
figure of docs/implicit.md). Writes ``<out>/scaling.json``, ``<out>/table.md`` and ``<out>/scaling.png``; each run's
folder is the trainer's (it resumes; a finished run is not retrained).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from logogeo.config import ConfigError

__all__ = ["run_scaling", "scaling_command"]


def _runs(scenes: list[int], dims: list[int], seeds: int = 1) -> list[tuple[str, int, int, int]]:
    """``(name, scenes, dim, seed)`` of every grid point (seed 0), the shared point once, then the
    default point (36 scenes, dim 128) again for seeds ``1 .. seeds-1``."""
    out = [(f"scenes{s}_dim128", s, 128, 0) for s in scenes]
    out += [(f"scenes36_dim{d}", 36, d, 0) for d in dims if (f"scenes36_dim{d}", 36, d, 0) not in out]
    out += [(f"scenes36_dim128_seed{k}", 36, 128, k) for k in range(1, seeds)]
    return out


def _params(model_file: Path) -> int:
    from safetensors import safe_open

    with safe_open(str(model_file), "np") as f:
        return int(sum(np.prod(f.get_slice(k).get_shape()) for k in f.keys()))


def run_scaling(out: Path, *, scenes: list[int], dims: list[int], steps: int, eval_every: int = 100,
                seeds: int = 1, device: str = "auto", progress: bool = True, batch: int = 16,
                model: dict[str, Any] | None = None, data: dict[str, Any] | None = None,
                eval_scenes: int = 2, eval_frames: int = 200) -> list[dict[str, Any]]:
    """Train every grid point (see the module docstring) and write the table and the plot; returns the rows.

    ``model`` / ``data``: ModelConfig / DataConfig overrides of every run besides its ``dim`` / ``scenes``;
    ``eval_scenes`` / ``eval_frames``: held-out evaluation sequences per family and their length (the
    tests shrink these; the docs' figures use the defaults).
    """
    from eval.ablate import finished_run
    from eval.train import eval_sequences, run_localizer
    from localizers.implicit.data import DataConfig
    from localizers.implicit.train import train
    from localizers.implicit.train_config import TrainConfig
    from logogeo.atomic import atomic_write as write_text

    if steps < 1 or eval_every < 1 or seeds < 1 or not scenes or not dims or min(scenes + dims) < 1:
        raise ConfigError("--steps, --eval-every, --seeds, --scenes and --dims must be positive (and non-empty)")
    out.mkdir(parents=True, exist_ok=True)
    seqs = eval_sequences(out / "sequences", scenes=eval_scenes, max_frames=eval_frames)
    rows: list[dict[str, Any]] = []
    for name, n_scenes, dim, seed in _runs(scenes, dims, seeds):
        folder = out / name
        cfg = TrainConfig(steps=steps, seed=seed, device=device, warmup=min(100, max(1, steps // 10)), batch=batch,
                          eval_every=eval_every, model={**(model or {}), "dim": dim},
                          data=DataConfig(**{**(data or {}), "scenes": n_scenes}))
        t0 = time.perf_counter()
        typer.echo(f"[{name}] {steps} steps, {n_scenes} training scenes, dim {dim}")
        if not finished_run(folder / "model.safetensors", cfg.to_dict(), lambda m: int(m.get("step", 0)), steps):
            train(cfg, folder, None, progress=progress)
        curve = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
        ck = str(folder / "model.safetensors")
        drift = [run_localizer("implicit", p, checkpoint=ck, pose_head="regression") for p in seqs["mid"]]
        low = [run_localizer("implicit", p, checkpoint=ck, pose_head="regression") for p in seqs["low"]]
        last = curve[-1]
        mid_pct = float(np.mean([d["drift_pct"] for d in drift]))
        low_pct = float(np.mean([d["drift_pct"] for d in low]))
        rows.append({"run": name, "scenes": n_scenes, "dim": dim, "seed": seed,
                     "params": _params(folder / "model.safetensors"),
                     "steps": steps, "val_loss": last["val_loss"], "inc_scale_pct": last["inc_scale_pct"],
                     "drift_pct": mid_pct, "drift_pct_each": [d["drift_pct"] for d in drift],
                     "low_drift_pct": low_pct, "cross_mount": low_pct / mid_pct if mid_pct > 0 else float("nan"),
                     "curve": [{k: c[k] for k in ("step", "val_loss", "inc_scale_pct")} for c in curve],
                     "seconds": time.perf_counter() - t0})
        write_text(out / "scaling.json", json.dumps(rows, indent=1))
    write_text(out / "table.md", _table(rows, steps, batch))
    _plot(rows, out / "scaling.png")
    return rows


def _table(rows: list[dict[str, Any]], steps: int, batch: int) -> str:
    lines = [f"Implicit backbone scaling: {steps} steps of batch {batch}, one run per point (seed 0; the default "
             "point also for the other seeds).", "",
             "| run | training scenes | dim | seed | parameters | held-out val loss | held-out step error (%) "
             "| drift, mid mount (%) | drift, low mount (%) | low / mid |", "|---" + "|---:" * 9 + "|"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['scenes']} | {r['dim']} | {r['seed']} | {r['params'] / 1e6:.2f} M "
                     f"| {r['val_loss']:.3f} | {r['inc_scale_pct']:.1f} | {r['drift_pct']:.2f} "
                     f"| {r['low_drift_pct']:.2f} | {r['cross_mount']:.2f}x |")
    same = [r for r in rows if r["scenes"] == 36 and r["dim"] == 128]
    if len(same) > 1:
        lines += ["", f"Spread over the {len(same)} seeds of the default point (min - max):"]
        for key, label in (("val_loss", "held-out val loss"), ("inc_scale_pct", "held-out step error (%)"),
                           ("drift_pct", "drift, mid mount (%)"), ("cross_mount", "low / mid")):
            v = [r[key] for r in same]
            lines.append(f"- {label}: {min(v):.3f} - {max(v):.3f} (median {float(np.median(v)):.3f})")
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for r in rows:
        c = r["curve"]
        ax[0].plot([x["step"] for x in c], [x["val_loss"] for x in c], marker="o", ms=3, label=r["run"])
    ax[0].set(xlabel="training step", ylabel="held-out validation loss", title="steps")
    ax[0].legend(fontsize=7)
    for k, (key, label) in enumerate((("scenes", "training scenes (dim 128)"), ("params", "parameters (36 scenes)"))):
        sel = [r for r in rows if r["seed"] == 0 and (r["dim"] == 128 if key == "scenes" else r["scenes"] == 36)]
        sel.sort(key=lambda r: r[key])
        a = ax[k + 1]
        a.plot([r[key] for r in sel], [r["val_loss"] for r in sel], "o-", label="val loss")
        b = a.twinx()
        b.plot([r[key] for r in sel], [r["drift_pct"] for r in sel], "s--", color="C3", label="drift (%)")
        seeds = [r for r in rows if r["scenes"] == 36 and r["dim"] == 128]
        if len(seeds) > 1:  # the seed spread of the default point, for scale
            x0 = seeds[0][key]
            a.vlines(x0, min(r["val_loss"] for r in seeds), max(r["val_loss"] for r in seeds), color="C0", lw=6,
                     alpha=0.3, label=f"{len(seeds)} seeds (min-max)")
            b.vlines(x0 * 1.04, min(r["drift_pct"] for r in seeds), max(r["drift_pct"] for r in seeds), color="C3",
                     lw=6, alpha=0.3)
            a.legend(fontsize=7, loc="upper center")
        a.set(xlabel=label, ylabel="held-out validation loss", xscale="log")
        b.set_ylabel("drift on held-out sequences (%)", color="C3")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ints(text: str, what: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{what} must be comma-separated integers, got {text!r}") from None


def scaling_command(
        out: Path = typer.Option(Path("out/scaling"), "--out", "-o", help="Output folder (resumable)."),
        scenes: str = typer.Option("9,18,36", help="Training scene counts of the data axis (dim 128)."),
        dims: str = typer.Option("64,128,192", help="Token widths of the model axis (36 scenes)."),
        steps: int = typer.Option(800, min=1, help="Fixed training steps of every run."),
        eval_every: int = typer.Option(100, min=1, help="Validation every N steps (the steps axis)."),
        seeds: int = typer.Option(1, min=1, help="Seeds of the default point (36 scenes, dim 128): 0 .. N-1."),
        device: str = typer.Option("auto", help="Training device: auto (CUDA when available), cpu or cuda."),
        quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Scaling of the implicit backbone: held-out loss, step error and drift against training data,
    model size and steps (one fixed-step run per point; writes table.md, scaling.json, scaling.png)."""
    rows = run_scaling(out, scenes=_ints(scenes, "--scenes"), dims=_ints(dims, "--dims"), steps=steps,
                       eval_every=eval_every, seeds=seeds, device=device, progress=not quiet)
    typer.echo((out / "table.md").read_text())
    typer.echo(f"{len(rows)} runs; files: {out / 'scaling.json'}, {out / 'scaling.png'}")
