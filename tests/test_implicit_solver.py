"""The implicit localizer's solver head (localizers/implicit/solver.py, solver_head.py): the weighted planar
Procrustes, the Gauss-Newton step, the torch and numpy paths, and the localizer with ``pose_head="solver"`` on a
ray-cast synthetic sequence (no data files)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logogeo.lie.matrix import wrap_angle, xytheta_act, xytheta_act_inverse

torch = pytest.importorskip("torch")
pytest.importorskip("cv2")

from localizers.implicit.solver import (  # noqa: E402
    DYNAMIC_FEATURES,
    STATIC_FEATURES,
    SolverSettings,
    gauss_newton_step,
    planar_procrustes,
    reprojection,
    solve,
)
from localizers.implicit.solver_train import WeightNet, numpy_weights  # noqa: E402
from logogeo.mount import mount_matrix  # noqa: E402


def _scene(x: np.ndarray, n: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points in the previous chassis frame (in front of the camera) and the same points in the current one."""
    rng = np.random.default_rng(seed)
    p0 = np.column_stack([rng.uniform(1.0, 4.0, n), rng.uniform(-1.5, 1.5, n), rng.uniform(0.0, 1.5, n)])
    p1 = np.column_stack([xytheta_act_inverse(x, p0[:, :2]), p0[:, 2]])
    return p0, p1


def _close(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    d = np.asarray(a, float) - np.asarray(b, float)
    d[..., 2] = wrap_angle(d[..., 2])
    np.testing.assert_allclose(d, 0.0, atol=atol)


def test_procrustes_recovers_a_known_increment_and_ignores_zero_weight_outliers() -> None:
    x = np.array([0.05, -0.02, 0.04])
    p0, p1 = _scene(x)
    _close(planar_procrustes(p1[:, :2], p0[:, :2], np.ones(len(p0))), x, 1e-12)
    bad = p0.copy()
    bad[:10, :2] += np.random.default_rng(1).normal(0, 0.5, (10, 2))  # outliers
    w = np.ones(len(p0))
    w[:10] = 0.0
    _close(planar_procrustes(p1[:, :2], bad[:, :2], w), x, 1e-12)
    assert np.abs(planar_procrustes(p1[:, :2], bad[:, :2], np.ones(len(p0))) - x).max() > 1e-3


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.integers(3, 50), st.integers(0, 2**16))
def test_procrustes_property(tx: float, ty: float, yaw: float, n: int, seed: int) -> None:
    """Any planar pose from >= 3 points in general position, with any positive weights; the residual of the
    solution is no larger than that of the truth moved a little."""
    x = np.array([tx, ty, yaw])
    rng = np.random.default_rng(seed)
    p1 = rng.uniform(-3, 3, (n, 2))
    q = xytheta_act(x, p1)
    w = rng.uniform(0.1, 2.0, n)
    _close(planar_procrustes(p1, q, w), x, 1e-8)
    noisy = q + rng.normal(0, 0.05, q.shape)
    est = planar_procrustes(p1, noisy, w)

    def cost(pose: np.ndarray) -> float:
        return float((w * ((noisy - xytheta_act(pose, p1)) ** 2).sum(-1)).sum())

    for d in np.eye(3) * 1e-3:
        assert cost(est) <= cost(est + d) + 1e-12 and cost(est) <= cost(est - d) + 1e-12


def _camera_problem(x: np.ndarray, shake: tuple[float, float] = (0.0, 0.0)) -> dict:
    T_base_cam = mount_matrix(0.6, 0.2)
    T_cam_base = np.linalg.inv(T_base_cam)
    p0, p1 = _scene(x, 80)
    state = np.concatenate([x, shake])
    r, _ = reprojection(state, p0, np.zeros((len(p0), 2)), T_cam_base)  # r = the projection itself
    return {"points0": p0, "points1": p1, "target": r, "T_cam_base": T_cam_base}


