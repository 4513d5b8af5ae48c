"""Planner protocol, registry, configs, the dijkstra planner on synthetic frames, and the drifted localizer
(the Nav2-style ``astar`` has its own tests/test_astar.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import planners
from planners.base import ConfigError, Plan, Planner, PlanStatus


# ------------------------------------------------------------------------------ fixtures
def _camera():
    from logogeo.camera import PinholeCamera

    return PinholeCamera.from_fov(160, 120, math.radians(58.0))


def _mount():
    from logogeo.mount import CameraMount

    return CameraMount(height=0.6, pitch=math.radians(10.0))


def _wall_depth(camera, mount, wall_x: float, y_range: tuple[float, float] = (-10.0, 10.0)) -> np.ndarray:
    """Depth of a flat floor plus a wall ``x = wall_x`` (chassis frame) spanning ``y_range``, 2 m tall."""
    R = mount.R_base_cam
    t = np.array([mount.forward, 0.0, mount.height])
    rays = camera.rays.astype(np.float64) @ R.T  # ray directions in the chassis frame (per unit camera z)
    depth = np.zeros(rays.shape[:2])
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = np.where(rays[..., 2] < 0, -t[2] / rays[..., 2], np.inf)
        s_wall = np.where(rays[..., 0] > 0, (wall_x - t[0]) / rays[..., 0], np.inf)
    hit = t + s_wall[..., None] * rays
    wall_ok = (hit[..., 1] >= y_range[0]) & (hit[..., 1] <= y_range[1]) & (hit[..., 2] <= 2.0) & (hit[..., 2] >= 0)
    s_wall = np.where(wall_ok, s_wall, np.inf)
    s = np.minimum(s_floor, s_wall)
    depth = np.where(np.isfinite(s) & (s < 20), s, 0.0)  # camera z = 1 per ray unit: s is the depth
    return depth.astype(np.float32)


def _frame_and_estimate(depth, camera, mount, xytheta=(0.0, 0.0, 0.0), index=0):
    from localizers.base import Estimate, Status
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE2, SE3

    T_world_base = SE3.from_planar(SE2.from_xytheta(*xytheta))
    T_world_cam = mount.camera_from_base(T_world_base)
    frame = RGBDFrame(timestamp=0.1 * index, rgb=np.zeros(depth.shape + (3,), np.uint8), depth=depth, camera=camera,
                      T_world_cam=T_world_cam, index=index)
    est = Estimate(T_world_cam=T_world_cam, status=Status.TRACKING, seconds=0.0, T_world_base=T_world_base,
                   planar=T_world_base.to_planar(), mount=mount, index=index)
    return frame, est


# ------------------------------------------------------------------------------ registry and configs
def test_registry_lists_astar_and_learned_names():
    assert {"astar", "dijkstra"} <= set(planners.available())
    assert {"astar", "dijkstra", "diffusion", "logoplanner"} <= set(planners.registered())
    p = planners.create("dijkstra", history=10)
    assert isinstance(p, Planner) and isinstance(planners.create("astar"), Planner)
    assert p.config.history == 10
    assert planners.config_class("astar").__name__ == "AStarConfig"
    assert planners.config_class("dijkstra").__name__ == "DijkstraConfig"


def test_unknown_name_and_key_errors_are_clear():
    with pytest.raises(KeyError, match="registered"):
        planners.create("nope")
    with pytest.raises(ConfigError, match="valid keys"):
        planners.create("dijkstra", histroy=3)
    with pytest.raises(ConfigError, match="must be an int"):
        planners.create("dijkstra", history="3")
    with pytest.raises(ConfigError):
        planners.create("dijkstra", z_min=2.0, z_max=1.0)
    planners.create("dijkstra", resolution=1)  # ints are accepted for floats
    planners.create("astar", resolution=1)


def test_register_a_planner_by_name():
    planners.register("astar-copy", "planners.astar:AStarPlanner")
    try:
        assert "astar-copy" in planners.available()
        assert type(planners.create("astar-copy")).__name__ == "AStarPlanner"
    finally:
        from planners import base

        base._REGISTRY.pop("astar-copy")
    with pytest.raises(ValueError):
        planners.register("bad", "no_colon")


def test_missing_module_is_not_available():
    planners.register("ghost", "planners.ghost_module:Ghost")
    try:
        assert "ghost" not in planners.available()
        with pytest.raises(ImportError, match="does not exist"):
            planners.create("ghost")
    finally:
        from planners import base

        base._REGISTRY.pop("ghost")


def test_plan_validates_shapes():
    p = Plan(np.zeros((3, 3)))
    assert p.candidates.shape == (0, 0, 3) and p.scores.shape == (0,)
    assert p.se2.shape == (3,)
    with pytest.raises(ValueError):
        Plan(np.zeros((3, 2)))
    with pytest.raises(ValueError):
        Plan(np.zeros((2, 3)), candidates=np.zeros((2, 4, 3)), scores=np.zeros(3))


def test_plan_before_reset_raises():
    cam, mount = _camera(), _mount()
    frame, est = _frame_and_estimate(np.zeros((120, 160), np.float32), cam, mount)
    with pytest.raises(RuntimeError, match="reset"):
        planners.create("astar").plan(frame, est)
    with pytest.raises(RuntimeError, match="reset"):
        planners.create("dijkstra").plan(frame, est)


# ------------------------------------------------------------------------------ dijkstra (the simple classical row)
def test_dijkstra_open_floor_goes_straight_to_the_goal():
    cam, mount = _camera(), _mount()
    depth = _wall_depth(cam, mount, wall_x=100.0)  # floor only
    p = planners.create("dijkstra")
    p.reset(cam, mount, np.array([3.0, 0.0]))
    frame, est = _frame_and_estimate(depth, cam, mount)
    plan = p.plan(frame, est)
    assert plan.status == PlanStatus.OK
    np.testing.assert_allclose(plan.end, [3.0, 0.0], atol=0.06)
    assert np.abs(plan.waypoints[:, 1]).max() < 0.1
    assert plan.candidates.shape[0] == 0 and plan.scores.shape == (0,)
    np.testing.assert_allclose(plan.goal, [3.0, 0.0])


def test_dijkstra_goes_round_a_wall():
    cam, mount = _camera(), _mount()
    depth = _wall_depth(cam, mount, wall_x=1.5, y_range=(-0.8, 0.8))
    p = planners.create("dijkstra")
    p.reset(cam, mount, np.array([3.0, 0.0]))
    frame, est = _frame_and_estimate(depth, cam, mount)
    plan = p.plan(frame, est)
    assert plan.status == PlanStatus.OK
    wp = plan.waypoints[:, :2]
    near_wall = np.abs(wp[:, 0] - 1.5) < 0.1
    assert near_wall.any()
    # where the path crosses the wall's line it passes beyond the wall's end plus the robot radius
    assert np.abs(wp[near_wall, 1]).min() > 0.8 + 0.25
    np.testing.assert_allclose(plan.end, [3.0, 0.0], atol=0.06)


def test_dijkstra_goal_in_the_current_frame_uses_the_estimate():
    cam, mount = _camera(), _mount()
    depth = _wall_depth(cam, mount, wall_x=100.0)
    p = planners.create("dijkstra")
    p.reset(cam, mount, np.array([3.0, 0.0]))
    frame, est = _frame_and_estimate(depth, cam, mount, xytheta=(1.0, 0.0, math.pi / 2))
    plan = p.plan(frame, est)
    np.testing.assert_allclose(plan.goal, [0.0, -2.0], atol=1e-9)  # the goal is now on the robot's right


def test_dijkstra_far_goal_gets_a_straight_tail_and_reached_goal_stops():
    cam, mount = _camera(), _mount()
    depth = _wall_depth(cam, mount, wall_x=100.0)
    p = planners.create("dijkstra", half_size=3.0)
    p.reset(cam, mount, np.array([8.0, 1.0]))
    frame, est = _frame_and_estimate(depth, cam, mount)
    plan = p.plan(frame, est)
    assert plan.info["goal_inside"] is False
    np.testing.assert_allclose(plan.end, [8.0, 1.0], atol=0.06)
    p.reset(cam, mount, np.array([0.1, 0.0]))
    plan = p.plan(frame, est)
    assert plan.status == PlanStatus.REACHED


def test_dijkstra_walled_in_turns_in_place():
    cam, mount = _camera(), _mount()
    p = planners.create("dijkstra", escape_radius=0.0)
    p.reset(cam, mount, np.array([3.0, 0.0]))
    # put obstacle points all round the robot directly into the map
    th = np.linspace(0, 2 * np.pi, 400)
    ring = np.stack([0.4 * np.cos(th), 0.4 * np.sin(th), np.full_like(th, 0.5)], axis=-1)
    p.map.frames.append(np.concatenate([ring, ring]))
    p.map.seen.append(np.zeros((0, 3)))
    frame, est = _frame_and_estimate(np.zeros((120, 160), np.float32), cam, mount)
    plan = p.plan(frame, est)
    assert plan.status == PlanStatus.NO_PATH
    assert np.allclose(plan.waypoints[:, :2], 0.0) and abs(plan.waypoints[-1, 2]) > 0.5


def test_dijkstra_map_follows_the_estimated_pose():
    """Points seen from one pose land where the estimate says once the robot has moved (drift moves them)."""
    cam, mount = _camera(), _mount()
    p = planners.create("dijkstra")
    p.reset(cam, mount, np.array([5.0, 0.0]))
    depth = _wall_depth(cam, mount, wall_x=2.0)
    frame, est = _frame_and_estimate(depth, cam, mount)
    p.plan(frame, est)
    occ0, _ = p.local_grid(est.T_world_base.as_matrix())
    _, est1 = _frame_and_estimate(depth, cam, mount, xytheta=(1.0, 0.0, 0.0))
    occ1, grid = p.local_grid(est1.T_world_base.as_matrix())
    # the wall at x = 2 (start frame) is at x = 1 in the frame of a robot 1 m further on
    xs0 = grid.cell_to_world(np.argwhere(occ0)[:, ::-1])[:, 0]
    xs1 = grid.cell_to_world(np.argwhere(occ1)[:, ::-1])[:, 0]
    assert abs(np.median(xs0) - np.median(xs1) - 1.0) < 0.06


def test_dijkstra_history_forgets_old_frames():
    cam, mount = _camera(), _mount()
    p = planners.create("dijkstra", history=2)
    p.reset(cam, mount, np.array([5.0, 0.0]))
    depth = _wall_depth(cam, mount, wall_x=2.0, y_range=(-0.5, 0.5))
    for k in range(4):
        frame, est = _frame_and_estimate(depth, cam, mount, index=k)
        p.plan(frame, est)
    assert len(p.map.frames) == 2


# ------------------------------------------------------------------------------ controller
def test_pure_pursuit_commands():
    from eval.controller import PurePursuit

    c = PurePursuit()
    straight = np.stack([np.linspace(0, 2, 21), np.zeros(21), np.zeros(21)], axis=-1)
    v, w = c.command(straight)
    assert v == pytest.approx(c.config.v_max) and abs(w) < 1e-9
    left = np.stack([np.linspace(0, 1, 11), np.linspace(0, 1, 11), np.full(11, np.pi / 4)], axis=-1)
    v, w = c.command(left)
    assert v > 0 and w > 0
    behind = np.stack([np.linspace(0, -2, 21), np.zeros(21), np.full(21, np.pi)], axis=-1)
    v, w = c.command(behind)
    assert v == 0.0 and abs(w) == pytest.approx(c.config.w_max)
    spin = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -0.3]])
    assert c.command(spin) == (0.0, -c.config.w_max)
    assert c.command(np.zeros((1, 3))) == (0.0, 0.0)


# ------------------------------------------------------------------------------ drifted localizer
def _line_frames(n: int = 60, step: float = 0.05):
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE2, SE3

    cam, mount = _camera(), _mount()
    frames = []
    for k in range(n):
        T_wb = SE3.from_planar(SE2.from_xytheta(k * step, 0.02 * k * step, 0.01 * k))
        frames.append(RGBDFrame(timestamp=0.1 * k, rgb=np.zeros((120, 160, 3), np.uint8),
                                depth=np.ones((120, 160), np.float32), camera=cam,
                                T_world_cam=mount.camera_from_base(T_wb), index=k))
    return cam, mount, frames


def test_drifted_zero_strength_is_the_oracle_and_drift_grows():
    import localizers.base as lb
    import localizers.drifted  # noqa: F401  (registers "drifted")

    cam, mount, frames = _line_frames()
    ora = lb.create("oracle")
    d0 = lb.create("drifted", strength_pct=0.0)
    d10 = lb.create("drifted", strength_pct=10.0, seed=3)
    for loc in (ora, d0, d10):
        loc.reset(cam, mount)
    errs = []
    for f in frames:
        a, b, c = ora.update(f), d0.update(f), d10.update(f)
        np.testing.assert_allclose(a.T_world_cam.as_matrix(), b.T_world_cam.as_matrix(), atol=1e-9)
        errs.append(float(np.hypot(*(a.planar.xytheta[:2] - c.planar.xytheta[:2]))))
        # the drifted estimate stays on the ground, yaw-free
        assert abs(c.T_world_base.translation[2]) < 1e-9
    assert errs[0] == 0.0 and errs[-1] > 0.0
    # reset restarts the same walk
    d10.reset(cam, mount)
    again = [d10.update(f) for f in frames][-1]
    assert float(np.hypot(*(again.planar.xytheta[:2] - ora.update(frames[-1]).planar.xytheta[:2]))) == \
        pytest.approx(errs[-1], abs=1e-9)


def test_drifted_strength_matches_rpe_per_metre():
    """Averaged over seeds, the RMS error over 1 m of travel is about strength_pct percent."""
    import localizers.base as lb
    import localizers.drifted  # noqa: F401

    cam, mount, frames = _line_frames(n=21, step=0.05)  # 1 m
    errs = []
    for seed in range(80):
        loc = lb.create("drifted", strength_pct=5.0, rot_deg_per_pct=0.0, seed=seed)
        loc.reset(cam, mount)
        est = [loc.update(f) for f in frames][-1]
        true = frames[-1].T_world_cam
        errs.append(float(np.linalg.norm(est.T_world_cam.translation[:2] - true.translation[:2])))
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert 0.035 < rms < 0.065  # 5 % of 1 m


def test_drifted_bad_config():
    import localizers.base as lb
    import localizers.drifted  # noqa: F401

    with pytest.raises(lb.ConfigError):
        lb.create("drifted", strength_pct=-1.0)


# ------------------------------------------------------------------------------ the grid graph (one home)
def test_grid_lattice_full_and_pruned_graphs_agree_and_never_cut_corners():
    from scipy.sparse.csgraph import dijkstra

    from logogeo.sim.lattice import GridLattice, clearance_factor, trace_path

    rng = np.random.default_rng(3)
    passable = rng.random((9, 12)) > 0.25
    passable[0, 0] = passable[0, 1] = True
    factor = clearance_factor(rng.uniform(0.0, 1.0, (9, 12)), 0.5, 3.0)
    lat = GridLattice((9, 12), 0.05)
    full = dijkstra(lat.graph(passable, factor), directed=True, indices=0)
    pruned_G = lat.pruned(passable, factor)
    pruned, pred = dijkstra(pruned_G, directed=True, indices=0, return_predecessors=True)
    np.testing.assert_array_equal(full, pruned)
    assert np.isfinite(pruned_G.data).all()
    target = int(np.flatnonzero(np.isfinite(pruned))[-1])
    nodes = trace_path(pred, 0, target)
    iy, ix = np.divmod(nodes, 12)
    assert nodes[0] == 0 and nodes[-1] == target and passable[iy, ix].all()
    for (y0, x0), (y1, x1) in zip(zip(iy[:-1], ix[:-1]), zip(iy[1:], ix[1:])):
        assert max(abs(y1 - y0), abs(x1 - x0)) == 1 and passable[y0, x1] and passable[y1, x0]
    np.testing.assert_allclose(clearance_factor(np.array([0.0, 0.25, 0.5, 2.0]), 0.5, 3.0), [4.0, 1.75, 1.0, 1.0])


def test_astar_and_the_world_planner_use_the_one_grid_graph():
    import inspect

    import logogeo.sim.planning as sim_planning
    import planners.astar as astar
    import planners.dijkstra as dijkstra

    for mod in (astar, dijkstra, sim_planning):
        src = inspect.getsource(mod)
        assert "GridLattice" in src and "_OFFSETS" not in src and "class _Lattice" not in src
