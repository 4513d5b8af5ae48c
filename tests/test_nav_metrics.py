"""The benchmark's metrics: the success rule (goal in sight), the any-angle shortest path of SPL (analytic
cases and a lower-bound property), PE/NE/goal-error definitions, exact SR intervals, bootstrap intervals and
the paired differences with their Holm-adjusted p (synthetic rows); eval/nav_stats.py's own tests are in
tests/test_nav_stats.py."""

import math
import warnings

import numpy as np
import pytest

from eval import nav_metrics as nm
from eval.closed_loop import NavSettings
from logogeo.sim.geodesic import FreeSpace, SuccessRegion, goal_visible, shortest_to_region
from logogeo.sim.grid import OccupancyGrid

RES = 0.05
TOL = RES / 2  # the stated tolerance of the lower bound: half the benchmark grid's resolution
R_ROBOT = 0.25


def _grid(x0, y0, x1, y1, blocks):
    """A footprint grid on [x0, x1] x [y0, y1] with the axis-aligned boxes ``blocks`` occupied (exactly)."""
    nx, ny = round((x1 - x0) / RES), round((y1 - y0) / RES)
    xs, ys = x0 + (np.arange(nx) + 0.5) * RES, y0 + (np.arange(ny) + 0.5) * RES
    occ = np.zeros((ny, nx), bool)
    for a, b, c, d in blocks:
        occ |= (xs[None, :] > a) & (xs[None, :] < c) & (ys[:, None] > b) & (ys[:, None] < d)
    return OccupancyGrid(occ, np.array([x0, y0]), RES)


def _box_distance(P, blocks):
    """Exact distance of points ``(n, 2)`` to the union of axis-aligned boxes."""
    d = np.full(len(P), np.inf)
    for a, b, c, e in blocks:
        dx = np.maximum(np.maximum(a - P[:, 0], P[:, 0] - c), 0.0)
        dy = np.maximum(np.maximum(b - P[:, 1], P[:, 1] - e), 0.0)
        d = np.minimum(d, np.hypot(dx, dy))
    return d


# ---------------------------------------------------------------------------------------------- success
def test_goal_behind_a_thin_wall_is_not_reached_from_the_wrong_side():
    grid = _grid(-2, -2, 2, 2, [(-0.05, -1.0, 0.0, 0.5)])  # one cell thick, x in [-0.05, 0]
    goal = np.array([0.3, 0.0])
    s = NavSettings()
    assert nm.reached([-0.4, 0.0], goal, 1.0)  # the disc alone would count it
    assert not nm.succeeded([-0.4, 0.0, 0.0], goal, 1.0, grid)  # behind the wall
    assert nm.succeeded([0.9, 0.3, 0.0], goal, 1.0, grid)
    assert not nm.succeeded([1.5, 0.0, 0.0], goal, 1.0, grid)  # in sight, too far
    assert nm.succeeded([-0.1, 0.9, 0.0], goal, 1.0, grid)  # over the wall's end: in sight
    # the one judge, in the loop's order (stop rule): collision, the stop (success / stopped), stuck, timeout
    still = [np.array([0.9, 0.3, 0.0])] * (s.stuck_window + 1)
    assert nm.judge(still, True, goal, 5, 100, s, grid, "reached") == "collision"
    assert nm.judge(still, False, goal, 5, 100, s, grid) == "stuck"
    assert nm.judge(still, False, goal, 5, 100, s, grid, "standstill") == "success"  # the stop comes first
    assert nm.judge(still[-2:], False, goal, 5, 100, s, grid) is None  # in the region, not stopped: go on
    assert nm.judge(still[-2:], False, goal, 100, 100, s, grid) == "timeout"
    assert nm.judge(still[-2:], False, goal, 100, 100, s, grid, "reached") == "success"
    behind = [np.array([-0.4, 0.0, 0.0])] * 2
    assert nm.judge(behind, False, goal, 5, 100, s, grid, "reached") == "stopped"  # in the disc, out of sight
    assert nm.judge(behind, False, goal, 100, 100, s, grid) == "timeout"
    assert nm.judge(behind, False, goal, 5, 100, s, grid) is None
    # the old rule: collision, stuck, success on entering the region (a stop ends nothing), timeout
    o = NavSettings(success_rule="oracle-stop")
    assert nm.judge(still, True, goal, 5, 100, o, grid) == "collision"
    assert nm.judge(still, False, goal, 5, 100, o, grid, "standstill") == "stuck"
    assert nm.judge(still[-2:], False, goal, 100, 100, o, grid) == "success"
    assert nm.judge(behind, False, goal, 5, 100, o, grid, "reached") is None
    assert nm.judge(behind, False, goal, 100, 100, o, grid) == "timeout"


