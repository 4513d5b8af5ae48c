"""The Nav2-style ``astar`` planner: A* against brute force, the inflation layer, the persistent costmap
(marking, ray-traced clearing), the recoveries, the goal stop, and the registry's two classical names."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from test_planners import _camera, _frame_and_estimate, _mount, _wall_depth

import planners
from planners.astar import RECOVERIES, AStarConfig, Costmap, astar, inflate, octile
from planners.base import ConfigError, PlanStatus

NO_SPIN = {"initial_spin": 0.0}  # unit tests plan from the first frame (the look-around is tested on its own)


# ------------------------------------------------------------------------------ A*
def _brute_dijkstra(passable: np.ndarray, factor: np.ndarray, start: int, goal: int, res: float) -> float:
    """Textbook Dijkstra with a heap on the 8-connected grid, no corner cutting, cost = length x entered factor."""
    ny, nx = passable.shape
    dist = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, u = heapq.heappop(heap)
        if u in done:
            continue
        done.add(u)
        if u == goal:
            return d
        uy, ux = divmod(u, nx)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                vx, vy = ux + dx, uy + dy
                if (dx or dy) and 0 <= vx < nx and 0 <= vy < ny and passable[vy, vx]:
                    if dx and dy and not (passable[uy, vx] and passable[vy, ux]):
                        continue  # no corner cutting
                    v = vy * nx + vx
                    nd = d + res * math.hypot(dx, dy) * factor[vy, vx]
                    if nd < dist.get(v, math.inf):
                        dist[v] = nd
                        heapq.heappush(heap, (nd, v))
    return math.inf


def _check_path(nodes: np.ndarray, passable: np.ndarray, factor: np.ndarray, res: float) -> float:
    """The path is a chain of passable 8-neighbours without corner cuts; returns its cost."""
    nx = passable.shape[1]
    iy, ix = np.divmod(nodes, nx)
    assert passable[iy, ix].all()
    cost = 0.0
    for y0, x0, y1, x1 in zip(iy[:-1], ix[:-1], iy[1:], ix[1:]):
        assert max(abs(y1 - y0), abs(x1 - x0)) == 1
        assert passable[y0, x1] and passable[y1, x0]
        cost += res * math.hypot(x1 - x0, y1 - y0) * factor[y1, x1]
    return cost


@pytest.mark.parametrize("seed", range(40))
def test_astar_finds_the_shortest_8_connected_path(seed: int) -> None:
    from logogeo.sim.lattice import GridLattice

    rng = np.random.default_rng(seed)
    ny, nx = rng.integers(3, 16, size=2)
    passable = rng.random((ny, nx)) > rng.uniform(0.0, 0.45)
    factor = np.where(rng.random((ny, nx)) < 0.5, 1.0, rng.uniform(1.0, 4.0, (ny, nx)))
    start, goal = (int(v) for v in rng.choice(ny * nx, size=2, replace=False))
    passable.flat[start] = passable.flat[goal] = True
    res = 0.05
    lattice = GridLattice((int(ny), int(nx)), res)
    want = _brute_dijkstra(passable, factor, start, goal, res)
    for bound in (None, 0.0, want if math.isfinite(want) else None):  # the bound only changes the work, not the answer
        nodes, cost, settled = astar(lattice, passable, factor, start, goal, bound)
        if math.isinf(want):
            assert nodes is None and math.isinf(cost)
        else:
            assert nodes[0] == start and nodes[-1] == goal and settled >= len(nodes)
            assert cost == pytest.approx(want, rel=1e-9, abs=1e-12)
            assert _check_path(nodes, passable, factor, res) == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_astar_blocked_ends_and_the_heuristic() -> None:
    from logogeo.sim.lattice import GridLattice

    lattice = GridLattice((5, 5), 1.0)
    passable = np.ones((5, 5), bool)
    passable[2, 2] = False
    assert astar(lattice, passable, np.ones((5, 5)), 0, 12)[0] is None  # the goal is blocked
    h = octile((5, 5), 0, 1.0).reshape(5, 5)
    assert h[0, 0] == 0 and h[0, 4] == 4 and h[4, 4] == pytest.approx(4 * math.sqrt(2)) and h[2, 4] == pytest.approx(
        2 + 2 * math.sqrt(2))


def test_astar_settles_few_cells_towards_a_visible_goal() -> None:
    """The heuristic pays: in open space A* settles a thin band, Dijkstra the whole grid."""
    from logogeo.sim.lattice import GridLattice

    k = 120
    lattice = GridLattice(k, 0.05)
    passable, factor = np.ones((k, k), bool), np.ones((k, k))
    start, goal = 60 * k + 5, 60 * k + 115
    nodes, cost, settled = astar(lattice, passable, factor, start, goal)
    assert cost == pytest.approx(110 * 0.05)
    assert settled < 0.25 * k * k  # Dijkstra: all k * k


# ------------------------------------------------------------------------------ inflation layer
def test_inflation_costs_decay_from_the_inscribed_radius() -> None:
    c = AStarConfig(resolution=0.05, robot_radius=0.25, safety_margin=0.05, inflation_radius=0.8, cost_scaling=6.0,
                    cost_weight=4.0, unknown_cost=1.5)
    occ = np.zeros((41, 41), bool)
    occ[20, 20] = True
    known = np.ones_like(occ)
    known[:, :5] = False
    passable, factor, d = inflate(occ, known, c)
    row = d[20, 20:]  # metres from the obstacle along +x
    np.testing.assert_allclose(row, np.arange(21) * 0.05)
    inscribed = 0.3
    assert (~passable[20, 20:27]).all() and passable[20, 27:].all()  # lethal up to 0.30 m (6 cells)
    r = row[7:16]  # 0.35 ... 0.75 m
    np.testing.assert_allclose(factor[20, 27:36], 1.0 + 4.0 * np.exp(-6.0 * (r - inscribed)))
    assert (np.diff(factor[20, 26:36]) < 0).all()  # decays away from the obstacle
    np.testing.assert_allclose(factor[20, 37:], 1.0)  # beyond the inflation radius: plain length
    np.testing.assert_allclose(factor[0, :5], 1.5)  # unknown, far from the obstacle: unknown_cost
    assert inflate(np.zeros((3, 3), bool), np.ones((3, 3), bool), c)[0].all()  # no obstacle: all passable


# ------------------------------------------------------------------------------ the costmap
def _planner(**kw):
    p = planners.create("astar", **{**NO_SPIN, **kw})
    return p


def _occupied_at(p, xy) -> bool:
    ix, iy = p.map.cell(np.asarray(xy, float))
    return bool(p.map.occupied[iy - 1:iy + 2, ix - 1:ix + 2].any())


def test_costmap_marks_a_wall_where_it_is() -> None:
    cam, mount = _camera(), _mount()
    p = _planner()
    p.reset(cam, mount, np.array([5.0, 0.0]))
    depth = _wall_depth(cam, mount, wall_x=2.0, y_range=(-0.5, 0.5))
    for k in range(2):  # two frames of hits pass the occupied threshold
        p.plan(*_frame_and_estimate(depth, cam, mount, index=k))
    assert _occupied_at(p, (2.0, 0.0)) and _occupied_at(p, (2.0, 0.4))
    assert not _occupied_at(p, (1.5, 0.0)) and not _occupied_at(p, (2.0, 0.8))
    ix, iy = p.map.cell(np.array([1.5, 0.0]))
    assert p.map.known[iy, ix] and p.map.logodds[iy, ix] < 0  # the floor before the wall was seen: cleared


def test_costmap_keeps_an_obstacle_out_of_view() -> None:
    """Seen once, then out of view (the robot turned away): the obstacle stays in the map and in the plan."""
    cam, mount = _camera(), _mount()
    p = _planner(stall_steps=100, progress_steps=100)  # the test robot stands still: no recovery
    p.reset(cam, mount, np.array([4.0, 0.0]))
    wall = _wall_depth(cam, mount, wall_x=2.0, y_range=(-0.6, 0.6))
    for k in range(3):
        p.plan(*_frame_and_estimate(wall, cam, mount, index=k))
    floor = _wall_depth(cam, mount, wall_x=100.0)
    for k in range(3, 30):  # looking the other way: the wall's cells are never in view
        p.plan(*_frame_and_estimate(floor, cam, mount, xytheta=(0.0, 0.0, math.pi), index=k))
    assert _occupied_at(p, (2.0, 0.0))
    plan = p.plan(*_frame_and_estimate(floor, cam, mount, xytheta=(0.0, 0.0, math.pi), index=30))
    assert plan.status == PlanStatus.OK
    # the plan (current frame: the robot faces -x of the start frame) goes round the remembered wall
    from logogeo.lie.matrix import xytheta_act

    xy = np.asarray(xytheta_act(np.array([0.0, 0.0, math.pi]), plan.waypoints[:, :2]))
    crossing = np.abs(xy[:, 0] - 2.0) < 0.1
    assert crossing.any() and np.abs(xy[crossing, 1]).min() > 0.6 + 0.25


def test_ray_traced_clearing_removes_a_moved_obstacle() -> None:
    cam, mount = _camera(), _mount()
    p = _planner()
    p.reset(cam, mount, np.array([5.0, 0.0]))
    wall = _wall_depth(cam, mount, wall_x=2.0, y_range=(-0.5, 0.5))
    for k in range(5):
        p.plan(*_frame_and_estimate(wall, cam, mount, index=k))
    assert _occupied_at(p, (2.0, 0.0))
    floor = _wall_depth(cam, mount, wall_x=100.0)  # the obstacle has gone: the floor behind it is in view
    for k in range(5, 25):
        p.plan(*_frame_and_estimate(floor, cam, mount, index=k))
    assert not _occupied_at(p, (2.0, 0.0))


def test_clearing_spares_what_the_rays_pass_above() -> None:
    """A ray well above the floor proves nothing about a low obstacle: only the low end of a ray clears."""
    c = AStarConfig(**NO_SPIN)
    m = Costmap(c)
    ix, iy = m.cell(np.array([1.0, 0.0]))
    m.logodds[iy, ix] = 2.0
    camera = np.array([0.0, 0.0, 1.2])
    far = np.array([[4.0, 0.0, 0.0]])  # a floor point 4 m ahead: the ray is at 0.9 m above the cell at 1 m
    for _ in range(10):
        m.update(far, camera, np.zeros(3))
    assert m.logodds[iy, ix] == 2.0
    jx, jy = m.cell(np.array([3.5, 0.0]))  # near the ray's end (below clear_height): cleared
    assert m.known[jy, jx] and m.logodds[jy, jx] < 0


def test_clear_recovery_forgets_stale_cells_only() -> None:
    m = Costmap(AStarConfig(stale_steps=5, **NO_SPIN))
    ix, iy = m.cell(np.array([1.0, 0.0]))
    m.logodds[iy, ix], m.known[iy, ix], m.last_mark[iy, ix] = 2.0, True, m.step  # just marked: not stale
    assert m.clear(np.array([1.0, 0.0]), 0.5, "stale") == 0 and m.logodds[iy, ix] == 2.0
    m.step += 5
    assert m.clear(np.array([1.0, 0.0]), 0.5, "stale") == 1 and m.logodds[iy, ix] == 0
    m.logodds[iy, ix] = 2.0
    assert m.clear(np.array([1.0, 0.0]), 0.5, "all") == 1  # clear_all: back to unknown
    assert m.logodds[iy, ix] == 0 and not m.known[iy, ix]


# ------------------------------------------------------------------------------ planning, recoveries, goal
def test_astar_open_floor_and_round_a_wall() -> None:
    cam, mount = _camera(), _mount()
    p = _planner()
    p.reset(cam, mount, np.array([3.0, 0.0]))
    plan = p.plan(*_frame_and_estimate(_wall_depth(cam, mount, wall_x=100.0), cam, mount))
    assert plan.status == PlanStatus.OK
    np.testing.assert_allclose(plan.end, [3.0, 0.0], atol=0.06)
    assert np.abs(plan.waypoints[:, 1]).max() < 0.1 and plan.candidates.shape[0] == 0
    p.reset(cam, mount, np.array([3.0, 0.0]))
    depth = _wall_depth(cam, mount, wall_x=1.5, y_range=(-0.8, 0.8))
    for k in range(2):
        plan = p.plan(*_frame_and_estimate(depth, cam, mount, index=k))
    wp = plan.waypoints[:, :2]
    near_wall = np.abs(wp[:, 0] - 1.5) < 0.1
    assert near_wall.any() and np.abs(wp[near_wall, 1]).min() > 0.8 + 0.25
    np.testing.assert_allclose(plan.end, [3.0, 0.0], atol=0.06)


def test_plan_is_in_the_current_chassis_frame() -> None:
    cam, mount = _camera(), _mount()
    p = _planner()
    p.reset(cam, mount, np.array([3.0, 0.0]))
    plan = p.plan(*_frame_and_estimate(_wall_depth(cam, mount, wall_x=100.0), cam, mount,
                                       xytheta=(1.0, 0.0, math.pi / 2)))
    np.testing.assert_allclose(plan.goal, [0.0, -2.0], atol=1e-9)  # the goal is on the robot's right
    np.testing.assert_allclose(plan.end, [0.0, -2.0], atol=0.06)
    np.testing.assert_allclose(plan.waypoints[0, :2], 0.0, atol=1e-9)


def test_reached_within_the_stop_radius_and_the_map_still_updates() -> None:
    cam, mount = _camera(), _mount()
    p = _planner(goal_tolerance=0.25)
    p.reset(cam, mount, np.array([0.2, 0.0]))
    depth = _wall_depth(cam, mount, wall_x=2.0, y_range=(-0.5, 0.5))
    for k in range(2):
        plan = p.plan(*_frame_and_estimate(depth, cam, mount, index=k))
    assert plan.status == PlanStatus.REACHED and np.allclose(plan.waypoints, 0.0) and len(plan.waypoints) == 1
    assert _occupied_at(p, (2.0, 0.0))
    p.reset(cam, mount, np.array([0.3, 0.0]))
    assert p.plan(*_frame_and_estimate(depth, cam, mount)).status == PlanStatus.OK


def _box_in(p) -> None:
    """Obstacle cells on a ring of 0.4 m round the robot at the start (marked now: not stale)."""
    m = p.map
    th = np.linspace(0, 2 * np.pi, 400)
    ij = m.cell(np.stack([0.4 * np.cos(th), 0.4 * np.sin(th)], axis=-1))
    m.logodds[ij[:, 1], ij[:, 0]] = m.config.logodds_max
    m.known[ij[:, 1], ij[:, 0]] = True
    m.last_mark[ij[:, 1], ij[:, 0]] = m.step


def test_boxed_in_runs_the_recoveries_then_gives_up() -> None:
    cam, mount = _camera(), _mount()
    p = _planner(max_recoveries=4, escape_radius=0.0)
    p.reset(cam, mount, np.array([3.0, 0.0]))
    _box_in(p)
    blank = np.zeros((120, 160), np.float32)  # no depth: nothing is seen, nothing cleared
    plan = p.plan(*_frame_and_estimate(blank, cam, mount))
    # no path: "clear" (nothing stale yet) does not help, so "spin" turns in place towards the goal side
    assert plan.status == PlanStatus.NO_PATH and plan.info["recovery"] == ["clear", "spin"]
    assert np.allclose(plan.waypoints[:, :2], 0.0) and abs(plan.waypoints[-1, 2]) > 0.25
    assert p.mode == "spin" and p.recoveries == 2
    turned, k = 0.0, 1
    while p.mode == "spin":  # the spin runs until it has turned spin_angle
        turned += 0.05
        _box_in(p)
        p.plan(*_frame_and_estimate(blank, cam, mount, xytheta=(0.0, 0.0, turned), index=k))
        k += 1
    assert turned == pytest.approx(p.config.spin_angle, abs=0.1)
    # then back_up (no free way out of the ring: skipped), clear_all (forgets the ring: a path)
    plan = p.plan(*_frame_and_estimate(blank, cam, mount, xytheta=(0.0, 0.0, turned), index=k))
    assert plan.status == PlanStatus.OK and p.recoveries == 4
    _box_in(p)
    for j in range(1, 4):  # boxed in again with no recoveries left: give up and stop
        plan = p.plan(*_frame_and_estimate(blank, cam, mount, xytheta=(0.0, 0.0, turned), index=k + j))
        if plan.info.get("reason") == "gave up":
            break
    assert plan.status == PlanStatus.NO_PATH and plan.info["reason"] == "gave up" and p.mode == "gave_up"
    assert len(plan.waypoints) == 1 and np.allclose(plan.waypoints, 0.0)  # a stop


def test_stalled_robot_triggers_a_recovery() -> None:
    cam, mount = _camera(), _mount()
    p = _planner(recoveries=("spin",), stall_steps=5)
    p.reset(cam, mount, np.array([3.0, 0.0]))
    floor = _wall_depth(cam, mount, wall_x=100.0)
    statuses = [p.plan(*_frame_and_estimate(floor, cam, mount, index=k)).status for k in range(7)]
    assert statuses[:5] == [PlanStatus.OK] * 5 and statuses[5] == PlanStatus.NO_PATH and p.mode == "spin"


def test_back_up_heads_for_open_space_behind() -> None:
    """Boxed in a dead end (walls ahead and on both sides): back_up drives 0.5 m back out, the open way."""
    cam, mount = _camera(), _mount()
    p = _planner(recoveries=("back_up",), backup_distance=0.5)
    p.reset(cam, mount, np.array([3.0, 0.0]))
    m = p.map
    t = np.linspace(0, 1, 300)[:, None]
    for a, b in (((0.35, -0.45), (0.35, 0.45)), ((-1.0, 0.45), (0.35, 0.45)), ((-1.0, -0.45), (0.35, -0.45)),
                 ((-1.0, -0.45), (-1.0, 0.45))):
        ij = m.cell(np.asarray(a) + t * (np.asarray(b) - np.asarray(a)))
        m.logodds[ij[:, 1], ij[:, 0]] = m.config.logodds_max
        m.last_mark[ij[:, 1], ij[:, 0]] = m.step
    plan = p.plan(*_frame_and_estimate(np.zeros((120, 160), np.float32), cam, mount))
    assert plan.status == PlanStatus.NO_PATH and plan.info["recovery"] == ["back_up"] and p.mode == "back_up"
    np.testing.assert_allclose(p._target, [-0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(plan.end, p._target, atol=1e-9)  # identity pose: start frame = current frame


def test_initial_spin_looks_around_first_and_stops_facing_the_path() -> None:
    cam, mount = _camera(), _mount()
    floor = _wall_depth(cam, mount, wall_x=100.0)
    p = planners.create("astar", initial_spin=5.0, spin_min=2.0)
    goal = np.array([-0.83, 1.82])  # bearing 2 rad: the look-around turns right, the long way round to it
    p.reset(cam, mount, goal)
    plan = p.plan(*_frame_and_estimate(floor, cam, mount))
    assert p.mode == "spin" and plan.waypoints[-1, 2] < 0 and np.allclose(plan.waypoints[:, :2], 0.0)
    heading, k = 0.0, 1
    while p.mode == "spin" and k < 200:
        heading -= 0.05
        plan = p.plan(*_frame_and_estimate(floor, cam, mount, xytheta=(0.0, 0.0, heading), index=k))
        k += 1
    # it stopped once the path to the goal (open floor: straight at it) lay within 1 rad ahead, after > 2 rad
    assert plan.status == PlanStatus.OK and -heading == pytest.approx(2 * math.pi - 2.0 - 1.0, abs=0.1)


# ------------------------------------------------------------------------------ config and registry
def test_registry_has_both_classical_names() -> None:
    assert {"astar", "dijkstra"} <= set(planners.available())
    a, d = planners.create("astar"), planners.create("dijkstra")
    assert type(a).__name__ == "AStarPlanner" and type(d).__name__ == "DijkstraPlanner"
    assert planners.config_class("astar") is AStarConfig
    assert planners.config_class("dijkstra").__name__ == "DijkstraConfig"
    assert planners.uses_localizer("astar") and planners.uses_localizer("dijkstra")
    assert AStarConfig().recoveries == RECOVERIES


@pytest.mark.parametrize("bad, match", [
    ({"recoveries": ("spin", "dance")}, "unknown recoveries"),
    ({"z_min": 1.0, "z_max": 0.5}, "z_min"),
    ({"inflation_radius": 0.2}, "inscribed"),
    ({"resolution": 0.0}, "resolution"),
    ({"occupied_logodds": 5.0}, "logodds"),
    ({"window_size": 100.0}, "window_size"),
    ({"max_recoveries": -1}, "max_recoveries"),
    ({"histroy": 3}, "unknown config key"),
])
def test_astar_config_errors_are_clear(bad, match) -> None:
    with pytest.raises(ConfigError, match=match):
        planners.create("astar", **bad)
