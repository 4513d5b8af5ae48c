"""Tests of the embedded world without rendering: scenes, grids, planning, episodes, collisions, noise."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("scipy")

from logogeo.sim import (  # noqa: E402
    Limits,
    NoiseSpec,
    OccupancyGrid,
    RobotSpec,
    kinect_sigma,
    make_scene,
    navigation_grid,
    noisy_odometry,
    plan_path,
    sample_episode,
    time_parameterize,
    unicycle,
)
from logogeo.sim.noise import add_depth_noise, relative_increments  # noqa: E402


def test_import_logogeo_does_not_import_mujoco() -> None:
    code = (
        "import sys, logogeo, logogeo.sim\n"
        "from logogeo.sim import make_scene, plan_path, sample_episode, OccupancyGrid\n"
        "import numpy as np\n"
        "s = make_scene('home', 1); sample_episode(s, np.random.default_rng(0))\n"
        "assert 'mujoco' not in sys.modules, 'mujoco imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("family", ["home", "commercial"])
def test_scene_mjcf_is_deterministic(family: str) -> None:
    a = make_scene(family, 5)
    b = make_scene(family, 5)
    assert a.mjcf.encode() == b.mjcf.encode()
    assert make_scene(family, 6).mjcf != a.mjcf
    assert a.describe()["family"] == family
    assert 'texuniform="false"' in a.mjcf and "builtin=" in a.mjcf
    # one material per geom (plus floor and ceiling)
    assert len(a.materials) == len(a.primitives) + 2


@pytest.mark.parametrize("layout", ["office", "supermarket", "hospital", "library"])
def test_commercial_layouts_have_room_to_drive(layout: str) -> None:
    s = make_scene("commercial", 3, layout=layout)
    assert s.layout == layout
    g = navigation_grid(s)
    labels, n = g.components()
    assert n >= 1
    biggest = np.bincount(labels[labels > 0]).max() * g.resolution**2
    assert biggest > 40.0  # m^2 of connected free space


def test_low_texture_option() -> None:
    s = make_scene("home", 2, low_texture=True)
    assert 'builtin="flat"' in s.mjcf and 'mark="random"' not in s.mjcf
    assert 'mark="random"' in make_scene("home", 2).mjcf


def test_grid_world_cell_round_trip_and_inflation() -> None:
    occ = np.zeros((40, 60), dtype=bool)
    occ[20, 30] = True
    g = OccupancyGrid(occ, np.array([-1.0, 2.0]), 0.05)
    xy = g.cell_to_world(np.array([30, 20]))
    np.testing.assert_allclose(xy, [-1.0 + 30.5 * 0.05, 2.0 + 20.5 * 0.05])
    np.testing.assert_array_equal(g.world_to_cell(xy), [30, 20])
    assert not g.is_free(xy) and g.is_free(xy + 0.2)
    assert not g.is_free(np.array([-5.0, 0.0]))  # outside: not free
    gi = g.inflate(0.26)
    d = np.hypot(*(np.indices(occ.shape)[::-1] - np.array([30, 20])[:, None, None])) * 0.05
    iy, ix = np.indices(occ.shape)
    border = np.minimum.reduce([ix + 1, 60 - ix, iy + 1, 40 - iy]) * 0.05  # outside the grid is occupied
    np.testing.assert_array_equal(gi.occupied, (d <= 0.26 + 1e-9) | (border <= 0.26 + 1e-9))


def test_grid_matches_primitive_footprints() -> None:
    s = make_scene("home", 0)
    g = s.grid()
    rng = np.random.default_rng(0)
    for p in s.primitives:
        if p.role == "lintel":
            assert p.z_range[0] > 2.0
            continue
        # the footprint centre is occupied; a point just outside the footprint disc may be free
        assert not g.is_free(np.array(p.pos[:2]))
    # random cells: free <=> no footprint contains the cell centre (up to the half-cell raster pad)
    free = np.argwhere(g.free)
    for iy, ix in free[rng.integers(len(free), size=200)]:
        c = g.cell_to_world(np.array([ix, iy]))
        for p in s.primitives:
            if p.role == "lintel":
                continue
            dx, dy = c[0] - p.pos[0], c[1] - p.pos[1]
            if p.kind == "cylinder":
                assert math.hypot(dx, dy) > p.size[0]
            else:
                u = math.cos(p.yaw) * dx + math.sin(p.yaw) * dy
                v = -math.sin(p.yaw) * dx + math.cos(p.yaw) * dy
                assert abs(u) > p.size[0] or abs(v) > p.size[1]


def test_plan_path_simple_corridor_and_unreachable() -> None:
    occ = np.zeros((60, 100), dtype=bool)
    occ[:, 50] = True
    occ[25:35, 50] = False  # a door in the wall
    g = OccupancyGrid(occ, np.zeros(2), 0.05).inflate(0.1)
    p = plan_path(g, np.array([0.5, 0.5]), np.array([4.5, 2.5]))
    assert p is not None
    assert g.is_free(p.xy).all()
    np.testing.assert_allclose(p.xy[0], [0.525, 0.525], atol=0.03)
    assert p.length <= p.geodesic + 1e-9
    occ2 = occ.copy()
    occ2[:, 50] = True
    g2 = OccupancyGrid(occ2, np.zeros(2), 0.05).inflate(0.1)
    assert plan_path(g2, np.array([0.5, 0.5]), np.array([4.5, 2.5])) is None


def _check_limits(poses: np.ndarray, limits: Limits) -> None:
    inc = relative_increments(poses)
    dt = 1.0 / limits.rate
    # and not absurdly slow: at most twice the time at the speed and turning limits, plus 5 s
    length, turn = np.hypot(inc[:, 0], inc[:, 1]).sum(), np.abs(inc[:, 2]).sum()
    assert len(poses) * dt <= 2 * length / limits.v_max + 2 * turn / limits.w_eff + 5.0
    assert np.abs(inc[:, 2]).max() <= limits.turn_per_frame + 1e-9
    assert np.abs(inc[:, 2]).max() <= limits.w_max * dt + 1e-9
    assert np.hypot(inc[:, 0], inc[:, 1]).max() <= limits.v_max * dt + 1e-9
    assert inc[:, 0].min() >= -1e-9  # never backwards
    assert np.abs(inc[:, 1]).max() < 0.01  # (almost) no sideways motion: a unicycle


@pytest.mark.parametrize("family", ["home", "commercial"])
def test_goal_episode_is_valid(family: str) -> None:
    scene = make_scene(family, 11)
    robot = RobotSpec()
    limits = Limits()
    for k in range(3):
        ep = sample_episode(scene, np.random.default_rng(k), robot=robot, limits=limits)
        grid = navigation_grid(scene, robot)
        assert grid.is_free(ep.path).all()
        assert grid.is_free(ep.poses[:, :2]).all()
        assert 4.0 <= ep.geodesic <= 10.0 + 1e-9
        np.testing.assert_allclose(ep.poses[-1, :2], ep.goal, atol=1e-6)
        np.testing.assert_allclose(ep.poses[0], ep.start)
        d = ep.path[5] - ep.path[0]
        assert abs(math.remainder(math.atan2(d[1], d[0]) - ep.start[2], math.tau)) < 0.2  # heading from the path
        np.testing.assert_allclose(np.diff(ep.timestamps), 0.1, atol=1e-12)
        _check_limits(ep.poses, limits)


def test_loop_episode_returns_to_start_and_repeats_its_first_leg() -> None:
    scene = make_scene("home", 4)
    ep = sample_episode(scene, np.random.default_rng(1), kind="loop")
    assert ep.kind == "loop" and len(ep.waypoints) == 4
    np.testing.assert_allclose(ep.waypoints[2], ep.start[:2], atol=1e-9)
    np.testing.assert_allclose(ep.waypoints[3], ep.waypoints[0], atol=1e-9)
    back = np.linalg.norm(ep.poses[:, :2] - ep.start[:2], axis=1)
    assert back[len(back) // 2 :].min() < 0.06  # passes the start again on the way
    np.testing.assert_allclose(ep.poses[-1, :2], ep.waypoints[0], atol=0.06)
    far = np.linalg.norm(ep.poses[:, :2] - ep.start[:2], axis=1).max()
    assert far > 1.0
    assert navigation_grid(scene).is_free(ep.path).all()
    _check_limits(ep.poses, Limits())


def test_time_parameterize_turns_on_the_spot_at_cusps() -> None:
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    from logogeo.sim.planning import _resample

    tp = time_parameterize(_resample(xy, 0.02))
    _check_limits(tp.poses, Limits())
    assert abs(abs(math.remainder(tp.poses[-1, 2] - tp.poses[0, 2], math.tau)) - math.pi) < 1e-6
    assert tp.t[-1] >= math.pi / Limits().w_eff  # the half turn takes its time


def test_unicycle_exact() -> None:
    p = unicycle(np.array([0.0, 0.0, 0.0]), 0.5, 0.5, math.pi)  # quarter circle of radius 1
    np.testing.assert_allclose(p, [1.0, 1.0, math.pi / 2], atol=1e-12)
    p = unicycle(np.array([0.0, 0.0, 0.0]), 0.5, 0.5, 2 * math.pi)  # half circle
    np.testing.assert_allclose(p, [0.0, 2.0, math.pi], atol=1e-12)
    np.testing.assert_allclose(unicycle(np.array([1.0, 2.0, math.pi / 2]), 0.3, 0.0, 2.0), [1.0, 2.6, math.pi / 2],
                               atol=1e-12)


def test_noise_models() -> None:
    np.testing.assert_allclose(kinect_sigma(np.array([0.4, 2.4])), [0.0012, 0.0012 + 0.0019 * 4])
    rng = np.random.default_rng(0)
    depth = np.full((100, 100), 3.0, dtype=np.float32)
    depth[:10] = 0
    spec = NoiseSpec(depth_dropout=0.05)
    noisy = add_depth_noise(depth, rng, spec)
    assert (noisy[:10] == 0).all()
    valid = noisy[10:] > 0
    assert 0.9 < valid.mean() < 0.99
    assert abs(np.std(noisy[10:][valid] - 3.0) - kinect_sigma(3.0)) < 0.001
    inc = np.tile([0.05, 0.0, 0.02], (1000, 1))
    odo = noisy_odometry(inc, rng, spec)
    assert 0 < np.std(odo[:, 0] - 0.05) < 0.01
    assert not np.allclose(odo, inc)


# --------------------------------------------------------------------------- MuJoCo (no rendering)
@pytest.fixture(scope="module")
def home_world():  # type: ignore[no-untyped-def]
    pytest.importorskip("mujoco")
    from logogeo.sim import World

    scene = make_scene("home", 0)
    w = World(scene, render=False)
    yield w
    w.close()


def test_collision_query_matches_inflated_grid(home_world) -> None:  # type: ignore[no-untyped-def]
    w = home_world
    grid = navigation_grid(w.scene, w.robot)
    rng = np.random.default_rng(3)
    free = np.argwhere(grid.free)
    for iy, ix in free[rng.integers(len(free), size=300)]:
        xy = grid.cell_to_world(np.array([ix, iy]))
        assert not w.collides(np.array([xy[0], xy[1], rng.uniform(-3, 3)]))
    for p in w.scene.primitives:
        if p.role == "furniture":
            assert w.collides(np.array([p.pos[0], p.pos[1], 0.0]))


def test_step_reports_collision_and_never_passes_through(home_world) -> None:  # type: ignore[no-untyped-def]
    w = home_world
    x0, y0, x1, y1 = w.scene.bounds
    grid = navigation_grid(w.scene, w.robot)
    # drive straight at the outer wall (+x) from a free cell
    free = np.argwhere(grid.free)
    iy, ix = free[np.argmax(free[:, 1])]  # the free cell with the largest x
    start = grid.cell_to_world(np.array([ix, iy])) - np.array([0.8, 0.0])
    assert not w.reset(np.array([start[0], start[1], 0.0]))
    hits = 0
    for _ in range(60):
        before = w.pose
        if w.step(0.5, 0.0, 0.1):
            hits += 1
            np.testing.assert_array_equal(w.pose, before)  # refused, not passed through
        assert not w.collides(w.pose)
        assert w.pose[0] + w.robot.radius <= x1 + 1e-6
    assert hits > 0 and w.collisions == hits
    assert w.clearance(w.pose) < 0.03  # it stopped against the wall
    # free motion follows the unicycle, with the limits applied
    p0 = w.pose
    w.set_pose(np.array([start[0], start[1], math.pi]))
    assert not w.step(2.0, 5.0, 0.1)
    np.testing.assert_allclose(w.pose, unicycle(np.array([start[0], start[1], math.pi]), 0.5, 0.6, 0.1), atol=1e-12)
    del p0