# ---------------------------------------------------------------------------------------------- shortest path
def _solve(grid, start, goal, radius):
    free = FreeSpace.from_grid(grid, R_ROBOT)
    region = SuccessRegion.build(goal, radius, grid, free)
    return shortest_to_region(free, start, region, return_path=True), free, region


def test_shortest_in_free_space_is_the_euclidean_distance_minus_the_radius():
    grid = _grid(-4, -4, 4, 4, [])
    for start, goal in (((-3.0, -2.0), (2.5, 1.7)), ((-2.0, 0.3), (2.0, 0.3)), ((0.0, -3.0), (0.4, 2.9))):
        (L, path), _, _ = _solve(grid, start, goal, 1.0)
        want = math.dist(start, goal) - 1.0
        assert want - TOL <= L <= want + 1e-3
        assert len(path) == 2  # a straight line


def _corridor():
    """An L-shaped corridor 1.5 m wide round the inner block [-3, 0]^2 (outer walls beyond 1.5)."""
    blocks = [(-3.0, -3.0, 0.0, 0.0), (1.5, -3.0, 3.0, 3.0), (-3.0, 1.5, 3.0, 3.0)]
    return _grid(-3, -3, 3, 3, blocks), blocks


def test_shortest_round_an_l_shaped_corridor_is_the_tangent_arc_tangent_length():
    grid, _ = _corridor()
    s, g, R = np.array([0.75, -2.5]), np.array([-2.5, 0.75]), 0.3
    (L, path), _, _ = _solve(grid, s, g, R)
    # the centre's free space is the block grown by r: round the corner c = (0, 0) on a quarter circle of radius r
    ds, dg = np.linalg.norm(s), np.linalg.norm(g)
    turn = math.atan2(g[1], g[0]) - math.atan2(s[1], s[0])  # +pi/2 < turn: anticlockwise round the corner
    arc = R_ROBOT * (turn - math.acos(R_ROBOT / ds) - math.acos(R_ROBOT / dg))
    want = math.sqrt(ds**2 - R_ROBOT**2) + math.sqrt(dg**2 - R_ROBOT**2) + arc - R
    assert want - TOL <= L <= want + 1e-3
    assert L < 0.99 * (abs(s[1]) + abs(g[0]) + 1.5 - R)  # well below the Manhattan-ish grid path