def test_gauss_newton_converges_to_the_increment_and_the_shake() -> None:
    x = np.array([0.06, 0.01, -0.03])
    pb = _camera_problem(x, (0.004, -0.003))
    state = np.zeros(5)
    for _ in range(6):
        state = gauss_newton_step(state, pb["points0"], pb["target"], np.ones(80), pb["T_cam_base"], shake_prior=0.0)
    np.testing.assert_allclose(state, [*x, 0.004, -0.003], atol=1e-9)
    # the Jacobian agrees with central differences
    s0 = np.array([0.02, -0.01, 0.01, 0.002, 0.001])
    _, J = reprojection(s0, pb["points0"], pb["target"], pb["T_cam_base"])
    for k in range(5):
        e = np.zeros(5)
        e[k] = 1e-6
        num = (reprojection(s0 + e, pb["points0"], pb["target"], pb["T_cam_base"])[0]
               - reprojection(s0 - e, pb["points0"], pb["target"], pb["T_cam_base"])[0]) / 2e-6
        np.testing.assert_allclose(J[..., k], num, atol=1e-7)


def _batch(pb: dict, n: int) -> dict:
    rng = np.random.default_rng(3)
    F = len(STATIC_FEATURES)
    return {"points0": pb["points0"][:n], "points1": pb["points1"][:n], "target": pb["target"][:n],
            "static": rng.normal(size=(n, F)).astype(np.float32), "has1": np.ones(n), "mask": np.ones(n)}


def test_torch_and_numpy_paths_agree_and_the_solve_is_differentiable() -> None:
    x = np.array([0.04, 0.0, 0.02])
    pb = _camera_problem(x)
    s = SolverSettings(iterations=3)
    torch.manual_seed(0)
    net = WeightNet(8)
    b = _batch(pb, 50)
    np_states, np_w = solve(b, pb["T_cam_base"], numpy_weights(net), s, 54.0)
    tb = {k: torch.as_tensor(np.asarray(v, np.float64))[None] for k, v in b.items()}
    T = torch.as_tensor(pb["T_cam_base"])[None]
    t_states, t_w = solve(tb, T, net, s, 54.0)
    assert len(np_states) == len(t_states) == 4
    for a, c in zip(np_states, t_states):
        np.testing.assert_allclose(a, c[0].detach().numpy(), atol=1e-10)
    np.testing.assert_allclose(np_w, t_w[0].detach().numpy(), atol=1e-10)
    _close(np_states[-1][:3], x, 1e-9)  # exact correspondences: any weights give the truth
    t_states[0][0, 0].backward()  # gradients reach the weight MLP through the Procrustes start
    assert any(p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
               for p in net.net0.parameters())
    assert len(DYNAMIC_FEATURES) == net.net1[0].in_features - len(STATIC_FEATURES)


# ------------------------------------------------------------------------------ the localizer
@pytest.fixture(scope="module")
def straight_frames() -> list:
    from tests.test_localizers import make_sequence, planar_T

    return make_sequence([planar_T(-0.8 + 0.04 * k, -0.3, 0.1) for k in range(16)])


@pytest.fixture(scope="module")
def world_straight() -> tuple[list, object]:
    """16 frames 4 cm apart straight ahead through the embedded (MuJoCo) home scene 0, 0.6 m high, pitched
    down 0.25 rad: ``(frames, camera)``. The solver's weights were trained on that world's images; the
    analytic test room's smooth procedural texture leaves DIS without flow on the near floor (its flow is
    under-estimated there by 2.8 px of 2.5), so it is not used for the accuracy check."""
    pytest.importorskip("mujoco")
    from logogeo.io import RGBDFrame
    from logogeo.mount import CameraMount
    from logogeo.sim import World, make_scene, navigation_grid

    scene = make_scene("home", 0)
    grid = navigation_grid(scene)
    free = np.argwhere(grid.free)
    rng = np.random.default_rng(0)
    for _ in range(2000):  # a start with 2 m of free floor ahead
        iy, ix = free[rng.integers(len(free))]
        start = np.array([*grid.cell_to_world(np.array([ix, iy])), rng.uniform(-math.pi, math.pi)])
        ahead = xytheta_act(start, np.column_stack([np.linspace(0.0, 2.0, 40), np.zeros(40)]))
        ij = grid.world_to_cell(ahead)
        inside = ((ij >= 0) & (ij < np.array(grid.free.shape[::-1]))).all()
        if inside and grid.free[ij[:, 1], ij[:, 0]].all():
            break
    frames = []
    with World(scene, mount=CameraMount(0.6, 0.25)) as w:
        for i in range(16):
            w.set_pose(np.array([*xytheta_act(start, np.array([0.04 * i, 0.0])), start[2]]))
            rgb, depth = w.render()
            frames.append(RGBDFrame(0.1 * i, rgb, depth, w.camera, None, i))
        return frames, w.camera


