"""Tests for logogeo.mount: the yaw-free mount, decomposition, ground-plane estimation, goals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logogeo.camera import PinholeCamera
from logogeo.lie import SE2, SE3
from logogeo.mount import (
    CameraMount,
    GroundPlaneNotFoundError,
    MountDecomposition,
    decompose,
    fit_ground_plane,
    goal_in_current,
    mount_matrix,
    mount_rotation,
)

FAST = settings(max_examples=30, deadline=None)

mounts = st.builds(
    CameraMount,
    height=st.floats(0.1, 2.0),
    pitch=st.floats(-1.2, 1.2),
    forward=st.floats(-0.5, 0.5),
)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _planar(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.stack(
        [rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(-np.pi, np.pi, n)], axis=-1
    )


def _rz(a: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rotations about z (the optical axis when applied on the camera side)."""
    M = np.tile(np.eye(4), (len(a), 1, 1))
    M[:, 0, 0] = M[:, 1, 1] = np.cos(a)
    M[:, 0, 1] = -np.sin(a)
    M[:, 1, 0] = np.sin(a)
    return M


# ----------------------------------------------------------------------------- the mount


def test_mount_axes_at_pitch_zero() -> None:
    R = CameraMount(height=0.5, pitch=0.0).T_base_cam.as_matrix()[:3, :3]
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-15)  # camera z = base x
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-15)  # camera x = base -y
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-15)  # camera y = base -z


@FAST
@given(m=mounts)
def test_mount_axes_and_translation(m: CameraMount) -> None:
    c, s = math.cos(m.pitch), math.sin(m.pitch)
    T = m.T_base_cam.as_matrix()
    np.testing.assert_allclose(T[:3, 2], [c, 0, -s], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 1], [-s, 0, -c], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [m.forward, 0, m.height], atol=1e-12)
    np.testing.assert_allclose(m.T_cam_base.as_matrix() @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(m.T_base_cam.inverse().as_matrix(), m.T_cam_base.as_matrix(), atol=1e-12)
    # a point 2 m along the optical axis, in the chassis frame
    p = m.T_base_cam @ np.array([0.0, 0.0, 2.0])
    np.testing.assert_allclose(p, [m.forward + 2 * c, 0.0, m.height - 2 * s], atol=1e-12)


@FAST
@given(m=mounts, seed=st.integers(0, 2**31 - 1))
def test_mount_matrix_is_the_one_mount_rotation(m: CameraMount, seed: int) -> None:
    """``mount_matrix``/``mount_rotation``: the same numbers as ``CameraMount`` for a float (bit for bit), a
    rotation (orthonormal, det 1) for batches of numpy arrays and torch tensors, each element the mount's."""
    assert np.array_equal(mount_matrix(m.height, m.pitch, m.forward), m.matrix_base_cam)
    assert np.array_equal(mount_rotation(m.pitch), m.R_base_cam)
    rng = np.random.default_rng(seed)
    h, p = rng.uniform(0.1, 2.0, 6), rng.uniform(-1.2, 1.2, 6)
    batch = mount_matrix(h, p)
    assert batch.shape == (6, 4, 4)
    R = batch[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), (6, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    for k in range(6):
        np.testing.assert_allclose(batch[k], CameraMount(float(h[k]), float(p[k])).matrix_base_cam, atol=1e-15)
    np.testing.assert_allclose(mount_rotation(p), R, atol=0)
    torch = pytest.importorskip("torch")
    tb = mount_matrix(torch.as_tensor(h), torch.as_tensor(p), 0.2)
    assert isinstance(tb, torch.Tensor) and tb.dtype == torch.float64
    np.testing.assert_allclose(tb.numpy(), mount_matrix(h, p, np.full(6, 0.2)), atol=1e-15)
    np.testing.assert_allclose(mount_rotation(torch.as_tensor(p, dtype=torch.float32)).numpy(), R, atol=1e-6)


def test_positive_pitch_looks_down() -> None:
    m = CameraMount(height=1.0, pitch=math.radians(45.0))
    # the optical axis hits the ground 1 m ahead of the camera
    ground = m.T_base_cam @ np.array([0.0, 0.0, math.sqrt(2.0)])
    np.testing.assert_allclose(ground, [1.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(height=1.0, pitch=math.pi / 2), ValueError, "pitch must be in"),
        (dict(height=float("nan"), pitch=0.0), ValueError, "height must be finite"),
        (dict(height=1.0, pitch=0.0, forward=float("inf")), ValueError, "forward must be finite"),
        (dict(height="1", pitch=0.0), TypeError, "height must be a real number"),
    ],
)
def test_mount_validation(kwargs, exc, match) -> None:
    with pytest.raises(exc, match=match):
        CameraMount(**kwargs)


@FAST
@given(m=mounts, seed=st.integers(0, 2**32 - 1))
def test_base_camera_round_trips(m: CameraMount, seed: int) -> None:
    rng = np.random.default_rng(seed)
    xyt = _planar(rng, 5)
    planar = SE2.from_xytheta(xyt[:, 0], xyt[:, 1], xyt[:, 2])
    T_world_cam = m.camera_from_base(planar)
    assert T_world_cam.shape == (5,)
    # the camera centre sits at the mount's height above the ground
    np.testing.assert_allclose(T_world_cam.translation[:, 2], m.height, atol=1e-12)
    T_world_base = m.base_from_camera(T_world_cam)
    np.testing.assert_allclose(
        T_world_base.as_matrix(), SE3.from_planar(planar).as_matrix(), atol=1e-9
    )
    back = m.planar_from_camera(T_world_cam).xytheta
    np.testing.assert_allclose(back[:, :2], xyt[:, :2], atol=1e-9)
    np.testing.assert_allclose(_wrap(back[:, 2] - xyt[:, 2]), 0.0, atol=1e-9)
    # and the other way round for arbitrary (non-planar) SE3 chassis poses
    T = SE3.sample_uniform(rng, shape=(3,))
    np.testing.assert_allclose(
        m.base_from_camera(m.camera_from_base(T)).as_matrix(), T.as_matrix(), atol=1e-9
    )
    # the extrinsic convention: T_world_base = T_world_cam @ T_cam_base
    np.testing.assert_allclose(
        (T_world_cam @ m.T_cam_base).as_matrix(), T_world_base.as_matrix(), atol=1e-12
    )


def test_base_from_camera_type_errors() -> None:
    m = CameraMount(0.5, 0.1)
    with pytest.raises(TypeError, match="SE3"):
        m.base_from_camera(np.eye(4))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="SE3"):
        m.camera_from_base(np.eye(4))  # type: ignore[arg-type]