def test_no_feasible_path_into_the_region_is_shorter_than_the_shortest():
    grid, blocks = _corridor()
    s, g, R = np.array([0.75, -2.5]), np.array([-2.5, 0.75]), 0.3
    (L, path), free, region = _solve(grid, s, g, R)
    rng = np.random.default_rng(0)
    lengths = []
    for _ in range(4000):
        k = int(rng.integers(1, 5))  # bends round the corner, near the quarter circle the shortest path hugs
        phi = np.sort(rng.uniform(-0.3, math.pi / 2 + 0.3, k))
        rho = rng.uniform(R_ROBOT, R_ROBOT + 0.3, k)
        mid = rho[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        a = math.atan2(-g[1], -g[0]) + rng.uniform(-0.6, 0.6)  # entering the region from the corner's side
        end = g + R * rng.uniform(0.8, 1.0) * np.array([math.cos(a), math.sin(a)])
        poly = np.concatenate([s[None], mid, end[None]])
        dense = np.concatenate([np.linspace(p, q, 200) for p, q in zip(poly[:-1], poly[1:])])
        if _box_distance(dense, blocks).min() < R_ROBOT or not region.contains(end):
            continue  # collides, or does not end in the region
        lengths.append(float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum()))
    assert len(lengths) > 100
    assert min(lengths) >= L - TOL
    assert min(lengths) < L + 0.1  # and the bound is tight: random polylines come within 10 cm
    # the solver's own path is (nearly) collision-free, ends in the region and has the reported length
    dense = np.concatenate([np.linspace(p, q, 100) for p, q in zip(path[:-1], path[1:])])
    assert _box_distance(dense, blocks).min() >= R_ROBOT - RES
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(L)
    assert region.contains(path[-1]) or np.hypot(*(path[-1] - g)) <= R + 1e-9


def test_success_region_excludes_the_far_side_of_a_wall():
    """The SPL region is the success region: from behind a thin wall the path goes round its end."""
    wall = [(-0.05, -1.5, 0.05, 1.5)]
    grid = _grid(-3, -3, 3, 3, wall)
    s, g = np.array([-1.0, 0.0]), np.array([0.5, 0.0])
    (L, _), _, region = _solve(grid, s, g, 1.0)
    assert not region.contains([-0.3, 0.0]) and region.contains([0.3, 0.4])
    assert L > 2.0  # round the wall's end (>= 1.5 m up and over), not 1.5 - 1.0 = 0.5 through it
    assert goal_visible(grid, np.array([[0.2, 0.0], [-0.2, 0.0]]), g).tolist() == [True, False]


def test_spl_per_episode():
    assert nm.spl(False, 5.0, 5.0) == 0.0
    assert nm.spl(True, 5.0, 10.0) == 0.5
    assert nm.spl(True, 5.0, 4.0) == 1.0  # max(p, l): never above 1
    assert nm.spl(True, math.inf, 4.0) == 0.0


# ---------------------------------------------------------------------------------------------- intervals
def test_exact_proportion_interval():
    lo, hi = nm.proportion_ci(6, 6)
    assert (round(100 * lo), round(100 * hi)) == (54, 100)
    lo, hi = nm.proportion_ci(0, 6)
    assert lo == 0.0 and hi == pytest.approx(0.459, abs=1e-3)
    assert all(math.isnan(x) for x in nm.proportion_ci(0, 0))


def test_bootstrap_is_seeded_and_degenerate_samples_give_the_value_without_warnings():
    v = np.random.default_rng(1).normal(2.0, 1.0, 30)
    a, b = nm.bootstrap_ci(v), nm.bootstrap_ci(v)
    assert a == b and a[0] < v.mean() < a[1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert nm.bootstrap_ci([0.7] * 8) == (0.7, 0.7)
        assert nm.bootstrap_ci([0.3]) == (0.3, 0.3)
        assert nm.bootstrap_ci([1.0, 1.0], paired=[1.0, 1.0]) == (0.0, 0.0)


def test_bootstrap_does_not_depend_on_the_order_of_the_episodes():
    """A rerun whose episodes finish in another order prints the same intervals (unpaired and paired)."""
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.6, 0.3, 40), rng.normal(0.5, 0.3, 40)
    perm = rng.permutation(40)
    assert nm.bootstrap_ci(a) == nm.bootstrap_ci(a[perm])
    assert nm.bootstrap_ci(a, paired=b) == nm.bootstrap_ci(a[perm], paired=b[perm])
    assert nm.bootstrap_ci(a, paired=b) != nm.bootstrap_ci(a, paired=b[perm])  # the pairing still matters


