"""The navigation benchmark's statistics for its design: episodes clustered in scenes, many comparisons, nested runs.

The benchmark's episodes come as S scenes x P start-goal pairs per family, so episodes of one scene share its
layout and are not independent draws. The intervals of :mod:`eval.nav_metrics` therefore come from a **cluster
bootstrap by scene** (:func:`cluster_bootstrap`; Davison & Hinkley 1997, "Bootstrap Methods and their
Application", section 3.8; Field & Welsh 2007, "Bootstrapping clustered data", JRSS B 69(3)): a resample draws
the scenes with replacement (within each stratum, the family) and keeps every episode of a drawn scene; the
statistic is the mean over the resampled episodes (total over count, so scenes of unequal size weigh by their
episodes). A scene is ``(family, split, seed, scene)`` (:data:`CLUSTER_KEY`): the same index under another run
seed or split is another scene (:func:`eval.episodes.split_scene_seed`).

- The interval is the percentile interval of ``n`` resamples (seed 0), and the two-sided p-value of "mean = 0"
  comes from the same resamples: ``p = min(1, 2 min(1 + #{t* <= 0}, 1 + #{t* >= 0}) / (n + 1))`` (the usual
  +1 correction; Davison & Hinkley 1997, section 4.4), so the unadjusted p is below 0.05 about where 0 leaves
  the 95 % interval.
- Deterministic: the scenes are put in a canonical order and each scene's total is an exactly rounded sum
  (``math.fsum``), so the interval and p do not depend on the order the rows arrive in.
- Degenerate samples: none: ``nan``; all values equal: the value itself (p 1 when it is 0, else the smallest
  p); fewer than two scenes with varying values: ``nan`` (one scene says nothing about the spread between
  scenes).
- With every episode its own scene the cluster bootstrap is the ordinary (episode) bootstrap.

:func:`bootstrap_ci` is the episode bootstrap (``scipy.stats.bootstrap`` BCa) for callers without scenes;
:func:`proportion_ci` the exact Clopper-Pearson interval of SR, which treats the episodes as independent.

**Multiplicity** (:func:`holm`): Holm's step-down Bonferroni correction (Holm 1979, "A simple sequentially
rejective multiple test procedure", Scand. J. Statist. 6(2)) over a table's family of tests; it controls the
family-wise error rate under any dependence between the tests.

**Nested runs** (:func:`nesting_note`, :func:`new_episodes`): a run at higher power that repeats the episodes of
an earlier run is not new evidence for them; the report states the nesting, or reports the new episodes apart.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Hashable, Sequence
from typing import Any, NamedTuple

import numpy as np

__all__ = ["CLUSTER_KEY", "EPISODE_ID", "Boot", "cluster_of", "cluster_bootstrap", "bootstrap_ci", "proportion_ci",
           "holm", "new_episodes", "nesting_note"]

CLUSTER_KEY = ("family", "split", "seed", "scene")
"""The fields of a row that name its scene, the cluster of the bootstrap."""

EPISODE_ID = ("planner", "localizer", "family", "scene", "pair", "seed", "split")
"""The fields that make two rows of two runs the same episode (for :func:`nesting_note`)."""


class Boot(NamedTuple):
    """A cluster-bootstrap result: the mean, its percentile interval, the two-sided p of "mean = 0", the scenes."""

    mean: float
    lo: float
    hi: float
    p: float
    clusters: int


def cluster_of(row: dict[str, Any]) -> tuple[Any, ...]:
    """The scene of an episode row (:data:`CLUSTER_KEY`)."""
    return tuple(row.get(k) for k in CLUSTER_KEY)


def _canon(key: Any) -> Any:
    """A total order over cluster labels of mixed types (ints, strings, None, tuples of them)."""
    if isinstance(key, tuple):
        return tuple(_canon(k) for k in key)
    if isinstance(key, (bool, int, float, np.integer, np.floating)) and not isinstance(key, bool):
        return (1, float(key), "")
    return (0 if key is None else 2, 0.0, repr(key))


def cluster_bootstrap(values: Sequence[float], clusters: Sequence[Hashable], n: int = 2000, level: float = 0.95,
                      seed: int = 0, strata: Sequence[Hashable] | None = None) -> Boot:
    """The cluster bootstrap (module docstring) of the mean of ``values``, episode ``i`` in cluster ``clusters[i]``
    (and stratum ``strata[i]``: clusters are resampled within their stratum, each stratum keeping its number of
    clusters; a cluster belongs to one stratum). Non-finite values are left out. For a paired difference pass the
    per-episode differences and the scenes of the pairs."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) != len(clusters) or (strata is not None and len(strata) != len(v)):
        raise ValueError("values, clusters and strata must have one entry per episode")
    keep = np.isfinite(v)
    labels = [(None if strata is None else strata[i], clusters[i]) for i in range(len(v)) if keep[i]]
    v = v[keep]
    if len(v) == 0:
        return Boot(math.nan, math.nan, math.nan, math.nan, 0)
    members: dict[Any, list[float]] = {}
    for lab, x in zip(labels, v.tolist()):
        members.setdefault(lab, []).append(x)
    order = sorted(members, key=_canon)
    sums = np.array([math.fsum(members[c]) for c in order])
    counts = np.array([len(members[c]) for c in order], dtype=np.float64)
    m = math.fsum(sums) / counts.sum()
    if np.ptp(v) <= 1e-12 * max(1.0, abs(m)):  # no spread at all: the value itself
        p = 1.0 if m == 0 else (2.0 / (n + 1) if len(order) > 1 else math.nan)
        return Boot(m, m, m, p, len(order))
    if len(order) < 2:
        return Boot(m, math.nan, math.nan, math.nan, 1)
    rng = np.random.default_rng(seed)
    groups: dict[Any, list[int]] = {}
    for j, (s, _) in enumerate(order):
        groups.setdefault(s, []).append(j)
    picks = [np.asarray(ix)[rng.integers(0, len(ix), size=(n, len(ix)))]
             for _, ix in sorted(groups.items(), key=lambda kv: _canon(kv[0]))]
    idx = np.concatenate(picks, axis=1)
    t = sums[idx].sum(axis=1) / counts[idx].sum(axis=1)
    lo, hi = (float(q) for q in np.quantile(t, [(1 - level) / 2, (1 + level) / 2]))
    tol = 1e-12 * max(1.0, abs(m))
    p = min(1.0, 2.0 * min(1 + int(np.sum(t <= tol)), 1 + int(np.sum(t >= -tol))) / (n + 1))
    return Boot(m, lo, hi, p, len(order))


