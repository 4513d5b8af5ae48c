"""The navigation benchmark's rules and metrics: success, stop, stuck, SPL, NE, PE, goal error; intervals, paired
differences, summaries, tables.

**The stop** (:mod:`eval.stop_rule`): the planner's REACHED (the env's stop action) or a standstill of
``standstill_steps`` steps.

Per step (:func:`judge`, the one judge of :class:`eval.closed_loop.EpisodeRunner` and
:class:`eval.gym_env.NavEnv`), under the success rule ``NavSettings.success_rule``
(:data:`eval.stop_rule.SUCCESS_RULES`):

- ``"stop"`` (the default; Anderson et al. 2018: a success is a *stop* within the radius): **collision** at a
  refused move (unless ``allow_contacts``); **the stop**: ``"success"`` when at the stop the robot's true
  position is within ``success_radius`` of the goal *and* the goal is in sight (:func:`succeeded`), else
  ``"stopped"`` (a failure: it stopped elsewhere); **stuck** (:func:`stuck`) when the robot moved less than
  ``stuck_distance`` over ``stuck_window`` steps while turning less than ``stuck_turn`` net, or less than
  ``stuck_distance`` over ``4 * stuck_window`` steps; **timeout** after ``max_seconds``. An episode that starts
  inside the region must still stop there.
- ``"oracle-stop"`` (the rule before the stop, kept for comparison): collision; stuck; **success** at the first
  step the true position is in the region with the goal in sight (the benchmark stops the robot there, also at
  the start); timeout. The planner's own stop ends nothing.

In sight: the straight segment from the position to the goal crosses no occupied cell of the true, uninflated
footprint grid (:func:`logogeo.sim.geodesic.goal_visible`: a goal behind a thin wall does not count from the
wrong side; uninflated because the robot's own position is always collision-free and the rule asks whether the
goal is in sight, see :mod:`logogeo.sim.geodesic`).

Episode columns (the row of :meth:`~eval.closed_loop.EpisodeRunner.run`; paper: LoGoPlanner, Peng et al.
2025, section V, which follows Anderson et al. 2018):

- ``success`` (bool), ``outcome``: the judge's verdict (``"success"``, ``"stopped"``, ``"collision"``, ``"stuck"``,
  ``"timeout"``; ``"failed"``: the job raised; all but ``"success"`` are failures); ``success_rule``: the rule
  that judged it.
- ``stopped`` (bool), ``stop_reason`` (``"reached"``, ``"standstill"``; ``"oracle"`` for the oracle-stop rule's
  success; None: no stop), ``stop_x``, ``stop_y`` (the true position of the stop in the world, m) and
  ``stop_step`` (the steps driven up to it): the episode ends at the stop, so the stop is its final pose.
- ``success_05`` (bool): a success whose stop is also within ``SR_05_RADIUS`` (0.5 m) of the goal (SR at
  0.5 m, judged at the same stop; never more than the success at the radius).
- ``shortest_m`` (m): the any-angle shortest collision-free path of the robot's centre from the start into
  the success region (the points within the radius in sight of the goal), robot radius as in the world's
  collision check (:func:`logogeo.sim.geodesic.shortest_to_region`, a lower bound within 2.5 cm).
- ``spl`` (0-1): SPL, Anderson et al. 2018, "On Evaluation of Embodied Navigation Agents",
  ``SPL = (1/N) sum_i S_i l_i / max(p_i, l_i)``; per episode ``S l / max(p, l)`` with ``l = shortest_m``,
  ``p = path_length_m`` (the true path driven).
- ``ne_m`` (m): NE, navigation error: distance from the robot's final stopping position (the stop; without a
  stop, the last true position: collision, stuck, timeout) to the goal.
- ``pe_m`` (m): PE, planning error (the LoGoPlanner paper): distance from the end of the *last* planned
  trajectory, placed in the world with the true pose of the step it was planned at, to the goal (not a
  per-step mean). The last plan that goes somewhere: a stop's plan (REACHED, a single waypoint at the robot)
  covers nothing, so the plan before it counts (an episode with only such plans: its last one).
- ``plan_horizon_m`` (m): the horizon of that plan (:func:`eval.stop_rule.plan_horizon`: the metres of path it
  covers from the robot through its waypoints), beside PE because PE is not comparable across horizons: the
  learned planners plan 8 tokens x 0.4 s (at most 1.6 m), astar plans to the goal.
- ``pe_est_m`` (m): the same plan's end against the goal as the planner saw it (its own frame).
- ``goal_err_m`` (m): the goal error at the final step: the planner's goal in its own current frame
  (``Plan.goal``: logoplanner's through its own odometry, astar's and diffusion's through the localizer's
  pose) against the true goal in the true current frame; ``goal_err_mean_m`` its mean over the steps.
  None where the planner gave no goal.
- ``final_pose_error_m`` (m), ``pose_drift_pct`` (% of the path length), ``lost_frames``: the pose estimate
  at the final step against the true pose, and the steps without a confident estimate; ``pose_source`` says
  whose estimate: ``"localizer:<name>"`` or ``"planner"`` (an end-to-end planner's own,
  :meth:`planners.base.BasePlanner.pose_estimate`).

Per planner x localizer x family (:func:`summarize`): SR (``sr``) and SR at 0.5 m (``sr_05``), each with the
exact Clopper-Pearson 95 % interval (:func:`proportion_ci`: 6/6 gives [54, 100] %), which treats the episodes as
independent, and SR's cluster-bootstrap interval beside it (``sr_cl_lo``, ``sr_cl_hi``: the episodes of a scene
share its layout); SPL, NE, PE, the plan horizon and goal error means with 95 % intervals of the **cluster
bootstrap by scene** (:func:`eval.nav_stats.cluster_bootstrap`: the scenes resampled with replacement within the
family, every episode of a drawn scene kept, percentile interval, seed 0, the same whatever order the rows come
in; Davison & Hinkley 1997, section 3.8; Field & Welsh 2007; ``scenes``: how many). :func:`paired_differences`
gives the differences the study asks about on the same episodes (paired by family, scene, pair, seed, split):
each localizer against the oracle for the same planner, and logoplanner against diffusion with each localizer,
with cluster-bootstrap intervals over the scenes of the pairs, a two-sided p per difference and Holm's (1979)
adjusted p over the table's family of tests (:func:`eval.nav_stats.holm`). :func:`table_one` renders the paper's
Table I, :func:`metrics_table` every metric and :func:`paired_table` the differences; every table says which
success rule judged its rows (:func:`rule_caption`) and the paired table its family and correction
(:func:`paired_caption`). Runs at higher power that contain an earlier run's episodes say so
(:func:`eval.nav_stats.nesting_note`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.episodes import NO_LOCALIZER, SPLIT_VERSION
from eval.nav_stats import bootstrap_ci, cluster_bootstrap, cluster_of, holm, proportion_ci
from eval.results import markdown_table
from eval.stop_rule import rule_caption
from logogeo.lie.matrix import wrap_angle

if TYPE_CHECKING:
    from eval.nav_settings import NavSettings
    from logogeo.sim.grid import OccupancyGrid

__all__ = ["start_outcome", "reached", "succeeded", "judge", "stuck", "shortest_to_region", "spl",
           "proportion_ci", "bootstrap_ci", "summarize", "paired_differences", "COLUMNS", "PAIRED_COLUMNS", "pct_row",
           "table_one", "metrics_table", "paired_table", "paired_caption", "holm_rows", "report_tables", "ALPHA"]

PAIR_KEY = ("family", "scene", "pair", "seed", "split")
"""The fields that make two rows the same episode (for the paired differences)."""


def reached(position: np.ndarray, goal: np.ndarray, radius: float) -> bool:
    """The disc part of the success rule: the true position ``(x, y)`` is within ``radius`` metres of the goal."""
    return math.hypot(*(np.asarray(position)[:2] - goal)) <= radius


def succeeded(position: np.ndarray, goal: np.ndarray, radius: float, sight: OccupancyGrid | None) -> bool:
    """The success rule: within ``radius`` of the goal and the goal in sight in the uninflated footprint grid
    ``sight`` (None: the disc alone, for callers without a map)."""
    from logogeo.sim.geodesic import goal_visible

    if not reached(position, goal, radius):
        return False
    return sight is None or bool(goal_visible(sight, np.asarray(position, float)[:2], np.asarray(goal, float)))


def start_outcome(pose: np.ndarray, goal: np.ndarray, s: NavSettings, sight: OccupancyGrid | None) -> str | None:
    """The outcome of an episode before its first step: ``"success"`` under the oracle-stop rule when it starts
    in the region; None otherwise (under the stop rule the robot must stop there, however it starts)."""
    if s.success_rule == "oracle-stop" and succeeded(pose, goal, s.success_radius, sight):
        return "success"
    return None


def judge(poses: list[np.ndarray], hit: bool, goal: np.ndarray, steps: int, max_steps: int, s: NavSettings,
          sight: OccupancyGrid | None, stop: str | None = None) -> str | None:
    """The end of an episode after a step (``stop``: this step's :meth:`eval.stop_rule.StopRule.update`), in the
    loop's order of the success rule (module docstring): under ``"stop"``: ``"collision"`` (a refused move, unless
    ``allow_contacts``), at a stop ``"success"`` (in the radius, goal in sight) or ``"stopped"``, ``"stuck"``,
    ``"timeout"`` (``steps >= max_steps``); under ``"oracle-stop"``: collision, stuck, ``"success"`` (in the
    region, whether stopped or not), timeout. None: go on."""
    if hit and not s.allow_contacts:
        return "collision"
    if s.success_rule == "stop":
        if stop is not None:
            return "success" if succeeded(poses[-1], goal, s.success_radius, sight) else "stopped"
        if stuck(poses, s):
            return "stuck"
    else:
        if stuck(poses, s):
            return "stuck"
        if succeeded(poses[-1], goal, s.success_radius, sight):
            return "success"
    if steps >= max_steps:
        return "timeout"
    return None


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


def shortest_to_region(scene: Any, ep: Any, radius: float, robot: Any = None) -> float:
    """Length (metres) of the any-angle shortest collision-free path from the episode's start into its success
    region (:mod:`logogeo.sim.geodesic`). inf: unreachable.

    Cached in this process by a digest of the scene's MJCF (the whole scene), the robot, the start, the goal and
    the radius: every cell of a grid drives the same episodes, so each episode's path is searched once per
    worker, not once per planner x localizer (each cell rebuilds the scene object)."""
    from logogeo.sim.geodesic import SuccessRegion, scene_free_space, sight_grid
    from logogeo.sim.geodesic import shortest_to_region as any_angle

    digest = scene.__dict__.get("_mjcf_digest")
    if digest is None:
        digest = scene.__dict__["_mjcf_digest"] = hashlib.sha1(scene.mjcf.encode()).hexdigest()
    key = (digest, repr(robot), tuple(np.round(np.asarray(ep.start, float)[:2], 9)),
           tuple(np.round(np.asarray(ep.goal, float)[:2], 9)), float(radius))
    if key not in _SHORTEST:
        free = scene_free_space(scene, robot)
        region = SuccessRegion.build(ep.goal, radius, sight_grid(scene, robot), free)
        if len(_SHORTEST) >= 4096:  # bounded: a long-lived process sees many scenes
            _SHORTEST.clear()
        _SHORTEST[key] = float(any_angle(free, ep.start, region))
    return _SHORTEST[key]


_SHORTEST: dict[tuple[Any, ...], float] = {}


def spl(success: bool, shortest: float, length: float) -> float:
    """SPL of one episode (Anderson et al. 2018): ``success * shortest / max(length, shortest)``."""
    if not success or not math.isfinite(shortest):
        return 0.0
    return 1.0 if shortest <= 0 else shortest / max(length, shortest)


def _values(rs: Sequence[dict[str, Any]], key: str) -> list[float]:
    return [float(r[key]) for r in rs if r.get(key) is not None and math.isfinite(float(r[key]))]


MEAN_METRICS = ("spl", "ne_m", "pe_m", "plan_horizon_m", "goal_err_m")
"""The per-episode metrics whose means get cluster-bootstrap intervals in the summary."""

ALPHA = 0.05
"""The family-wise error rate of the paired table: a difference is marked where its Holm-adjusted p is below it."""


def _boot(rs: Sequence[dict[str, Any]], value: Any) -> Any:
    """The cluster bootstrap by scene of ``value(row)`` over the rows where it is a finite number."""
    vals = [(value(r), r) for r in rs]
    vals = [(float(x), r) for x, r in vals if x is not None and math.isfinite(float(x))]
    return cluster_bootstrap([x for x, _ in vals], [cluster_of(r) for _, r in vals],
                             strata=[r.get("family") for _, r in vals])


def summarize(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per planner x localizer x family from episode rows (see the module docstring).

    A failure row (the episode raised: ``outcome`` "failed") counts against its method: it is an
    episode without success (SR and SPL 0) and shows in ``outcomes`` and ``failed``; it has no
    distance or timing, so NE, PE, goal error and ms per step are over the episodes that ran.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in episodes:
        groups.setdefault((r["planner"], r["localizer"], r["family"]), []).append(r)
    out = []
    for (p, loc, fam), rs in sorted(groups.items()):
        k = sum(bool(r["success"]) for r in rs)
        k05 = sum(bool(r.get("success_05")) for r in rs)  # a failure row (raised) has none: not a success
        steps = sum(int(r.get("steps") or 0) for r in rs)
        ms = sum((r.get("ms_per_step") or 0.0) * int(r.get("steps") or 0) for r in rs)
        lms = sum((r.get("loc_ms_per_step") or 0.0) * int(r.get("steps") or 0) for r in rs)
        sr_lo, sr_hi = proportion_ci(k, len(rs))
        s05_lo, s05_hi = proportion_ci(k05, len(rs))
        rules = sorted({str(r["success_rule"]) for r in rs if r.get("success_rule")})
        sr_cl = _boot(rs, lambda r: float(bool(r["success"])))
        row: dict[str, Any] = {"planner": p, "localizer": loc, "family": fam, "episodes": len(rs),
                               "scenes": len({cluster_of(r) for r in rs}),
                               "drift_pct": rs[0].get("drift_pct"), "success_rule": ", ".join(rules) or None,
                               "sr": k / len(rs), "sr_lo": sr_lo, "sr_hi": sr_hi, "sr_cl_lo": sr_cl.lo,
                               "sr_cl_hi": sr_cl.hi,
                               "sr_05": k05 / len(rs), "sr_05_lo": s05_lo, "sr_05_hi": s05_hi,
                               "stopped": int(sum(bool(r.get("stopped")) for r in rs))}
        for m in MEAN_METRICS:
            b = _boot(rs, (lambda r: r.get("spl") or 0.0) if m == "spl" else (lambda r, m=m: r.get(m)))
            ok = b.clusters > 0
            row.update({m: b.mean if ok else None, f"{m}_lo": b.lo if ok else None, f"{m}_hi": b.hi if ok else None})
        outcomes: dict[str, int] = {}
        for r in rs:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        sources = sorted({str(r["pose_source"]) for r in rs if r.get("pose_source")})
        mounts = sorted({str(r["mount"]) for r in rs if r.get("mount")})
        p_mounts = sorted({str(r["planner_mount"]) for r in rs if r.get("planner_mount")})
        row.update({
            "pose_source": ", ".join(sources) or None,
            "mount": ", ".join(mounts) or None,
            "planner_mount": ", ".join(p_mounts) or None,
            "final_pose_error_m": float(np.mean(_values(rs, "final_pose_error_m"))) if _values(
                rs, "final_pose_error_m") else None,
            "collisions": int(sum(int(r.get("collisions") or 0) for r in rs)),
            "collision_episodes": int(sum(int(r.get("collisions") or 0) > 0 for r in rs)),
            "failed": int(sum(r.get("outcome") == "failed" for r in rs)),
            "ms_per_step": ms / steps if steps else None,
            "loc_ms_per_step": lms / steps if steps else None,
            "outcomes": ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
        })
        out.append(row)
    return out


def _pair_key(r: dict[str, Any]) -> tuple[Any, ...]:
    return tuple(r.get(k) for k in PAIR_KEY)


def _paired(name: str, base: str, a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]], family: str,
            planner: str, localizer: str) -> dict[str, Any] | None:
    by_b = {_pair_key(r): r for r in b}
    pairs = [(r, by_b[_pair_key(r)]) for r in a if _pair_key(r) in by_b]
    if not pairs:
        return None
    scenes = [cluster_of(x) for x, _ in pairs]  # the pair's scene: the pairing key holds it
    fams = [x.get("family") for x, _ in pairs]
    d_sr = cluster_bootstrap([float(bool(x["success"])) - float(bool(y["success"])) for x, y in pairs], scenes,
                             strata=fams)
    d_spl = cluster_bootstrap([float(x.get("spl") or 0.0) - float(y.get("spl") or 0.0) for x, y in pairs], scenes,
                              strata=fams)
    return {"comparison": name, "baseline": base, "planner": planner, "localizer": localizer, "family": family,
            "episodes": len(pairs), "scenes": d_sr.clusters, "d_sr": d_sr.mean, "d_sr_lo": d_sr.lo,
            "d_sr_hi": d_sr.hi, "d_sr_p": d_sr.p, "d_spl": d_spl.mean, "d_spl_lo": d_spl.lo, "d_spl_hi": d_spl.hi,
            "d_spl_p": d_spl.p}


def holm_rows(diffs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with Holm-adjusted p (``d_sr_p_holm``, ``d_spl_p_holm``) over their family: the ΔSR and ΔSPL
    tests of all the rows together (``holm_family``: how many; Holm 1979, :func:`eval.nav_stats.holm`)."""
    adj = holm([d.get(f"d_{m}_p") for d in diffs for m in ("sr", "spl")])
    return [{**d, "d_sr_p_holm": adj[2 * i], "d_spl_p_holm": adj[2 * i + 1], "holm_family": len(adj)}
            for i, d in enumerate(diffs)]