def _ep(planner, localizer, pair, success, spl=None, family="home", scene=None):
    """An episode row; each pair in its own scene unless ``scene`` is given (the bootstrap clusters by scene)."""
    scene = pair if scene is None else scene
    return {"planner": planner, "localizer": localizer, "family": family, "scene": scene, "pair": pair, "seed": 0,
            "split": "test", "success": success, "spl": (0.8 if success else 0.0) if spl is None else spl,
            "outcome": "success" if success else "timeout", "ne_m": 0.5, "pe_m": 0.4, "goal_err_m": 0.1,
            "steps": 10, "pose_source": f"localizer:{localizer}"}


def test_summary_intervals_and_columns():
    rows = [_ep("astar", "oracle", i, True) for i in range(6)]
    [r] = nm.summarize(rows)
    assert r["sr"] == 1.0 and round(100 * r["sr_lo"]) == 54 and r["sr_hi"] == 1.0
    assert r["spl_lo"] == r["spl_hi"] == r["spl"] == pytest.approx(0.8)
    assert r["pe_m"] == pytest.approx(0.4) and r["goal_err_m"] == pytest.approx(0.1)
    assert r["pose_source"] == "localizer:oracle"
    text = nm.metrics_table([r])
    assert "[54, 100]" in text and "pose from" in text
    assert "SR@0.5m (%)" in text and "plan horizon (m)" in text


def test_paired_differences_pair_the_same_episodes():
    rows = [_ep("astar", "oracle", i, True) for i in range(8)]
    rows += [_ep("astar", "kiss-icp", i, i % 2 == 0) for i in range(8)]
    rows += [_ep("astar", "kiss-icp", 99, False)]  # no oracle twin: not paired
    rows += [_ep("diffusion", "oracle", i, i < 6) for i in range(8)]
    rows += [_ep("logoplanner", "none", i, i < 2) for i in range(8)]
    diffs = nm.paired_differences(rows)
    k = next(d for d in diffs if d["planner"] == "astar" and d["comparison"] == "kiss-icp - oracle")
    assert k["episodes"] == 8 and k["d_sr"] == pytest.approx(-0.5)
    assert k["d_sr_lo"] < -0.5 < k["d_sr_hi"] <= 0.0
    assert k["d_spl"] == pytest.approx(-0.4)
    lg = next(d for d in diffs if d["comparison"] == "logoplanner - diffusion/oracle")
    assert lg["episodes"] == 8 and lg["d_sr"] == pytest.approx(-0.5) and lg["d_sr_hi"] < 0
    assert not any(d["comparison"] == "oracle - oracle" for d in diffs)
    text = nm.paired_table(diffs)
    assert "ΔSR" in text and "kiss-icp - oracle" in text and "-50.0" in text
    assert {"d_sr_p", "d_sr_p_holm", "d_spl_p", "d_spl_p_holm", "holm_family", "scenes"} <= set(k)
    assert k["holm_family"] == 2 * len(diffs) and k["scenes"] == 8
    assert all(d["d_sr_p_holm"] >= d["d_sr_p"] for d in diffs if math.isfinite(d["d_sr_p"]))


def _diff(name, d_sr, p_sr, d_spl, p_spl):
    return {"comparison": name, "planner": "astar", "family": "home", "episodes": 40, "scenes": 20,
            "d_sr": d_sr, "d_sr_lo": d_sr - 0.1, "d_sr_hi": d_sr + 0.1, "d_sr_p": p_sr,
            "d_spl": d_spl, "d_spl_lo": d_spl - 0.1, "d_spl_hi": d_spl + 0.1, "d_spl_p": p_spl}


