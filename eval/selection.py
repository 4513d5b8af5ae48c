"""Choosing one checkpoint among training runs by a rule on the val split (``logogeo train select``).

Several seeds (or variants) of a recipe are trained; each is run on the benchmark's **val** split
(``logogeo navigate ... --split val --config '{"<planner>": {"checkpoint": "<run>/model.safetensors"}}'``).
:func:`select` reads each run's val episodes and picks one by a rule fixed before the runs are compared:

- ``median`` (the default): the run whose val successes over all families are the median of the runs
  (the lower median for an even count), so the shipped model is a typical seed, not the luckiest one;
- ``best``: the most val successes (a choice among variants or hyper-parameters, still on val).

Ties are broken by the successes within 0.5 m, then by the run's position in the list (the earliest run with
the chosen figures). The spread of the
runs (mean and sample standard deviation of val SR per family, and of the offline val metrics of each run's
last validation) is reported beside the choice.

Guards, so that a test figure can never choose a model: every episode row must be of the ``val`` split, and
its weights digest must be the digest of the run's ``model.safetensors`` (a val folder of another checkpoint,
or a run retrained after its val, is refused with both digests named). A failed episode (an exception) is a
failure of its run, never a missing row.
"""

from __future__ import annotations

import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer

__all__ = ["Candidate", "load_candidate", "select", "spread_table", "plot_curves", "command", "RULES"]

RULES = ("median", "best")
_OFFLINE = ("val_diffusion", "val_critic", "val_ade_m", "val_fde_m", "val_critic_pick_label")


@dataclass(frozen=True)
class Candidate:
    """One training run and its val episodes.

    Attributes:
        run: the run folder (``model.safetensors``, ``metrics.jsonl``).
        val: the ``logogeo navigate --split val`` output folder of that run's checkpoint.
        digest: the 12-digit digest of ``run/model.safetensors`` (as in the episode rows' ``weights``).
        seed: the training seed from the checkpoint's metadata (None when it records none).
        steps: the run's step count from the metadata.
        successes: per family, ``(successes, episodes)`` under the val folder's success rule.
        successes_05: the same within 0.5 m.
        offline: the last validation line of ``metrics.jsonl`` (``val_*`` figures; empty without one).
        curve: every validation line of ``metrics.jsonl`` (for :func:`plot_curves`).
    """

    run: Path
    val: Path
    digest: str
    seed: int | None
    steps: int | None
    successes: dict[str, tuple[int, int]]
    successes_05: dict[str, tuple[int, int]]
    offline: dict[str, float] = field(default_factory=dict)
    curve: list[dict[str, float]] = field(default_factory=list)

    def total(self, within_05: bool = False) -> tuple[int, int]:
        """``(successes, episodes)`` over all families."""
        d = self.successes_05 if within_05 else self.successes
        return sum(s for s, _ in d.values()), sum(n for _, n in d.values())


def _episode_rows(val: Path) -> list[dict[str, Any]]:
    path = val / "episodes" / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no episode rows; run `logogeo navigate ... --split val --out {val}` first")
    rows = json.loads(path.read_text())
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{path}: holds no episode rows")
    return rows


def _metrics(run: Path) -> list[dict[str, float]]:
    path = run / "metrics.jsonl"
    if not path.is_file():
        return []
    lines = [json.loads(s) for s in path.read_text().splitlines() if s.strip()]
    return [d for d in lines if any(k.startswith("val_") for k in d)]