def paired_differences(episodes: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Paired differences on the same episodes (:data:`PAIR_KEY`), per family, with 95 % intervals.

    Rows: for each planner, each localizer minus the oracle (``"<loc> - oracle"``); for each localizer
    diffusion ran with (and ``none``: logoplanner's only rows), logoplanner minus diffusion
    (``"logoplanner - diffusion/<loc>"``). ``d_sr`` and ``d_spl`` are mean differences (SR in 0-1); their
    intervals (``_lo``, ``_hi``) are the cluster bootstrap by scene of the mean per-episode difference
    (:func:`eval.nav_stats.cluster_bootstrap`: the scenes of the pairs resampled with replacement, every pair of
    a drawn scene kept, the pairs resampled together; percentile 95 %, seed 0; Davison & Hinkley 1997,
    section 3.8): for SR the difference of paired proportions (each pair contributes -1, 0 or +1). ``d_sr_p``,
    ``d_spl_p``: the two-sided cluster-bootstrap p of "no difference" from the same resamples,
    ``2 min(1 + #{d* <= 0}, 1 + #{d* >= 0}) / (n + 1)``; ``d_sr_p_holm``, ``d_spl_p_holm``: Holm's (1979)
    step-down adjustment over the family of all the returned rows' ΔSR and ΔSPL tests (:func:`holm_rows`;
    ``holm_family`` tests); ``scenes``: the scene clusters of the pairs.
    """
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in episodes:
        by.setdefault((r["planner"], r["localizer"], r["family"]), []).append(r)
    out = []
    for (p, loc, fam), rs in sorted(by.items()):
        if loc not in ("oracle", NO_LOCALIZER) and (p, "oracle", fam) in by:
            row = _paired(f"{loc} - oracle", "oracle", rs, by[p, "oracle", fam], fam, p, loc)
            if row:
                out.append(row)
    for (p, loc, fam), rs in sorted(by.items()):
        if p != "diffusion":
            continue
        for lg in (NO_LOCALIZER, loc):
            if ("logoplanner", lg, fam) in by:
                row = _paired(f"logoplanner - diffusion/{loc}", f"diffusion/{loc}", by["logoplanner", lg, fam], rs,
                              fam, "logoplanner", lg)
                if row:
                    out.append(row)
                break
    return holm_rows(out)


def _ci(lo: Any, hi: Any, scale: float = 100.0, fmt: str = ".0f") -> str | None:
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    return f"[{scale * lo:{fmt}}, {scale * hi:{fmt}}]"


COLUMNS: list[tuple[str, str, str]] = [
    ("planner", "planner", ""), ("localizer", "localizer", ""), ("pose_source", "pose from", ""),
    ("mount", "localizer mount", ""), ("planner_mount", "planner mount", ""), ("family", "family", ""),
    ("episodes", "episodes", "d"), ("scenes", "scenes", "d"),
    ("sr_pct", "SR (%)", ".1f"), ("sr_ci", "SR 95% CI (exact)", ""), ("sr_cl_ci", "SR 95% CI (scenes)", ""),
    ("sr_05_pct", "SR@0.5m (%)", ".1f"), ("sr_05_ci", "SR@0.5m 95% CI", ""),
    ("spl_pct", "SPL (%)", ".1f"), ("spl_ci", "SPL 95% CI", ""),
    ("ne_m", "NE (m)", ".2f"), ("ne_ci", "NE 95% CI", ""), ("pe_m", "PE (m)", ".2f"), ("pe_ci", "PE 95% CI", ""),
    ("plan_horizon_m", "plan horizon (m)", ".2f"), ("stopped", "stopped", "d"),
    ("goal_err_m", "goal err (m)", ".2f"), ("final_pose_error_m", "pose err (m)", ".2f"),
    ("collisions", "collisions", "d"), ("ms_per_step", "ms/step", ".1f"), ("loc_ms_per_step", "loc ms/step", ".1f"),
    ("outcomes", "outcomes", ""),
]
"""The columns of the all-metrics table (:func:`metrics_table`); the module docstring defines each metric."""

PAIRED_COLUMNS: list[tuple[str, str, str]] = [
    ("comparison", "comparison", ""), ("planner", "planner", ""), ("family", "family", ""),
    ("episodes", "paired episodes", "d"), ("scenes", "scenes", "d"), ("d_sr_pct", "ΔSR (pp)", ""),
    ("d_sr_ci", "ΔSR 95% CI", ""), ("d_sr_p", "ΔSR p", ".3f"), ("d_sr_p_holm", "ΔSR p (Holm)", ".3f"),
    ("d_spl_pct", "ΔSPL (pp)", ""), ("d_spl_ci", "ΔSPL 95% CI", ""), ("d_spl_p", "ΔSPL p", ".3f"),
    ("d_spl_p_holm", "ΔSPL p (Holm)", ".3f"),
]
"""The columns of the paired-differences table (:func:`paired_table`), percentage points; a difference in bold
where its Holm-adjusted p is below :data:`ALPHA`."""


def pct_row(r: dict[str, Any]) -> dict[str, Any]:
    """A summary row with SR, SR at 0.5 m and SPL (and their intervals) in percent, NE and PE intervals in metres."""
    d = dict(r)
    d["sr_pct"] = 100 * r["sr"]
    d["sr_05_pct"] = None if r.get("sr_05") is None else 100 * r["sr_05"]
    d["sr_05_ci"] = _ci(r.get("sr_05_lo"), r.get("sr_05_hi"))
    d["spl_pct"] = None if r.get("spl") is None else 100 * r["spl"]
    d["sr_ci"] = _ci(r.get("sr_lo"), r.get("sr_hi"))
    d["sr_cl_ci"] = _ci(r.get("sr_cl_lo"), r.get("sr_cl_hi"))
    d["spl_ci"] = _ci(r.get("spl_lo"), r.get("spl_hi"))
    d["ne_ci"] = _ci(r.get("ne_m_lo"), r.get("ne_m_hi"), 1.0, ".2f")
    d["pe_ci"] = _ci(r.get("pe_m_lo"), r.get("pe_m_hi"), 1.0, ".2f")
    return d


def metrics_table(summary: Sequence[dict[str, Any]]) -> str:
    """Every metric of the summary rows as a markdown table (:data:`COLUMNS`)."""
    return markdown_table([pct_row(r) for r in summary], COLUMNS)


def _finite(x: Any) -> Any:
    return x if x is not None and math.isfinite(x) else None


def _marked(d: dict[str, Any], m: str) -> str:
    """``"+12.5"``, in bold where the Holm-adjusted p of the difference is below :data:`ALPHA`."""
    text = f"{100 * d[f'd_{m}']:+.1f}"
    adj = _finite(d.get(f"d_{m}_p_holm"))
    return f"**{text}**" if adj is not None and adj < ALPHA else text


def paired_table(diffs: Sequence[dict[str, Any]]) -> str:
    """The paired differences (:func:`paired_differences`) as a markdown table in percentage points: each
    difference with its unadjusted cluster-bootstrap 95 % interval, its p and its Holm-adjusted p over the family
    of this table's tests (recomputed over exactly the rows given, :func:`holm_rows`), in bold only where the
    adjusted p is below :data:`ALPHA`."""
    rows = [{**d, **{f"d_{m}_{k}": _finite(d.get(f"d_{m}_{k}")) for m in ("sr", "spl") for k in ("p", "p_holm")},
             "d_sr_pct": _marked(d, "sr"), "d_spl_pct": _marked(d, "spl"),
             "d_sr_ci": _ci(d["d_sr_lo"], d["d_sr_hi"], fmt="+.0f"),
             "d_spl_ci": _ci(d["d_spl_lo"], d["d_spl_hi"], fmt="+.0f")} for d in holm_rows(diffs)]
    return markdown_table(rows, PAIRED_COLUMNS)


def paired_caption(diffs: Sequence[dict[str, Any]], rule: str) -> str:
    """The paired table's title: the success rule, the intervals, the family of tests and its correction."""
    m = len(diffs)
    what = f"{m} comparison" + ("" if m == 1 else "s")
    return (f"Paired differences on the same episodes ({rule}; percentage points; 95 % intervals: cluster "
            f"bootstrap by scene, unadjusted; p: two-sided cluster-bootstrap p; family: all {2 * m} tests in this "
            f"table (ΔSR and ΔSPL of its {what}), Holm-Bonferroni adjusted p beside each interval; bold: "
            f"adjusted p < {ALPHA:g})")


def design_caption(summary: Sequence[dict[str, Any]]) -> str:
    """The split (with :data:`eval.episodes.SPLIT_VERSION`) and the mounts of the summary rows, for a caption:
    ``"test split (version 2); mounts: localizers estimated, planners estimated"``."""
    def values(k: str) -> str:
        v = sorted({x for r in summary for x in str(r.get(k) or "").split(", ") if x})
        return "/".join(v) or "not recorded"

    return (f"{values('split')} split (version {SPLIT_VERSION}); mounts: localizers {values('mount')}, "
            f"planners {values('planner_mount')}")


def table_one(summary: Sequence[dict[str, Any]]) -> str:
    """The paper's Table I: planner rows, localization (oracle ✓ / estimated ×), Home and Commercial SR, SPL (%)."""
    by: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for r in summary:
        by.setdefault((r["planner"], r["localizer"]), {})[r["family"]] = r
    rows = []
    for (p, loc), fams in by.items():
        drift = next(iter(fams.values())).get("drift_pct")
        mount = next(iter(fams.values())).get("mount")
        p_mount = next(iter(fams.values())).get("planner_mount")
        row: dict[str, Any] = {"method": p, "oracle": "✓" if loc == "oracle" else "×",
                               "localizer": "none (end to end)" if loc == NO_LOCALIZER else loc,
                               "mount": mount or "–", "planner_mount": p_mount or "–",
                               "_order": (-1.0 if drift is None else float(drift), loc)}
        for fam, tag in (("home", "home"), ("commercial", "comm")):
            r = fams.get(fam)
            for m in ("sr", "spl"):
                ci = None if r is None else _ci(r.get(m + "_lo"), r.get(m + "_hi"))  # none from one scene
                row[f"{tag}_{m}"] = None if r is None or r.get(m) is None else \
                    f"{100 * r[m]:.1f}" + ("" if ci is None else f" {ci}")
        rows.append(row)
    rows.sort(key=lambda r: (r["method"], r["oracle"] != "✓", r.pop("_order")))
    cols = [("method", "Method", ""), ("oracle", "Oracle loc.", ""), ("localizer", "Localizer", ""),
            ("mount", "Localizer mount", ""), ("planner_mount", "Planner mount", ""),
            ("home_sr", "Home SR ↑ (%)", ""), ("home_spl", "Home SPL ↑ (%)", ""),
            ("comm_sr", "Commercial SR ↑ (%)", ""), ("comm_spl", "Commercial SPL ↑ (%)", "")]
    return markdown_table(rows, cols)


def report_tables(summary: Sequence[dict[str, Any]], diffs: Sequence[dict[str, Any]],
                  markdown: bool = False) -> list[str]:
    """Table I, every metric and the paired differences, as lines, each table under a title that names the success
    rule of its rows (:func:`rule_caption`; a ``##`` section heading for ``table.md``)."""
    rule = f"{rule_caption(summary)}; {design_caption(summary)}"
    h = (lambda t: [f"## {t}", ""]) if markdown else (lambda t: [t])  # noqa: E731
    return [*h(f"Table I ({rule}; SR and SPL in %; SR: exact Clopper-Pearson 95 % interval, episodes as "
               "independent; SPL: cluster bootstrap by scene)"),
            table_one(summary), "",
            *h(f"All metrics ({rule}; SR: exact interval, episodes as independent, and cluster bootstrap by scene; "
               "SPL, NE, PE: cluster bootstrap by scene, 95 % percentile)"), metrics_table(summary), "",
            *h(paired_caption(diffs, rule)), paired_table(diffs) if diffs else "(no paired episodes)", ""]