def test_torch_poses_pass_through() -> None:
    torch = pytest.importorskip("torch")
    m = CameraMount(0.6, 0.2, forward=0.1)
    planar = SE2.from_xytheta(np.array([1.0, 2.0]), np.array([0.5, -1.0]), np.array([0.3, -2.0]))
    T_np = m.camera_from_base(planar)
    T_t = SE3.from_matrix(torch.as_tensor(T_np.as_matrix(), dtype=torch.float64))
    out = m.base_from_camera(T_t)
    assert isinstance(out.as_matrix(), torch.Tensor)
    np.testing.assert_allclose(
        out.as_matrix().numpy(), m.base_from_camera(T_np).as_matrix(), atol=1e-12
    )
    dec = decompose(T_t, forward=0.1)
    np.testing.assert_allclose(dec.mount.height, 0.6, atol=1e-12)


# ----------------------------------------------------------------------------- decompose


@FAST
@given(m=mounts, seed=st.integers(0, 2**32 - 1), n=st.integers(1, 20))
def test_decompose_recovers_mount_planar_and_roll(m: CameraMount, seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    xyt = _planar(rng, n)
    roll = rng.uniform(-0.3, 0.3, n)
    planar = SE2.from_xytheta(xyt[:, 0], xyt[:, 1], xyt[:, 2])
    ideal = m.camera_from_base(planar).as_matrix()
    T_world_cam = SE3.from_matrix(ideal @ _rz(roll))
    dec = CameraMount.decompose(T_world_cam, forward=m.forward)
    assert isinstance(dec, MountDecomposition)
    assert dec.mount.height == pytest.approx(m.height, abs=1e-9)
    assert dec.mount.pitch == pytest.approx(m.pitch, abs=1e-9)
    assert dec.mount.forward == m.forward
    got = dec.planar.xytheta
    np.testing.assert_allclose(got[:, :2], xyt[:, :2], atol=1e-9)
    np.testing.assert_allclose(_wrap(got[:, 2] - xyt[:, 2]), 0.0, atol=1e-9)
    np.testing.assert_allclose(dec.roll_rad, roll, atol=1e-9)
    np.testing.assert_allclose(dec.pitch_residual_rad, 0.0, atol=1e-9)
    np.testing.assert_allclose(dec.height_residual_m, 0.0, atol=1e-9)


def test_decompose_is_robust_to_outliers() -> None:
    rng = np.random.default_rng(3)
    m = CameraMount(height=0.45, pitch=math.radians(12.0))
    n = 200
    xyt = _planar(rng, n)
    M = m.camera_from_base(SE2.from_xytheta(xyt[:, 0], xyt[:, 1], xyt[:, 2])).as_matrix()
    M[:, 2, 3] += rng.normal(0, 0.002, n)  # bumps
    bad = rng.random(n) < 0.2
    M[bad, 2, 3] += rng.uniform(0.2, 1.0, bad.sum())  # gross outliers (a lifted robot)
    dec = decompose(SE3.from_matrix(M))
    assert dec.mount.height == pytest.approx(0.45, abs=5e-3)
    assert dec.mount.pitch == pytest.approx(math.radians(12.0), abs=1e-9)
    assert dec.height_residual_m.shape == (n,)


def test_decompose_single_pose_and_errors() -> None:
    m = CameraMount(0.3, -0.1)
    dec = decompose(m.camera_from_base(SE2.from_xytheta(1.0, 2.0, 0.5)))
    assert dec.mount.height == pytest.approx(0.3) and dec.mount.pitch == pytest.approx(-0.1)
    np.testing.assert_allclose(dec.planar.xytheta, [1.0, 2.0, 0.5], atol=1e-12)
    with pytest.raises(TypeError, match="SE3"):
        decompose(np.eye(4))  # type: ignore[arg-type]
    down = np.eye(4)
    down[:3, :3] = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]  # optical axis straight down
    with pytest.raises(ValueError, match="straight down"):
        decompose(SE3.from_matrix(down))