def test_solver_localizer_tracks_a_straight_motion(world_straight: tuple) -> None:
    import localizers
    from localizers import Status

    frames, camera = world_straight
    loc = localizers.create("implicit", pose_head="solver")
    assert loc.model is None  # the backbone is not loaded
    loc.reset(camera, None)
    ests = [loc.update(f) for f in frames]
    # the mount needs three agreeing floor fits: the first two frames wait for it (LOST at the start pose), the
    # third is placed by chaining the increments over the three
    assert [e.status for e in ests[:2]] == [Status.LOST] * 2 and "no mount yet" in ests[0].info["reason"]
    assert all(e.status is not Status.LOST for e in ests[2:]), [e.info.get("reason") for e in ests]
    assert ests[2].info["warmup_frames"] == 3
    assert all(e.mount_estimated for e in ests) and abs(ests[-1].mount.height - 0.6) < 0.02
    xy = np.array([e.planar.xytheta for e in ests])
    travelled = 0.04 * (len(ests) - 1)
    # straight ahead in the start chassis frame: 0.6 m within 5 %, 2 cm sideways, 1 degree
    assert abs(xy[-1, 0] - travelled) < 0.05 * travelled, xy[-1]
    assert abs(xy[-1, 1]) < 0.02 and abs(math.degrees(xy[-1, 2])) < 1.0, xy[-1]
    assert ests[-1].info["correspondences"] >= 100 and ests[-1].info["increment"].shape == (3,)
    # the final trajectory re-places the two waiting frames by the confirmed mount's chain (as a smoother would);
    # every later frame is its online pose
    final = loc.trajectory()
    assert len(final) == len(ests)
    for k, e in enumerate(ests[2:], start=2):
        np.testing.assert_array_equal(final[k].as_matrix(), e.T_world_cam.as_matrix())
    base = ests[-1].mount.base_from_camera(final).to_planar().xytheta
    np.testing.assert_allclose(base[:3, 0], [0.0, 0.04, 0.08], atol=0.01)  # not held at the start pose
    np.testing.assert_allclose(base[:3, 1:], 0.0, atol=0.01)
    np.testing.assert_allclose(ests[-1].T_world_cam.as_matrix(),
                               (ests[-1].T_world_base @ ests[-1].mount.T_base_cam).as_matrix(), atol=1e-9)


def test_before_any_floor_the_provisional_poses_follow_the_motion_under_the_nominal_mount(
        world_straight: tuple) -> None:
    """No floor fit yet (a camera facing a wall): the frames are LOST, but they coast on the increment solved under
    the nominal mount, not at the start pose; the planar increment does not depend on the mount's height, so only
    the pitch's error (0.25 rad here) distorts it."""
    import localizers
    from localizers.implicit.localizer import NOMINAL_MOUNT

    frames, camera = world_straight
    loc = localizers.create("implicit")
    loc.reset(camera, None)
    loc._floor.add = lambda depth: None  # no frame shows a floor
    ests = [loc.update(f) for f in frames]
    assert all("no mount yet" in e.info["reason"] for e in ests)
    assert all(e.mount.height == NOMINAL_MOUNT[0] and e.mount.pitch == NOMINAL_MOUNT[1] for e in ests)
    xy = np.array([e.planar.xytheta for e in ests])
    travelled = 0.04 * (len(ests) - 2)  # the first increment is solved at the third frame
    assert np.all(np.diff(xy[1:, 0]) > 0.02), xy[:, 0]  # forward, frame after frame
    assert abs(xy[-1, 0] - travelled) < 0.25 * travelled and abs(xy[-1, 1]) < 0.05, xy[-1]


