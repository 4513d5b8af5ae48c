"""logogeo.lie.matrix, the raw batched helpers, checked against the group types (SE2, SE3, SO3)
for numpy and torch over random batches, and at the hand-picked edge cases (theta = pi, tiny
angles, a reflection to project away)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logogeo.lie import SE2, SE3, SO3
from logogeo.lie import matrix as M

torch = pytest.importorskip("torch")

seeds = st.integers(0, 2**31 - 1)
shapes = st.sampled_from([(), (5,), (2, 3)])


def _xyt(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    out = rng.normal(size=(*shape, 3)) * 3.0
    out[..., 2] = rng.uniform(-math.pi, math.pi, size=shape)
    return out


def _backends(a: np.ndarray) -> list[object]:
    return [a, torch.as_tensor(a)]


def _np(x: object) -> np.ndarray:
    return x.numpy() if hasattr(x, "numpy") else np.asarray(x)


def _same_angle(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> None:
    np.testing.assert_allclose(np.cos(a), np.cos(b), atol=atol)
    np.testing.assert_allclose(np.sin(a), np.sin(b), atol=atol)


@settings(max_examples=20, deadline=None)
@given(seeds, shapes)
def test_planar_compose_between_inverse_match_se2(seed: int, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    a, b = _xyt(rng, shape), _xyt(rng, shape)
    A, B = SE2.from_xytheta(a), SE2.from_xytheta(b)
    ref = {"compose": (A @ B).xytheta, "between": A.between(B).xytheta, "inverse": A.inverse().xytheta}
    for ta, tb in zip(_backends(a), _backends(b), strict=True):
        got = {"compose": M.xytheta_compose(ta, tb), "between": M.xytheta_between(ta, tb),
               "inverse": M.xytheta_inverse(ta)}
        for k, v in got.items():
            v = _np(v)
            np.testing.assert_allclose(v[..., :2], ref[k][..., :2], atol=1e-9, err_msg=k)
            _same_angle(v[..., 2], ref[k][..., 2])
            assert np.all(np.abs(v[..., 2]) <= math.pi + 1e-12), k


@settings(max_examples=20, deadline=None)
@given(seeds, shapes)
def test_planar_act_and_act_inverse_match_se2(seed: int, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    p, xy = _xyt(rng, shape), rng.normal(size=(*shape, 2))
    P = SE2.from_xytheta(p)
    for tp, txy in zip(_backends(p), _backends(xy), strict=True):
        np.testing.assert_allclose(_np(M.xytheta_act(tp, txy)), P @ xy, atol=1e-9)
        np.testing.assert_allclose(_np(M.xytheta_act_inverse(tp, txy)), P.inverse() @ xy, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seeds, shapes)
def test_planar_matrix_and_planar_of_match_se3(seed: int, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    p = _xyt(rng, shape)
    ref4 = np.asarray(SE3.from_planar(SE2.from_xytheta(p)).as_matrix())
    ref3 = np.asarray(SE2.from_xytheta(p).as_matrix())
    for tp in _backends(p):
        np.testing.assert_allclose(_np(M.planar_matrix(tp)), ref4, atol=1e-12)
        np.testing.assert_allclose(_np(M.planar_matrix(tp, dim=3)), ref3, atol=1e-12)
        np.testing.assert_allclose(_np(M.planar_matrix(tp[..., 0], tp[..., 1], tp[..., 2])), ref4, atol=1e-12)
    # a 3-D pose with roll and pitch: planar_of is SE3.to_planar (the yaw of its x axis)
    T = SE3.sample_uniform(rng, shape)
    Tm = np.asarray(T.as_matrix())
    for tm in _backends(Tm):
        got = _np(M.planar_of(tm))
        want = T.to_planar().xytheta
        np.testing.assert_allclose(got[..., :2], want[..., :2], atol=1e-9)
        _same_angle(got[..., 2], want[..., 2])
        flat = _np(M.flatten(tm))
        np.testing.assert_allclose(flat, np.asarray(SE3.from_planar(T.to_planar()).as_matrix()), atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seeds, shapes)
def test_rigid_inverse_and_rotation_angle_match_se3(seed: int, shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(seed)
    T = SE3.sample_uniform(rng, shape)
    Tm = np.asarray(T.as_matrix())
    angle = np.linalg.norm(T.rotation.log(), axis=-1)
    for tm in _backends(Tm):
        np.testing.assert_allclose(_np(M.rigid_inverse(tm)), np.asarray(T.inverse().as_matrix()), atol=1e-12)
        np.testing.assert_allclose(_np(M.rotation_angle(tm)), angle, atol=1e-9)
        np.testing.assert_allclose(_np(M.rotation_angle(tm[..., :3, :3])), angle, atol=1e-9)
    S = SE2.from_xytheta(_xyt(rng, shape))
    np.testing.assert_allclose(M.rotation_angle(np.asarray(S.as_matrix())[..., :2, :2]), np.abs(S.theta), atol=1e-12)
    np.testing.assert_allclose(_np(M.rigid_inverse(torch.as_tensor(np.asarray(S.as_matrix())))),
                               np.asarray(S.inverse().as_matrix()), atol=1e-12)


def test_rotation_angle_is_accurate_near_zero_and_pi() -> None:
    for theta in (1e-9, 1e-5, math.pi - 1e-7, math.pi):
        R = np.asarray(SO3.from_rotvec(np.array([0.0, 0.6, 0.8]) * theta).as_matrix())
        assert M.rotation_angle(R) == pytest.approx(theta, rel=1e-6, abs=1e-12)
    # the arccos form loses this one entirely
    R = np.asarray(SO3.from_z_radians(np.array(1e-9)).as_matrix())
    assert math.acos(min(1.0, (np.trace(R) - 1) / 2)) == 0.0
    assert M.rotation_angle(R) == pytest.approx(1e-9, rel=1e-6)


def test_orthonormalize_projects_to_the_nearest_rotation() -> None:
    rng = np.random.default_rng(3)
    T = np.asarray(SE3.sample_uniform(rng, (4,)).as_matrix())
    noisy = T + rng.normal(scale=1e-3, size=T.shape)
    for t in _backends(noisy):
        out = _np(M.orthonormalize(t))
        R = out[..., :3, :3]
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
        np.testing.assert_allclose(out[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], (4, 4)), atol=0)
        np.testing.assert_allclose(R, T[..., :3, :3], atol=5e-3)
        np.testing.assert_allclose(out[..., :3, 3], noisy[..., :3, 3], atol=0)
    # a reflection comes back as a proper rotation, not a mirror
    assert np.linalg.det(M.orthonormalize(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)


def test_wrap_angle_floats_arrays_tensors() -> None:
    assert M.wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert isinstance(M.wrap_angle(0.5), float)
    a = np.array([-3 * math.pi / 2, 0.0, 2 * math.pi + 0.1])
    np.testing.assert_allclose(M.wrap_angle(a), [math.pi / 2, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(M.wrap_angle(torch.as_tensor(a)).numpy(), [math.pi / 2, 0.0, 0.1], atol=1e-12)


def test_torch_gradients_flow_through_planar_helpers() -> None:
    a = torch.tensor([[0.3, -0.2, 0.4]], dtype=torch.float64, requires_grad=True)
    b = torch.tensor([[1.0, 0.5, -0.1]], dtype=torch.float64)
    out = M.xytheta_between(a, M.xytheta_compose(a, b))
    out.sum().backward()
    assert torch.isfinite(a.grad).all()
    np.testing.assert_allclose(out.detach().numpy(), b.numpy(), atol=1e-12)


def test_transform_points_is_se3_acting_on_points() -> None:
    import numpy as np

    from logogeo.lie import SE3
    from logogeo.lie.matrix import transform_points

    rng = np.random.default_rng(0)
    T = SE3.sample_uniform(rng) if hasattr(SE3, "sample_uniform") else SE3.exp(rng.normal(size=6))
    pts = rng.normal(size=(7, 3))
    M = np.asarray(T.as_matrix())
    np.testing.assert_allclose(transform_points(M, pts), np.asarray(T @ pts), atol=1e-12)
    assert transform_points(M, pts).tobytes() == (pts @ M[:3, :3].T + M[:3, 3]).tobytes()  # figures do not move


# ------------------------------------------------------------------------------ point and rotation helpers
def _pose_matrix(rng: np.random.Generator, shape: tuple[int, ...] = ()) -> np.ndarray:
    return np.asarray(SE3.exp(rng.normal(size=(*shape, 6)) * 2.0).as_matrix())


@settings(max_examples=25, deadline=None)
@given(seeds, st.integers(1, 9))
def test_inverse_transform_points_undoes_transform_points(seed: int, n: int) -> None:
    """``inverse_transform_points(T, p)`` is ``T^-1 @ p`` (SE3 and rigid_inverse agree), on numpy and torch,
    with the arithmetic ``(p - t) @ R``."""
    rng = np.random.default_rng(seed)
    T, pts = _pose_matrix(rng), rng.normal(size=(n, 3)) * 3.0
    ref = np.asarray(SE3.from_matrix(T).inverse() @ pts)
    for tT, tp in zip(_backends(T), _backends(pts), strict=True):
        got = _np(M.inverse_transform_points(tT, tp))
        np.testing.assert_allclose(got, ref, atol=1e-12)
        np.testing.assert_allclose(_np(M.transform_points(tT, M.inverse_transform_points(tT, tp))), pts, atol=1e-12)
    np.testing.assert_allclose(M.inverse_transform_points(T, pts), M.transform_points(M.rigid_inverse(T), pts),
                               atol=1e-12)
    assert M.inverse_transform_points(T, pts).tobytes() == ((pts - T[:3, 3]) @ T[:3, :3]).tobytes()


@settings(max_examples=25, deadline=None)
@given(seeds, st.integers(1, 9))
def test_transform_points_xy_is_the_ground_plane_part(seed: int, n: int) -> None:
    """``transform_points_xy(T, p)`` is the (x, y) of ``T @ p`` for 3-D points and of ``T @ (x, y, 0)`` for
    2-D ones; for a planar pose and 2-D points it is the SE(2) action of its planar part."""
    rng = np.random.default_rng(seed)
    T, p3 = _pose_matrix(rng), rng.normal(size=(n, 3)) * 3.0
    p2 = p3[:, :2]
    np.testing.assert_allclose(M.transform_points_xy(T, p3), M.transform_points(T, p3)[:, :2], atol=1e-12)
    lifted = np.concatenate([p2, np.zeros((n, 1))], axis=1)
    np.testing.assert_allclose(M.transform_points_xy(T, p2), M.transform_points(T, lifted)[:, :2], atol=1e-12)
    xyt = _xyt(rng, ())
    P = M.planar_matrix(xyt)
    np.testing.assert_allclose(M.transform_points_xy(P, p2), M.xytheta_act(xyt, p2), atol=1e-12)
    np.testing.assert_allclose(M.transform_points_xy(torch.as_tensor(P), torch.as_tensor(p2)).numpy(),
                               M.xytheta_act(xyt, p2), atol=1e-12)
    assert M.transform_points_xy(T, p2).tobytes() == (p2 @ T[:2, :2].T + T[:2, 3]).tobytes()


@settings(max_examples=25, deadline=None)
@given(seeds, shapes)
def test_act_points_is_se3_act_with_broadcasting(seed: int, shape: tuple[int, ...]) -> None:
    """``act_points(T, p)`` moves each point by its own transform, batch shapes broadcast (a pose per frame
    against the frame's pixel grid), as ``SE3.act`` does; numpy and torch."""
    rng = np.random.default_rng(seed)
    T = _pose_matrix(rng, shape)
    pts = rng.normal(size=(*shape, 4, 5, 3))
    Tb = T[..., None, None, :, :]
    ref = np.asarray(SE3.from_matrix(np.broadcast_to(Tb, (*shape, 4, 5, 4, 4))).act(pts))
    for tT, tp in zip(_backends(Tb), _backends(pts), strict=True):
        np.testing.assert_allclose(_np(M.act_points(tT, tp)), ref, atol=1e-12)
    one = _pose_matrix(rng)
    np.testing.assert_allclose(M.act_points(one, pts), M.transform_points(one, pts), atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seeds, shapes, st.sampled_from("xyz"))
def test_axis_rotation_matches_so3(seed: int, shape: tuple[int, ...], axis: str) -> None:
    """``axis_rotation(a, axis)`` is ``SO3.from_<axis>_radians(a)`` as a matrix, batched, numpy and torch; a
    Python float gives a (3, 3) float64 rotation."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-4.0, 4.0, size=shape)
    ref = np.asarray(getattr(SO3, f"from_{axis}_radians")(a).as_matrix())
    for ta in _backends(a):
        R = _np(M.axis_rotation(ta, axis))
        assert R.shape == (*shape, 3, 3)
        np.testing.assert_allclose(R, ref, atol=1e-12)
    f = float(rng.uniform(-4.0, 4.0))
    R = M.axis_rotation(f, axis)
    assert R.shape == (3, 3) and R.dtype == np.float64
    np.testing.assert_allclose(R, np.asarray(getattr(SO3, f"from_{axis}_radians")(f).as_matrix()), atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="axis"):
        M.axis_rotation(f, "w")


@settings(max_examples=25, deadline=None)
@given(seeds, shapes)
def test_yaw_quat_matches_so3(seed: int, shape: tuple[int, ...]) -> None:
    """``yaw_quat_wxyz(theta)`` is ``SO3.from_z_radians(theta).quat_wxyz``, batched, numpy and torch, and the
    math path of a float is the same number."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(-4.0, 4.0, size=shape)
    ref = np.asarray(SO3.from_z_radians(th).quat_wxyz)
    for t in _backends(th):
        np.testing.assert_allclose(_np(M.yaw_quat_wxyz(t)), ref, atol=1e-15)
    f = float(rng.uniform(-4.0, 4.0))
    q = M.yaw_quat_wxyz(f)
    assert q.shape == (4,)
    np.testing.assert_array_equal(q, [math.cos(f / 2), 0.0, 0.0, math.sin(f / 2)])
    np.testing.assert_allclose(q, np.asarray(SO3.from_z_radians(f).quat_wxyz), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([(), (5,), (2, 3)]), st.booleans())
def test_xytheta_integrate_is_the_se2_exponential_step(seed: int, shape: tuple[int, ...], straight: bool) -> None:
    """``xytheta_integrate(pose, v, w, dt)`` is ``pose ⊕ exp(v dt, 0, w dt)`` (SE2), on the arc and on the
    straight line (|w| < 1e-9), for one pose with Python scalars (the math path) and for batches (numpy,
    torch) with per-element controls; the scalar path and the batch path give the same numbers."""
    rng = np.random.default_rng(seed)
    pose = _xyt(rng, shape)
    v = rng.uniform(-1.0, 1.0, size=shape)
    w = np.where(rng.random(shape) < 0.3, 0.0, rng.uniform(-2.0, 2.0, size=shape)) if not straight \
        else np.zeros(shape)
    dt = rng.uniform(0.01, 1.0, size=shape)
    ref = (SE2.from_xytheta(pose) @ SE2.exp(np.stack([v * dt, np.zeros(shape), w * dt], -1))).xytheta
    for tp, tv, tw, tdt in zip(*(_backends(x) for x in (pose, v, w, dt)), strict=True):
        got = _np(M.xytheta_integrate(tp, tv, tw, tdt))
        np.testing.assert_allclose(got[..., :2], ref[..., :2], atol=1e-9)
        _same_angle(got[..., 2], ref[..., 2])
    flat = pose.reshape(-1, 3)
    args = [x.reshape(-1) for x in (v, w, dt)]
    one = np.stack([M.xytheta_integrate(p, float(a), float(b), float(c)) for p, a, b, c in zip(flat, *args)])
    np.testing.assert_array_equal(one, M.xytheta_integrate(pose, v, w, dt).reshape(-1, 3))
    out = M.xytheta_integrate(pose, float(v.flat[0]), float(w.flat[0]), float(dt.flat[0]))  # one control, a batch
    assert out.shape == (*shape, 3)