# ----------------------------------------------------------------------------- ground plane


def _render_ground(camera: PinholeCamera, m: CameraMount) -> np.ndarray:
    """Analytic depth of the ground plane z = 0 seen from the mount (0 where the ray misses)."""
    rays = camera.rays_as(np.float64)
    c, s = math.cos(m.pitch), math.sin(m.pitch)
    down = c * rays[..., 1] + s * rays[..., 2]  # -(ray's chassis z component)
    with np.errstate(divide="ignore"):
        depth = np.where(down > 1e-9, m.height / np.where(down > 1e-9, down, 1.0), 0.0)
    return depth


CAM = PinholeCamera.from_fov(160, 120, math.radians(58.0))


@settings(max_examples=20, deadline=None)
@given(
    height=st.floats(0.15, 1.5),
    pitch=st.floats(math.radians(-3.0), math.radians(40.0)),
    seed=st.integers(0, 2**32 - 1),
)
def test_estimate_from_depth_recovers_mount(height: float, pitch: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = CameraMount(height, pitch)
    depth = _render_ground(CAM, m)
    depth[depth > 6.0] = 0.0  # beyond the sensor range
    depth *= 1.0 + rng.normal(0.0, 0.002, depth.shape)  # ~0.2 % range noise
    outliers = rng.random(depth.shape) < 0.1
    depth[outliers] = rng.uniform(0.2, 6.0, outliers.sum())
    depth[rng.random(depth.shape) < 0.05] = 0.0  # dropouts
    # a box obstacle standing on the floor in the lower half
    depth[80:100, 60:90] = np.minimum(depth[80:100, 60:90], 0.9 * depth[80:100, 60:90].max(initial=1.0))
    est = CameraMount.estimate_from_depth(depth.astype(np.float32), CAM, rng=seed)
    assert est.height == pytest.approx(height, abs=0.01)
    assert est.pitch == pytest.approx(pitch, abs=math.radians(0.5))


def test_estimate_from_depth_is_deterministic_and_passes_forward() -> None:
    depth = _render_ground(CAM, CameraMount(0.4, 0.3)).astype(np.float32)
    a = CameraMount.estimate_from_depth(depth, CAM, rng=7, forward=0.12)
    b = CameraMount.estimate_from_depth(depth, CAM, rng=7, forward=0.12)
    assert a == b and a.forward == 0.12
    assert a.height == pytest.approx(0.4, abs=1e-4) and a.pitch == pytest.approx(0.3, abs=1e-4)


def test_estimate_from_depth_errors() -> None:
    with pytest.raises(GroundPlaneNotFoundError, match="only 0 valid points"):
        CameraMount.estimate_from_depth(np.zeros(CAM.shape, np.float32), CAM)
    wall = np.full(CAM.shape, 2.0, np.float32)  # a fronto-parallel wall: normal along -z_c
    with pytest.raises(GroundPlaneNotFoundError, match="no candidate plane"):
        CameraMount.estimate_from_depth(wall, CAM, rng=0)
    ceiling = _render_ground(CAM, CameraMount(0.5, 0.0))[::-1].copy().astype(np.float32)
    with pytest.raises(ValueError):  # a plane above the camera is not the ground
        CameraMount.estimate_from_depth(ceiling, CAM, rng=0)
    with pytest.raises(ValueError, match="single"):
        CameraMount.estimate_from_depth(np.zeros((2, *CAM.shape), np.float32), CAM)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        fit_ground_plane(np.zeros((10, 2)))


def test_a_floor_holding_less_than_min_inlier_fraction_is_not_found() -> None:
    depth = _render_ground(CAM, CameraMount(0.8, math.radians(10.0))).astype(np.float32)
    depth[:110] = 1.5  # a wall in front, a strip of floor in the last 10 rows
    strip = CameraMount.estimate_from_depth(depth, CAM, rng=0)  # found without the rule, and off by 4 cm
    assert strip.height > 0.0
    with pytest.raises(GroundPlaneNotFoundError, match="need"):
        CameraMount.estimate_from_depth(depth, CAM, rng=0, min_inlier_fraction=0.3)  # 10 of 60 rows
    full = _render_ground(CAM, CameraMount(0.8, math.radians(10.0))).astype(np.float32)
    est = CameraMount.estimate_from_depth(full, CAM, rng=0, min_inlier_fraction=0.3)  # the whole floor passes
    assert est.height == pytest.approx(0.8, abs=1e-3) and est.pitch == pytest.approx(math.radians(10.0), abs=1e-3)


def test_fit_ground_plane_reports_plane() -> None:
    rng = np.random.default_rng(0)
    xz = rng.uniform(-2, 2, (500, 2)) + (0, 3)
    pts = np.stack([xz[:, 0], np.full(500, 0.7), xz[:, 1]], axis=-1)  # floor 0.7 m below, pitch 0
    plane = fit_ground_plane(pts, rng=0)
    np.testing.assert_allclose(plane.normal, [0, -1, 0], atol=1e-9)
    assert plane.height == pytest.approx(0.7) and plane.pitch == pytest.approx(0.0, abs=1e-9)
    assert plane.roll == pytest.approx(0.0, abs=1e-9) and plane.inliers == 500


@pytest.mark.parametrize("pitch, roll", [(0.3, 0.2), (-0.05, -0.4), (0.8, 0.1)])
def test_fit_ground_plane_pitch_and_roll(pitch: float, roll: float) -> None:
    """A camera rolled about its optical axis: R_world_cam = R_ideal @ Rz(roll)."""
    m = CameraMount(0.9, pitch)
    rng = np.random.default_rng(1)
    ground = np.column_stack([rng.uniform(0.5, 5, 800), rng.uniform(-2, 2, 800), np.zeros(800)])
    T = m.T_base_cam.as_matrix() @ _rz(np.array([roll]))[0]  # rolled camera in the chassis frame
    pts = (ground - T[:3, 3]) @ T[:3, :3]  # chassis -> camera coordinates
    plane = fit_ground_plane(pts, rng=0, max_tilt=math.radians(80))
    assert plane.height == pytest.approx(0.9, abs=1e-9)
    assert plane.pitch == pytest.approx(pitch, abs=1e-9)
    assert plane.roll == pytest.approx(roll, abs=1e-9)
    # decompose agrees on the same camera pose
    dec = decompose(SE3.from_matrix(T))
    assert dec.roll_rad == pytest.approx(roll, abs=1e-9)
    assert dec.mount.pitch == pytest.approx(pitch, abs=1e-9)


# ----------------------------------------------------------------------------- goals


def test_goal_in_current_examples() -> None:
    T = SE2.from_xytheta(1.0, 0.0, math.pi / 2)  # moved 1 m forward, turned left
    np.testing.assert_allclose(goal_in_current(T, [1.0, 1.0]), [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(goal_in_current(SE2.identity(), [3.0, -2.0]), [3.0, -2.0])
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        goal_in_current(T, [1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="SE2"):
        goal_in_current(np.eye(3), [1.0, 2.0])  # type: ignore[arg-type]


@FAST
@given(seed=st.integers(0, 2**32 - 1))
def test_goal_in_current_matches_inverse_action(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xyt = _planar(rng, 6)
    T = SE2.from_xytheta(xyt[:, 0], xyt[:, 1], xyt[:, 2])
    goal = rng.uniform(-5, 5, 2)
    got = goal_in_current(T, goal)
    assert got.shape == (6, 2)
    np.testing.assert_allclose(got, T.inverse() @ np.broadcast_to(goal, (6, 2)), atol=1e-9)
    # mapping back with the pose gives the goal in the start frame again
    np.testing.assert_allclose(T @ got, np.broadcast_to(goal, (6, 2)), atol=1e-9)
    per_step = goal_in_current(T, rng.uniform(-5, 5, (6, 2)))
    assert per_step.shape == (6, 2)
