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