def test_the_final_trajectory_re_places_the_frames_that_waited_for_the_floor(world_straight: tuple) -> None:
    """The first 8 frames show no floor (returned at the nominal mount's 0.5 m); the floor then confirms the
    mount (0.6 m): the final trajectory (``trajectory()``, what ``eval.drift`` measures, the online ATE kept
    beside it) has the waiting frames under the confirmed mount, on the chain, and every later frame as returned."""
    import localizers
    from localizers.implicit.localizer import NOMINAL_MOUNT

    frames, camera = world_straight
    loc = localizers.create("implicit")
    loc.reset(camera, None)
    add = loc._floor.add
    loc._floor.add = lambda depth: None
    ests = [loc.update(f) for f in frames[:8]]
    loc._floor.add = add
    ests += [loc.update(f) for f in frames[8:]]
    confirmed = next(k for k, e in enumerate(ests) if e.ok)
    assert confirmed == 10 and ests[confirmed].info["warmup_frames"] == 11
    final = loc.trajectory()
    assert len(final) == len(ests) == len(frames)
    for k in range(8):  # online at the nominal height, finally at the confirmed one
        assert abs(ests[k].T_world_cam.translation[2] - NOMINAL_MOUNT[0]) < 1e-9
        assert abs(final[k].translation[2] - 0.6) < 0.02
    for k in range(confirmed, len(ests)):
        np.testing.assert_array_equal(final[k].as_matrix(), ests[k].T_world_cam.as_matrix())
    x = ests[-1].mount.base_from_camera(final).to_planar().xytheta[:, 0]
    np.testing.assert_allclose(x, 0.04 * np.arange(len(frames)), atol=0.03)  # on the chain from the start


def test_solver_localizer_bad_input_is_lost_then_recovered(straight_frames: list) -> None:
    import localizers
    from localizers import Status
    from tests.test_localizers import CAM, MOUNT, FakeFrame

    loc = localizers.create("implicit", pose_head="solver", use_given_mount=True)
    loc.reset(CAM, MOUNT)
    f0, f1, f2 = straight_frames[:3]
    assert loc.update(f0).status is Status.TRACKING
    nan = FakeFrame(f1.timestamp, f1.rgb, np.full_like(f1.depth, np.nan), CAM)
    lost = loc.update(nan)
    assert lost.status is Status.LOST and "valid depth" in lost.info["reason"]
    small = FakeFrame(f1.timestamp, f1.rgb[:10], f1.depth[:10], CAM)
    assert loc.update(small).status is Status.LOST and "do not match" in loc.update(small).info["reason"]
    far = FakeFrame(f1.timestamp, f1.rgb, np.where(f1.depth > 0, 50.0, 0.0).astype(np.float32), CAM)
    e = loc.update(far)  # depth that no motion explains (50 m away: the floor is not there)
    assert e.status is Status.LOST, e.info
    e = loc.update(f2)
    assert e.status is Status.RECOVERED and not e.mount_estimated and e.mount == MOUNT


def test_pose_head_option_is_checked(tmp_path) -> None:
    import localizers

    with pytest.raises(localizers.ConfigError, match="pose_head"):
        localizers.create("implicit", pose_head="nope")
    with pytest.raises(FileNotFoundError, match="solver weights"):
        localizers.create("implicit", pose_head="solver", solver_weights=str(tmp_path / "missing.safetensors"))
    with pytest.raises(ValueError, match="solver weights file"):
        from localizers.implicit.paths import DEFAULT_CHECKPOINT

        localizers.create("implicit", pose_head="solver", solver_weights=str(DEFAULT_CHECKPOINT))
    from localizers.implicit.localizer import ImplicitConfig, ImplicitLocalizer
    from localizers.implicit.paths import DEFAULT_SOLVER

    assert ImplicitConfig().pose_head == "solver"  # the head chosen on val (docs/implicit.md) is the default
    assert ImplicitLocalizer.weights_file({}) == DEFAULT_SOLVER
    assert ImplicitLocalizer.weights_file({"pose_head": "regression"}) == DEFAULT_CHECKPOINT
    with pytest.raises(localizers.ConfigError, match="only pose_head='regression' runs"):  # never ignored in silence
        localizers.create("implicit", checkpoint=str(DEFAULT_CHECKPOINT))
    with pytest.raises(localizers.ConfigError, match="runs on the CPU"):
        localizers.create("implicit", device="cuda")


def test_solver_iterations_override_the_files_and_change_the_solve(world_straight: tuple) -> None:
    """-1 keeps the weights' own Gauss-Newton steps; 0 stops at the Procrustes start (another estimate); a
    value below -1 is a ConfigError naming the option."""
    import localizers

    with pytest.raises(localizers.ConfigError, match="solver_iterations"):
        localizers.create("implicit", solver_iterations=-2)
    own, zero = localizers.create("implicit"), localizers.create("implicit", solver_iterations=0)
    assert own.solver.settings.iterations > 0 and zero.solver.settings.iterations == 0
    frames, camera = world_straight
    last = []
    for loc in (own, zero):
        loc.reset(camera, None)
        last.append([loc.update(f) for f in frames][-1].planar.xytheta)
    assert np.isfinite(last[1]).all() and not np.allclose(last[0], last[1], atol=1e-9)
    assert abs(last[1][0] - 0.6) < 0.1  # the Procrustes start alone still tracks the 0.6 m