def load_candidate(run: str | Path, val: str | Path) -> Candidate:
    """Read one run and its val folder; ValueError when a row is not of the val split or not of this run's
    checkpoint, FileNotFoundError when either file is missing."""
    from logogeo.checkpoint import file_digest, read_metadata

    run, val = Path(run), Path(val)
    ckpt = run / "model.safetensors"
    if not ckpt.is_file():
        raise FileNotFoundError(f"{ckpt}: no checkpoint in the run folder {run}")
    digest = file_digest(ckpt)
    rows = _episode_rows(val)
    planners = {r.get("planner") for r in rows}
    if len(planners) != 1:
        raise ValueError(f"{val}: rows of {sorted(map(str, planners))}; a val folder for selection holds one planner")
    succ: dict[str, list[int]] = {}
    succ05: dict[str, list[int]] = {}
    for r in rows:
        if r.get("split") != "val":
            raise ValueError(f"{val}: an episode of split {r.get('split')!r}; a model is chosen on the val split only")
        got = str(r.get("weights") or "").rpartition(":")[2]
        if got != digest:
            raise ValueError(f"{val}: episodes of weights {got or 'none'}, but {ckpt} has digest {digest} "
                             "(a val run of another checkpoint, or the run changed after its val)")
        fam = str(r.get("family"))
        ok = bool(r.get("success")) and r.get("status", "ok") == "ok"
        ok05 = bool(r.get("success_05")) and r.get("status", "ok") == "ok"
        succ.setdefault(fam, []).append(int(ok))
        succ05.setdefault(fam, []).append(int(ok05))
    meta = read_metadata(ckpt)
    cfg = meta.get("train_config") if isinstance(meta.get("train_config"), dict) else {}
    summary = meta.get("summary") if isinstance(meta.get("summary"), dict) else {}
    seed = cfg.get("seed")
    steps = summary.get("step", cfg.get("steps"))
    curve = _metrics(run)
    offline = {k: float(curve[-1][k]) for k in _OFFLINE if curve and k in curve[-1]}
    return Candidate(run=run, val=val, digest=digest, seed=None if seed is None else int(seed),
                     steps=None if steps is None else int(steps),
                     successes={f: (sum(v), len(v)) for f, v in sorted(succ.items())},
                     successes_05={f: (sum(v), len(v)) for f, v in sorted(succ05.items())},
                     offline=offline, curve=curve)


