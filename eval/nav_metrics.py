"""The navigation benchmark's rules and metrics: success, stuck, SPL; bootstrap intervals, summaries, tables.

Per episode: **success** when the true position is within ``success_radius`` of the goal;
**stuck** when the robot moved less than ``stuck_distance`` over ``stuck_window`` steps while
turning less than ``stuck_turn`` net, or moved less than ``stuck_distance`` over
``4 * stuck_window`` steps whatever it turned (:func:`stuck`); SPL is
``success * shortest / max(path length, shortest)``, where ``shortest`` is the grid geodesic length
of the shortest path from the start into the success disc (:func:`shortest_to_region`: the goal's own
geodesic would put every success at SPL 1, since episodes end on entering the disc).

Per planner × localizer × family (:func:`summarize`): SR and SPL with percentile-bootstrap 95 %
intervals (:func:`bootstrap_ci`), NE, PE, collisions and ms per step; :func:`table_one` renders the
LoGoPlanner paper's Table I and :func:`metrics_table` every metric.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.episodes import NO_LOCALIZER
from eval.results import markdown_table
from logogeo.lie.matrix import wrap_angle

if TYPE_CHECKING:
    from eval.closed_loop import NavSettings

__all__ = ["reached", "stuck", "shortest_to_region", "spl", "bootstrap_ci", "summarize", "COLUMNS",
           "pct_row", "table_one", "metrics_table"]


def reached(position: np.ndarray, goal: np.ndarray, radius: float) -> bool:
    """The success rule: the true position ``(x, y)`` is within ``radius`` metres of the goal."""
    return math.hypot(*(np.asarray(position)[:2] - goal)) <= radius


def stuck(poses: list[np.ndarray], s: NavSettings) -> bool:
    """The stuck rule of :class:`~eval.closed_loop.NavSettings` on the true poses ``(x, y, theta)`` so far."""
    n = s.stuck_window
    if len(poses) <= n:
        return False
    a, b = poses[-1 - n], poses[-1]
    if math.hypot(*(b[:2] - a[:2])) >= s.stuck_distance:
        return False
    turned = abs(wrap_angle(b[2] - a[2]))
    if turned < s.stuck_turn or s.stuck_turn <= 0:
        return True
    m = 4 * n
    if len(poses) <= m:
        return False
    P = np.asarray(poses[-1 - m:])
    return bool(np.hypot(*(P[:, :2] - P[0, :2]).T).max() < s.stuck_distance)


def shortest_to_region(scene: Any, ep: Any, radius: float) -> float:
    """Geodesic length (metres) of the shortest path from the start into the success disc round the goal."""
    from logogeo.sim import geodesic_from, navigation_grid

    grid = navigation_grid(scene)
    D = geodesic_from(grid, ep.start[:2])
    ny, nx = grid.shape
    xs = grid.origin[0] + (np.arange(nx) + 0.5) * grid.resolution
    ys = grid.origin[1] + (np.arange(ny) + 0.5) * grid.resolution
    inside = np.hypot(xs[None, :] - ep.goal[0], ys[:, None] - ep.goal[1]) <= radius
    d = D[inside & np.isfinite(D)]
    return float(d.min()) if len(d) else float(ep.geodesic)


def spl(success: bool, shortest: float, length: float) -> float:
    """Success weighted by path length: ``success * shortest / max(length, shortest)``."""
    return (shortest / max(length, shortest)) if success else 0.0


def bootstrap_ci(values: Sequence[float], n: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (``(nan, nan)`` when empty)."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n, len(v)))].mean(axis=1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def summarize(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per planner × localizer × family from episode rows (see the module docstring).

    A failure row (the episode raised: ``outcome`` "failed") counts against its method: it is an
    episode without success (SR and SPL 0) and shows in ``outcomes`` and ``failed``; it has no
    distance or timing, so NE, PE and ms per step are over the episodes that ran.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in episodes:
        groups.setdefault((r["planner"], r["localizer"], r["family"]), []).append(r)
    out = []
    for (p, loc, fam), rs in sorted(groups.items()):
        sr = [float(bool(r["success"])) for r in rs]
        spls = [float(r["spl"]) for r in rs]
        steps = sum(int(r.get("steps") or 0) for r in rs)
        nes = [r["ne_m"] for r in rs if r.get("ne_m") is not None]
        ms = sum((r.get("ms_per_step") or 0.0) * int(r.get("steps") or 0) for r in rs)
        lms = sum((r.get("loc_ms_per_step") or 0.0) * int(r.get("steps") or 0) for r in rs)
        pes = [r["pe_m"] for r in rs if r.get("pe_m") is not None]
        sr_lo, sr_hi = bootstrap_ci(sr)
        spl_lo, spl_hi = bootstrap_ci(spls)
        outcomes: dict[str, int] = {}
        for r in rs:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        out.append({
            "planner": p, "localizer": loc, "family": fam, "episodes": len(rs),
            "drift_pct": rs[0].get("drift_pct"),
            "sr": float(np.mean(sr)), "sr_lo": sr_lo, "sr_hi": sr_hi,
            "spl": float(np.mean(spls)), "spl_lo": spl_lo, "spl_hi": spl_hi,
            "ne_m": float(np.mean(nes)) if nes else None,
            "pe_m": float(np.mean(pes)) if pes else None,
            "collisions": int(sum(int(r.get("collisions") or 0) for r in rs)),
            "collision_episodes": int(sum(int(r.get("collisions") or 0) > 0 for r in rs)),
            "failed": int(sum(r.get("outcome") == "failed" for r in rs)),
            "ms_per_step": ms / steps if steps else None,
            "loc_ms_per_step": lms / steps if steps else None,
            "outcomes": ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
        })
    return out


COLUMNS: list[tuple[str, str, str]] = [
    ("planner", "planner", ""), ("localizer", "localizer", ""), ("family", "family", ""),
    ("episodes", "episodes", "d"), ("sr_pct", "SR (%)", ".1f"), ("sr_ci", "SR 95% CI", ""),
    ("spl_pct", "SPL (%)", ".1f"), ("spl_ci", "SPL 95% CI", ""), ("ne_m", "NE (m)", ".2f"),
    ("pe_m", "PE (m)", ".2f"), ("collisions", "collisions", "d"), ("ms_per_step", "ms/step", ".1f"),
    ("loc_ms_per_step", "loc ms/step", ".1f"), ("outcomes", "outcomes", ""),
]
"""The columns of the all-metrics table (:func:`metrics_table`)."""


def pct_row(r: dict[str, Any]) -> dict[str, Any]:
    """A summary row with SR and SPL (and their intervals) in percent, for :data:`COLUMNS`."""
    d = dict(r)
    d["sr_pct"] = 100 * r["sr"]
    d["spl_pct"] = 100 * r["spl"]
    d["sr_ci"] = f"[{100 * r['sr_lo']:.0f}, {100 * r['sr_hi']:.0f}]"
    d["spl_ci"] = f"[{100 * r['spl_lo']:.0f}, {100 * r['spl_hi']:.0f}]"
    return d


def metrics_table(summary: Sequence[dict[str, Any]]) -> str:
    """Every metric of the summary rows as a markdown table (:data:`COLUMNS`)."""
    return markdown_table([pct_row(r) for r in summary], COLUMNS)


def table_one(summary: Sequence[dict[str, Any]]) -> str:
    """The paper's Table I: planner rows, localization (oracle ✓ / estimated ×), Home and Commercial SR, SPL (%)."""
    by: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for r in summary:
        by.setdefault((r["planner"], r["localizer"]), {})[r["family"]] = r
    rows = []
    for (p, loc), fams in by.items():
        drift = next(iter(fams.values())).get("drift_pct")
        row: dict[str, Any] = {"method": p, "oracle": "✓" if loc == "oracle" else "×",
                               "localizer": "none (end to end)" if loc == NO_LOCALIZER else loc,
                               "_order": (-1.0 if drift is None else float(drift), loc)}
        for fam, tag in (("home", "home"), ("commercial", "comm")):
            r = fams.get(fam)
            for m in ("sr", "spl"):
                row[f"{tag}_{m}"] = None if r is None else \
                    f"{100 * r[m]:.1f} [{100 * r[m + '_lo']:.0f}, {100 * r[m + '_hi']:.0f}]"
        rows.append(row)
    rows.sort(key=lambda r: (r["method"], r["oracle"] != "✓", r.pop("_order")))
    cols = [("method", "Method", ""), ("oracle", "Oracle loc.", ""), ("localizer", "Localizer", ""),
            ("home_sr", "Home SR ↑ (%)", ""), ("home_spl", "Home SPL ↑ (%)", ""),
            ("comm_sr", "Commercial SR ↑ (%)", ""), ("comm_spl", "Commercial SPL ↑ (%)", "")]
    return markdown_table(rows, cols)