def test_paired_table_marks_a_difference_only_where_the_holm_adjusted_p_is_below_alpha():
    """Raw p 0.02 and 0.04 are below 0.05 but not after Holm over the table's 6 tests; only p 0.001 (x 6) is."""
    diffs = [_diff("a - oracle", -0.30, 0.001, -0.20, 0.04), _diff("b - oracle", -0.15, 0.02, -0.05, 0.5),
             _diff("c - oracle", 0.0, 0.5, 0.01, 0.9)]
    [a, b, c] = nm.holm_rows(diffs)
    assert a["d_sr_p_holm"] == pytest.approx(0.006) and a["holm_family"] == 6
    assert b["d_sr_p_holm"] == pytest.approx(0.1) and a["d_spl_p_holm"] == pytest.approx(0.16)
    text = nm.paired_table(diffs)
    assert text.count("**") == 2 and "**-30.0**" in text  # one bold difference
    assert "| -15.0 |" in text and "| -20.0 |" in text  # raw p < 0.05, adjusted not: plain
    assert "[-40, -20]" in text  # the interval shown is the unadjusted one
    assert "ΔSR p (Holm)" in text and "0.006" in text and "0.100" in text
    cap = nm.paired_caption(diffs, "success rule `stop`")
    assert "all 6 tests in this table" in cap and "Holm-Bonferroni" in cap and "unadjusted" in cap
    assert "adjusted p < 0.05" in cap and "cluster bootstrap by scene" in cap
    # the family is the table: one row alone is its own family of 2 tests
    assert "**-15.0**" in nm.paired_table([diffs[1]])  # 0.02 x 2 = 0.04 < 0.05


def test_paired_differences_cluster_the_pairs_by_scene_and_give_the_same_table_in_any_order():
    """20 scenes x 2 pairs: the kiss-icp rows fail on 12 scenes (both pairs), so the difference is clustered."""
    rows = []
    for s in range(20):
        for q in range(2):
            pair = 2 * s + q
            rows += [_ep("astar", "oracle", pair, True, scene=s), _ep("astar", "kiss-icp", pair, s >= 12, scene=s)]
    diffs = nm.paired_differences(rows)
    [k] = diffs
    assert k["scenes"] == 20 and k["episodes"] == 40 and k["d_sr"] == pytest.approx(-0.6)
    assert k["d_sr_hi"] < 0 and k["d_sr_p_holm"] < 0.05 and "**-60.0**" in nm.paired_table(diffs)
    perm = np.random.default_rng(5).permutation(len(rows))
    assert nm.paired_differences([rows[i] for i in perm]) == diffs
    summ = nm.summarize(rows)
    assert nm.summarize([rows[i] for i in perm]) == summ
    kiss = next(r for r in summ if r["localizer"] == "kiss-icp")
    assert kiss["scenes"] == 20 and kiss["sr_cl_lo"] < kiss["sr"] < kiss["sr_cl_hi"]
    # scenes cluster the outcomes (both pairs of a scene alike): the scene interval is wider than the exact one
    assert kiss["sr_cl_hi"] - kiss["sr_cl_lo"] > kiss["sr_hi"] - kiss["sr_lo"]
    text = nm.metrics_table(summ)
    assert "SR 95% CI (scenes)" in text and "scenes" in text
    lines = "\n".join(nm.report_tables(summ, diffs))
    assert "episodes as independent" in lines and "all 2 tests in this table" in lines


def test_shortest_to_region_is_searched_once_per_episode_across_scene_objects(monkeypatch) -> None:
    """Every grid cell rebuilds its scene; the path of one (scene, start, goal, radius) is searched once, and a
    different scene (another seed) or radius is searched anew."""
    from types import SimpleNamespace

    import logogeo.sim.geodesic as geo
    from logogeo.sim import make_scene

    calls = []
    real = geo.shortest_to_region
    monkeypatch.setattr(geo, "shortest_to_region", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(nm, "_SHORTEST", {})
    ep = SimpleNamespace(start=np.array([0.0, 0.0, 0.0]), goal=np.array([1.5, 0.5, 0.0]))
    first = nm.shortest_to_region(make_scene("home", 3), ep, 1.0)
    assert nm.shortest_to_region(make_scene("home", 3), ep, 1.0) == first and len(calls) == 1
    nm.shortest_to_region(make_scene("home", 4), ep, 1.0)
    nm.shortest_to_region(make_scene("home", 3), ep, 0.5)
    assert len(calls) == 3