def select(cands: list[Candidate], rule: str = "median") -> int:
    """The index of the chosen run under ``rule`` (see the module docstring)."""
    if rule not in RULES:
        raise ValueError(f"unknown rule {rule!r}; choose one of {', '.join(RULES)}")
    if not cands:
        raise ValueError("no runs to choose from")
    fams = {tuple(sorted(c.successes)) for c in cands}
    totals = {c.total()[1] for c in cands}
    if len(fams) != 1 or len(totals) != 1:
        raise ValueError("the runs' val folders hold different episodes (families or counts); "
                         "run every checkpoint on the same val episodes")
    keys = [(c.total()[0], c.total(True)[0]) for c in cands]
    ranked = sorted(keys)
    want = ranked[-1] if rule == "best" else ranked[(len(ranked) - 1) // 2]
    return keys.index(want)  # the earliest run with the chosen figures


def _pct(s: int, n: int) -> float:
    return 100.0 * s / n if n else math.nan


def _mean_sd(values: list[float], digits: int = 1) -> str:
    """``mean ± sample sd`` (the mean alone for one value, empty for none)."""
    if not values:
        return ""
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{statistics.fmean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def spread_table(cands: list[Candidate], chosen: int | None = None) -> str:
    """A markdown table: each run's val SR per family (exact interval), over all families, its offline val
    figures, and a last line with the mean ± sample sd over the runs."""
    from eval.nav_stats import proportion_ci

    fams = sorted({f for c in cands for f in c.successes})
    head = ["run", "seed", "steps"] + [f"val SR {f} (%)" for f in fams] + ["val SR all (%)", "SR@0.5m all (%)"]
    head += [k.removeprefix("val_") for k in _OFFLINE]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    cols: dict[str, list[float]] = {}
    for i, c in enumerate(cands):
        cells = [f"**{c.run}** (chosen)" if i == chosen else str(c.run), str(c.seed), str(c.steps)]
        for f in fams:
            s, n = c.successes.get(f, (0, 0))
            lo, hi = proportion_ci(s, n)
            cells.append(f"{_pct(s, n):.1f} [{100 * lo:.0f}, {100 * hi:.0f}] ({s}/{n})")
            cols.setdefault(f, []).append(_pct(s, n))
        for key, within in (("all", False), ("all05", True)):
            s, n = c.total(within)
            cells.append(f"{_pct(s, n):.1f} ({s}/{n})")
            cols.setdefault(key, []).append(_pct(s, n))
        for k in _OFFLINE:
            v = c.offline.get(k)
            cells.append("" if v is None else f"{v:.3f}")
            if v is not None:
                cols.setdefault(k, []).append(v)
        lines.append("| " + " | ".join(cells) + " |")
    last = ["mean ± sd", "", ""] + [_mean_sd(cols.get(f, [])) for f in fams]
    last += [_mean_sd(cols.get("all", [])), _mean_sd(cols.get("all05", []))]
    last += [_mean_sd(cols.get(k, []), 3) for k in _OFFLINE]
    lines.append("| " + " | ".join(last) + " |")
    return "\n".join(lines)


def plot_curves(cands: list[Candidate], path: str | Path) -> Path | None:
    """The runs' offline validation curves (diffusion loss, critic BCE, ADE) against steps, one line per run;
    None when no run has a ``metrics.jsonl``."""
    if not any(c.curve for c in cands):
        return None
    from eval.plots import _plt

    plt = _plt()
    keys = [k for k in ("val_diffusion", "val_critic", "val_ade_m") if any(k in d for c in cands for d in c.curve)]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.2), squeeze=False)
    for ax, k in zip(axes[0], keys):
        for c in cands:
            pts = [(d["step"], d[k]) for d in c.curve if k in d and "step" in d]
            if pts:
                ax.plot(*zip(*pts), label=f"{c.run.name} (seed {c.seed})")
        ax.set_xlabel("step")
        ax.set_title(k.removeprefix("val_"))
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def command(
    runs: list[Path] = typer.Argument(..., help="The training runs' folders (each with model.safetensors)."),
    val: list[Path] = typer.Option(..., "--val", help="Each run's `logogeo navigate --split val` folder, in the "
                                   "runs' order (repeat the option)."),
    rule: str = typer.Option("median", help="median (a typical seed) or best (the most val successes)."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Write selection.json, table.md and curves.png here."),
    ship: str = typer.Option("", help="Copy the chosen checkpoint to planners/checkpoints/<SHIP>.safetensors."),
) -> None:
    """Choose one of several training runs by a rule on their val episodes and print the runs' spread.

    Give the runs as arguments and each run's ``logogeo navigate --split val`` folder with ``--val``, in the
    same order. ``--rule median`` (default) ships a typical seed, ``--rule best`` the most val successes.
    ``--out DIR`` writes ``selection.json``, ``table.md`` and ``curves.png`` there; ``--ship VARIANT`` copies
    the chosen ``model.safetensors`` to ``planners/checkpoints/VARIANT.safetensors``.
    """
    import shutil

    from logogeo.atomic import atomic_write

    if len(runs) != len(val):
        raise typer.BadParameter(f"{len(runs)} runs but {len(val)} --val folders; give one val folder per run")
    cands = [load_candidate(r, v) for r, v in zip(runs, val)]
    i = select(cands, rule)
    table = spread_table(cands, chosen=i)
    typer.echo(f"rule `{rule}` on the val split: {cands[i].run} (seed {cands[i].seed}, weights {cands[i].digest})")
    typer.echo(table)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        summary = {"rule": rule, "chosen": str(cands[i].run), "digest": cands[i].digest,
                   "runs": [{"run": str(c.run), "val": str(c.val), "seed": c.seed, "digest": c.digest,
                             "successes": c.successes, "successes_05": c.successes_05, "offline": c.offline}
                            for c in cands]}
        atomic_write(out / "selection.json", json.dumps(summary, indent=1))
        atomic_write(out / "table.md", table + "\n")
        plot_curves(cands, out / "curves.png")
    if ship:
        from planners._learned import CHECKPOINTS

        dst = CHECKPOINTS / f"{ship}.safetensors"
        shutil.copyfile(cands[i].run / "model.safetensors", dst)
        typer.echo(f"shipped {cands[i].run / 'model.safetensors'} -> {dst}")