def proportion_ci(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a binomial proportion (``(nan, nan)`` for ``n = 0``); 6/6: [0.54, 1].

    It treats the ``n`` episodes as independent trials; episodes of one scene are not, so the summary reports a
    cluster-bootstrap interval of SR beside it (:func:`cluster_bootstrap`)."""
    from scipy.stats import binomtest

    if n <= 0:
        return (math.nan, math.nan)
    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=level, method="exact")
    return float(ci.low), float(ci.high)


def bootstrap_ci(values: Sequence[float], n: int = 2000, level: float = 0.95, seed: int = 0,
                 paired: Sequence[float] | None = None) -> tuple[float, float]:
    """The *episode* bootstrap, for callers without scenes: ``scipy.stats.bootstrap`` BCa interval of the mean of
    ``values`` (of the mean of ``values - paired``, resampled in pairs, when ``paired`` is given), treating the
    episodes as independent; the benchmark's summaries use :func:`cluster_bootstrap` instead. Fixed seed, and the
    same interval whatever order the values (or pairs) come in. ``(nan, nan)`` when empty; a degenerate sample
    (one value, or all equal) gives ``(value, value)`` without warnings."""
    from scipy.stats import bootstrap

    v = np.asarray(values, dtype=np.float64)
    if paired is not None:
        v = v - np.asarray(paired, dtype=np.float64)
    v = np.sort(v[np.isfinite(v)])  # the mean does not see the order; the resamples then do not either
    if len(v) == 0:
        return (math.nan, math.nan)
    m = float(v.mean())
    if len(v) < 2 or np.ptp(v) <= 1e-12 * max(1.0, abs(m)):
        return (m, m)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = bootstrap((v,), np.mean, n_resamples=n, confidence_level=level, method="BCa",
                        rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa undefined (e.g. one outlier): percentile
        q = np.random.default_rng(seed).integers(0, len(v), size=(n, len(v)))
        means = v[q].mean(axis=1)
        lo, hi = float(np.quantile(means, (1 - level) / 2)), float(np.quantile(means, (1 + level) / 2))
    return lo, hi


def holm(pvalues: Sequence[float | None]) -> list[float]:
    """Holm's (1979) step-down adjusted p-values, in the input order: with ``p_(1) <= ... <= p_(m)``,
    ``adj_(i) = max_{j <= i} min(1, (m - j + 1) p_(j))``; reject where ``adj < alpha`` (family-wise error
    ``alpha``). A missing p (None or nan: no test possible) counts in the family ``m`` and is adjusted to nan.
    [0.01, 0.04, 0.03] -> [0.03, 0.06, 0.06]."""
    p = np.array([math.nan if x is None else float(x) for x in pvalues], dtype=np.float64)
    m = len(p)
    out = np.full(m, math.nan)
    ok = np.flatnonzero(np.isfinite(p))
    order = ok[np.argsort(p[ok], kind="stable")]
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def _ids(rows: Sequence[dict[str, Any]], key: Sequence[str]) -> set[tuple[Any, ...]]:
    return {tuple(r.get(k) for k in key) for r in rows}


def new_episodes(rows_small: Sequence[dict[str, Any]], rows_big: Sequence[dict[str, Any]],
                 key: Sequence[str] = EPISODE_ID) -> list[dict[str, Any]]:
    """The rows of the bigger run whose episode (``key``) the earlier run did not have: what to report apart."""
    old = _ids(rows_small, key)
    return [r for r in rows_big if tuple(r.get(k) for k in key) not in old]


def nesting_note(rows_small: Sequence[dict[str, Any]], rows_big: Sequence[dict[str, Any]],
                 key: Sequence[str] = EPISODE_ID) -> str:
    """A sentence for a report on a run at higher power (``rows_big``) beside an earlier run (``rows_small``):
    whether it contains the earlier run's episodes (the same ``key``: planner, localizer, family, scene, pair,
    seed, split), shares some of them, or none; "" when either run is empty."""
    small, big = _ids(rows_small, key), _ids(rows_big, key)
    if not small or not big:
        return ""
    shared = len(small & big)
    fields = ", ".join(key)
    if shared == 0:
        return (f"The {len(big)}-episode run shares no episode with the earlier {len(small)}-episode run "
                f"(episodes keyed by {fields}): the two are independent samples.")
    if shared == len(small):
        return (f"The {len(big)}-episode run contains all {len(small)} episodes of the earlier "
                f"{len(small)}-episode run (same {fields}); only its {len(big) - shared} new episodes are new "
                f"evidence, and the two runs' results are not independent.")
    return (f"The {len(big)}-episode run shares {shared} of the {len(small)} episodes of the earlier run (same "
            f"{fields}); its {len(big) - shared} other episodes are new, and the two runs' results are not "
            f"independent.")
