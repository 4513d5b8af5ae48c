"""The pooled figures, table and plot of ``logogeo ablate`` (:mod:`eval.ablate`).

Per row (:func:`summarize_rows`), over the episodes of every training seed:

- ``sr`` with its exact Clopper-Pearson 95 % interval (:func:`eval.nav_metrics.proportion_ci`) over
  the pooled episodes (seeds x families x episodes), and the spread of the per-seed SR
  (``sr_seed_min`` / ``sr_seed_max``, and ``sr_per_seed``);
- ``spl`` and ``ne_m`` (navigation error, metres) with bootstrap 95 % intervals of the mean
  (:func:`eval.nav_metrics.bootstrap_ci`);
- ``d_sr`` against the ``full`` row on the same episodes: each episode of seed ``k`` is paired with
  the full row's seed-``k`` episode of the same family, scene, pair and run seed; the interval is
  the paired bootstrap of the mean difference (each pair -1, 0 or +1).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from eval.nav_metrics import PAIR_KEY, bootstrap_ci, proportion_ci

__all__ = ["summarize_rows", "markdown_table", "plot_rows", "write_report"]


def _key(seed: int, r: dict[str, Any]) -> tuple[Any, ...]:
    return (seed, *(r.get(k) for k in PAIR_KEY))


def _finite(values: Sequence[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def summarize_rows(rows: Sequence[Any], episodes_of: dict[tuple[str, int], list[dict[str, Any]]],
                   seeds: int) -> list[dict[str, Any]]:
    """One pooled row per table row (see the module docstring); ``rows`` are :class:`eval.ablate.Row`."""
    full = {_key(s, e): e for s in range(seeds) for e in episodes_of.get(("full", s), [])}
    out = []
    for row in rows:
        eps = [(s, e) for s in range(seeds) for e in episodes_of.get((row.name, s), [])]
        n = len(eps)
        k = sum(bool(e["success"]) for _, e in eps)
        lo, hi = proportion_ci(k, n)
        per_seed = []
        for s in range(seeds):
            es = episodes_of.get((row.name, s), [])
            per_seed.append(sum(bool(e["success"]) for e in es) / len(es) if es else math.nan)
        spl = [float(e.get("spl") or 0.0) for _, e in eps]
        ne = _finite([e.get("ne_m") for _, e in eps])
        d: dict[str, Any] = {"row": row.name, "what": row.what, "heads": row.heads, "model": row.model,
                             "seeds": seeds, "episodes": n, "successes": k, "sr": k / n if n else math.nan,
                             "sr_lo": lo, "sr_hi": hi, "sr_per_seed": per_seed,
                             "sr_seed_min": float(np.nanmin(per_seed)) if n else math.nan,
                             "sr_seed_max": float(np.nanmax(per_seed)) if n else math.nan,
                             "spl": float(np.mean(spl)) if spl else math.nan,
                             "ne_m": float(np.mean(ne)) if ne else math.nan}
        d["spl_lo"], d["spl_hi"] = bootstrap_ci(spl)
        d["ne_m_lo"], d["ne_m_hi"] = bootstrap_ci(ne)
        pairs = [(float(bool(e["success"])), float(bool(full[_key(s, e)]["success"])))
                 for s, e in eps if _key(s, e) in full]
        if row.name != "full" and pairs:
            a, b = [p[0] for p in pairs], [p[1] for p in pairs]
            d["d_sr"] = float(np.mean(a) - np.mean(b))
            d["d_sr_lo"], d["d_sr_hi"] = bootstrap_ci(a, paired=b)
            d["paired_episodes"] = len(pairs)
        else:
            d.update({"d_sr": None, "d_sr_lo": None, "d_sr_hi": None, "paired_episodes": len(pairs)})
        out.append(d)
    return out


def _pct(v: Any) -> str:
    return "-" if v is None or not math.isfinite(float(v)) else f"{100 * float(v):.0f}"


def _iv(lo: Any, hi: Any, scale: float = 100.0, fmt: str = ".0f") -> str:
    if lo is None or hi is None or not (math.isfinite(float(lo)) and math.isfinite(float(hi))):
        return ""
    return f" [{scale * float(lo):{fmt}}, {scale * float(hi):{fmt}}]"


def markdown_table(pooled: Sequence[dict[str, Any]]) -> str:
    """The table: SR (95 % Clopper-Pearson), per-seed SR range, SPL and NE (bootstrap), paired SR vs full."""
    head = ("| row | seeds | episodes | SR % [95 % CI] | per-seed SR % (min-max) | SPL % [95 % CI] | "
            "NE m [95 % CI] | SR - full, pp [95 % CI] |")
    lines = [head, "|" + "---|" * 8]
    for r in pooled:
        ne = "-" if not math.isfinite(r["ne_m"]) else f"{r['ne_m']:.2f}{_iv(r['ne_m_lo'], r['ne_m_hi'], 1.0, '.2f')}"
        d = "-" if r["d_sr"] is None else f"{100 * r['d_sr']:+.0f}{_iv(r['d_sr_lo'], r['d_sr_hi'])}"
        lines.append(f"| {r['row']} | {r['seeds']} | {r['episodes']} | {_pct(r['sr'])}{_iv(r['sr_lo'], r['sr_hi'])} "
                     f"| {_pct(r['sr_seed_min'])}-{_pct(r['sr_seed_max'])} | "
                     f"{_pct(r['spl'])}{_iv(r['spl_lo'], r['spl_hi'])} | {ne} | {d} |")
    return "\n".join(lines)


def plot_rows(pooled: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """``ablation.png``: SR per row with its 95 % interval, and each seed's SR as a dot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(pooled), 3.6))
    for i, r in enumerate(pooled):
        sr = 100 * np.nan_to_num(r["sr"])
        lo, hi = (100 * np.nan_to_num(r["sr_lo"]), 100 * np.nan_to_num(r["sr_hi"]))
        ax.bar(i, sr, color="tab:green" if r["row"] == "full" else "tab:blue", alpha=0.7)
        ax.errorbar(i, sr, yerr=[[max(sr - lo, 0)], [max(hi - sr, 0)]], color="k", capsize=4)
        seeds = [100 * v for v in r["sr_per_seed"] if math.isfinite(v)]
        ax.plot([i] * len(seeds), seeds, "o", color="k", ms=3)
    ax.set_xticks(range(len(pooled)), [r["row"] for r in pooled])
    ax.set_ylim(0, 100)
    ax.set_ylabel("success rate, % (95 % CI; dots: seeds)")
    ax.set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(table: str, pooled: Sequence[dict[str, Any]], out: Path, recipe: Any, *, episodes: int,
                 families: Sequence[str], sensor: str, seeds: int, seconds: float) -> tuple[dict[str, Path], str]:
    """Write ``table.md``, ``results.json`` and ``ablation.png`` into ``out``; returns ``(files, table text)``."""
    from logogeo.atomic import atomic_write

    paper = {"auxiliary": "Table II (auxiliary tasks)", "backbone": "Table III (backbones)"}[table]
    text = markdown_table(pooled)
    header = (f"# logogeo ablate {table}: the paper's {paper}\n\n"
              f"logoplanner end to end on the test split, {episodes} episodes per family ({', '.join(families)}) "
              f"and seed, sensor {sensor}, seeds 0-{seeds - 1}; stage 1 {recipe.backbone_steps} steps, stage 2 "
              f"{recipe.planner_steps} steps. SR interval: Clopper-Pearson over the pooled episodes; SPL, NE: "
              "bootstrap of the mean; SR - full: paired bootstrap on the same episodes (same seed).\n\n")
    rows_text = "\n".join(f"- **{r['row']}**: {r['what']}" for r in pooled)
    files = {"table": out / "table.md", "results": out / "results.json", "plot": out / "ablation.png"}
    atomic_write(files["table"], (header + text + "\n\n" + rows_text + "\n").encode())
    recipe_d = {k: (asdict(v) if hasattr(v, "__dataclass_fields__") else v) for k, v in vars(recipe).items()}
    doc = {"table": table, "paper": paper, "episodes_per_family": episodes, "families": list(families),
           "sensor": sensor, "seeds": seeds, "recipe": recipe_d, "seconds": round(seconds, 1), "rows": list(pooled)}
    atomic_write(files["results"], json.dumps(doc, indent=1, default=str).encode())
    plot_rows(pooled, files["plot"], f"logogeo ablate {table}: the paper's {paper}")
    return files, text