def test_shipped_solver_weights_are_small_and_say_how_they_were_made() -> None:
    from localizers.implicit.paths import DEFAULT_SOLVER
    from localizers.implicit.solver import load_solver

    assert DEFAULT_SOLVER.stat().st_size < 200_000
    _, settings, meta = load_solver(DEFAULT_SOLVER)
    assert meta["command"].startswith("python -m localizers.implicit.solver_train")
    assert {"seed", "data_digest", "val", "mount"} <= set(meta)
    assert meta["size"] == [80, 60] and settings.iterations >= 1


def test_floor_mount_is_confirmed_by_agreeing_floors_never_by_a_strip() -> None:
    from localizers.implicit.solver_head import FloorMount
    from logogeo.camera import PinholeCamera
    from logogeo.mount import CameraMount

    cam = PinholeCamera.from_fov(160, 120, math.radians(58.0))
    rays = cam.rays_as(np.float64)  # (H, W, 3), z = 1
    m = CameraMount(0.8, math.radians(10.0))
    up = np.array([0.0, -math.cos(m.pitch), -math.sin(m.pitch)])  # camera up of the floor's normal
    along = rays @ -up
    floor = np.where(along > 1e-6, m.height / np.maximum(along, 1e-6), 0.0).astype(np.float32)
    strip = floor.copy()
    strip[:114] = 1.5  # facing a wall: 6 rows of floor, and the band of the wall along its edge
    assert FloorMount(cam, min_fraction=0.0).add(strip) is None  # one frame never confirms
    fm = FloorMount(cam, min_fraction=0.3)  # the strip's fit holds 10-20 % of the fitted lower half
    assert [fm.add(strip) for _ in range(5)] == [None] * 5 and fm.latest is None
    loose = FloorMount(cam, min_fraction=0.0)
    assert [loose.add(strip) for _ in range(3)][2] is not None  # without the rule the strip is taken
    got = [fm.add(floor) for _ in range(3)]
    assert got[:2] == [None, None] and got[2] is not None
    assert got[2].height == pytest.approx(0.8, abs=1e-3) and got[2].pitch == pytest.approx(m.pitch, abs=1e-3)


def test_the_solver_head_runs_without_torch() -> None:
    """The default head needs numpy and OpenCV only (its weights load through safetensors' numpy reader);
    without torch the regression head is a ConfigError that says what to install."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys\n"
        "sys.modules['torch'] = None  # any import of torch raises ImportError\n"
        "import localizers\n"
        "from localizers import Status\n"
        "from tests.test_localizers import CAM, MOUNT, make_sequence, planar_T\n"
        "assert 'implicit' in localizers.available()\n"
        "loc = localizers.create('implicit', use_given_mount=True)\n"
        "loc.reset(CAM, MOUNT)\n"
        "ests = [loc.update(f) for f in make_sequence([planar_T(-0.8 + 0.04 * k, -0.3, 0.1) for k in range(4)])]\n"
        "assert all(e.status is not Status.LOST for e in ests), [e.info for e in ests]\n"
        "try:\n"
        "    localizers.create('implicit', pose_head='regression')\n"
        "except localizers.ConfigError as exc:\n"
        "    assert 'needs torch' in str(exc), exc\n"
        "else:\n"
        "    raise AssertionError('the regression head loaded without torch')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_the_flow_pyramid_level_is_a_setting_and_old_files_keep_the_presets() -> None:
    from localizers.implicit.solver import flow_engine

    assert SolverSettings().finest_scale == -1 and flow_engine("fast").getFinestScale() == 2
    assert SolverSettings.from_json('{"stride": 3}').finest_scale == -1  # a file written before the field
    s = SolverSettings(finest_scale=0)
    assert SolverSettings.from_json(s.to_json()) == s and flow_engine("fast", s.finest_scale).getFinestScale() == 0
    with pytest.raises(ValueError, match="finest_scale"):
        SolverSettings(finest_scale=-2)
