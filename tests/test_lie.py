"""Tests for logogeo.lie: one property harness for every group, batch shape, dtype and backend.

The harness (:func:`lie_law`) parametrizes a law over group x batch shape x dtype x backend
and drives it with hypothesis seeds; each law draws its own elements and tangents from the
seed (mixing generic angles with the awkward regimes: zero, tiny, the Taylor-branch boundary,
and within 1e-6 of pi). Hand-picked edge cases, first-principles references (mpmath) and
gradient checks follow.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logogeo.lie import SE2, SE3, SO2, SO3

try:
    import torch
except ImportError:  # pragma: no cover
    torch = None

GROUPS = (SO2, SE2, SO3, SE3)
SHAPES = ((), (3,), (2, 3))
DTYPES = ("float64", "float32")
BACKENDS = ("numpy", "torch")
EXAMPLES = int(os.environ.get("LOGOGEO_LIE_EXAMPLES", "4"))  # raise for a longer soak

REGIMES = ("generic", "generic", "zero", "tiny", "boundary", "near_pi", "small_large_t")


# ----------------------------------------------------------------------------- harness
@dataclasses.dataclass(frozen=True)
class Case:
    group: type
    shape: tuple[int, ...]
    dtype: str
    backend: str

    @property
    def id(self) -> str:
        return f"{self.group.__name__}-{'x'.join(map(str, self.shape)) or 'scalar'}-{self.dtype}-{self.backend}"

    # tolerances: composition laws / round trips of random elements
    @property
    def tol(self) -> float:
        return 1e-10 if self.dtype == "float64" else 1e-5

    @property
    def tight(self) -> float:
        """The accuracy the issue asks of exp/log round trips (relative to the tangent's size)."""
        return 1e-12 if self.dtype == "float64" else 1e-5

    def arr(self, x: Any) -> Any:
        """A float64 numpy array as this case's backend and dtype."""
        x = np.asarray(x, dtype=np.float64).astype(self.dtype)
        if self.backend == "torch":
            return torch.from_numpy(x.copy())
        return x

    def element(self, rng: np.random.Generator, shape: tuple[int, ...] | None = None) -> Any:
        """A random element of this case (uniform rotation, translation uniform in [-3, 3) m)."""
        shape = self.shape if shape is None else shape
        g = self.group.sample_uniform(rng, shape)  # float64 numpy
        p = np.array(g.parameters)
        k = getattr(self.group, "Rot", self.group).param_dim
        p[..., k:] *= 3.0
        data = np.ascontiguousarray(np.moveaxis(p, -1, 0)).astype(self.dtype)
        return self.group._wrap(torch.from_numpy(data) if self.backend == "torch" else data)

    def tangent(self, rng: np.random.Generator, shape: tuple[int, ...] | None = None,
                max_angle: float = math.pi - 1e-6) -> np.ndarray:
        """A float64 tangent ``(*shape, k)`` whose angles cover every regime, angle < ``max_angle``."""
        shape = self.shape if shape is None else shape
        k = self.group.tangent_dim
        n_rot = 1 if self.group in (SO2, SE2) else 3
        out = np.zeros((*shape, k))
        flat = out.reshape(-1, k)
        for row in flat:
            regime = REGIMES[rng.integers(len(REGIMES))]
            axis = rng.normal(size=n_rot)
            axis /= np.linalg.norm(axis)
            if n_rot == 1:
                axis *= rng.choice([-1.0, 1.0])
            theta = {
                "generic": rng.uniform(0.0, max_angle),
                "zero": 0.0,
                "tiny": 10.0 ** rng.uniform(-12, -6),
                "boundary": 10.0 ** rng.uniform(-2.5, -1.5),
                "near_pi": min(math.pi - 10.0 ** rng.uniform(-6, -3), max_angle),
                "small_large_t": 10.0 ** rng.uniform(-8, -3),
            }[regime]
            row[k - n_rot :] = theta * axis
            if k > n_rot:
                scale = 1e3 if regime == "small_large_t" else rng.uniform(0.0, 3.0)
                row[: k - n_rot] = rng.normal(size=k - n_rot) * scale
        return out

    def points(self, rng: np.random.Generator, shape: tuple[int, ...] | None = None) -> np.ndarray:
        shape = self.shape if shape is None else shape
        return rng.normal(size=(*shape, self.group.space_dim)) * 2.0


def np_(x: Any) -> np.ndarray:
    """Any array -> float64 numpy."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def mat(g: Any) -> np.ndarray:
    return np_(g.as_matrix())


def close(a: Any, b: Any, atol: float, what: str = "") -> None:
    a, b = np_(a), np_(b)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    err = float(np.max(np.abs(a - b))) if a.size else 0.0
    assert err <= atol, f"{what}: max error {err:.3g} > {atol:.3g}"


CASES = [
    Case(g, s, d, b)
    for g, s, d, b in itertools.product(GROUPS, SHAPES, DTYPES, BACKENDS)
    if b == "numpy" or torch is not None
]


def lie_law(fn):  # type: ignore[no-untyped-def]
    """Run a law ``fn(case, rng)`` for every group x shape x dtype x backend, seeded by hypothesis."""

    @pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=False)
    @given(seed=st.integers(0, 2**32 - 1))
    def wrapper(case: Case, seed: int) -> None:
        fn(case, np.random.default_rng(seed))

    wrapper.__name__ = fn.__name__
    wrapper.__doc__ = fn.__doc__
    return wrapper


# ----------------------------------------------------------------------------- laws
@lie_law
def test_associativity(case: Case, rng: np.random.Generator) -> None:
    a, b, c = case.element(rng), case.element(rng), case.element(rng)
    close(((a @ b) @ c).as_matrix(), (a @ (b @ c)).as_matrix(), case.tol * 10, "associativity")


@lie_law
def test_compose_matches_matrix(case: Case, rng: np.random.Generator) -> None:
    a, b = case.element(rng), case.element(rng)
    ab = a @ b
    assert ab.shape == case.shape and ab.dtype == a.dtype
    close(ab.as_matrix(), mat(a) @ mat(b), case.tol * 10, "compose")


@lie_law
def test_inverse(case: Case, rng: np.random.Generator) -> None:
    a = case.element(rng)
    eye = np.broadcast_to(np.eye(case.group.matrix_dim), (*case.shape, case.group.matrix_dim, case.group.matrix_dim))
    close((a @ a.inverse()).as_matrix(), eye, case.tol * 10, "a a^-1")
    close((a.inverse() @ a).as_matrix(), eye, case.tol * 10, "a^-1 a")
    close(a.inverse().as_matrix(), np.linalg.inv(mat(a)), case.tol * 10, "inverse matrix")
    close(a.inverse().inverse().as_matrix(), mat(a), case.tol, "double inverse")


@lie_law
def test_identity(case: Case, rng: np.random.Generator) -> None:
    a = case.element(rng)
    like = a._data
    e = (case.group.identity(case.shape, like=like) if case.backend == "torch"
         else case.group.identity(case.shape, dtype=case.dtype))
    assert e.dtype == a.dtype and e.shape == case.shape
    close((e @ a).as_matrix(), mat(a), case.tol, "e a")
    close((a @ e).as_matrix(), mat(a), case.tol, "a e")
    close(e.log(), np.zeros((*case.shape, case.group.tangent_dim)), 0.0, "log e")


@lie_law
def test_exp_log_roundtrip(case: Case, rng: np.random.Generator) -> None:
    """log(exp(xi)) == xi (angles < pi) to 1e-12 (float64) / 1e-5 (float32), and exp(log(g)) == g."""
    xi = np_(case.arr(case.tangent(rng)))  # what the backend actually sees
    g = case.group.exp(case.arr(xi))
    assert g.shape == case.shape and g.dtype == case.arr(xi).dtype
    back = np_(g.log())
    scale = 1.0 + np.max(np.abs(xi), axis=-1, keepdims=True) if xi.size else 1.0
    err = np.abs(back - xi) / scale
    assert (err <= case.tight).all(), f"log(exp(xi)) error {err.max():.3g}"
    a = case.element(rng)
    close(case.group.exp(a.log()).as_matrix(), mat(a), case.tol * 10, "exp(log(a))")


@lie_law
def test_log_angle_bounded(case: Case, rng: np.random.Generator) -> None:
    """Rotation angles returned by log lie in [0, pi] (double cover resolved)."""
    a = case.element(rng)
    w = np_(a.log())[..., -1:] if case.group in (SO2, SE2) else np_(a.log())[..., -3:]
    assert (np.linalg.norm(w, axis=-1) <= math.pi + 1e-6).all()


@lie_law
def test_action_matches_matrix(case: Case, rng: np.random.Generator) -> None:
    a = case.element(rng)
    p = case.points(rng)
    M = mat(a)
    n = case.group.space_dim
    if case.group.matrix_dim == n:  # rotation
        expect = np.einsum("...ij,...j->...i", M, p)
    else:
        expect = np.einsum("...ij,...j->...i", M[..., :n, :n], p) + M[..., :n, n]
    close(a @ case.arr(p), expect, case.tol * 10, "action")
    # one element acting on a batch of points (the matrix fast path)
    a0 = a if not case.shape else a[(0,) * len(case.shape)]
    pts = case.points(rng, (5, 2))
    M0 = mat(a0)
    e0 = pts @ M0[:n, :n].T + (M0[:n, n] if case.group.matrix_dim > n else 0.0)
    out = a0 @ case.arr(pts)
    assert out.dtype == case.arr(pts).dtype
    close(out, e0, case.tol * 10, "action (one pose, many points)")


@lie_law
def test_adjoint(case: Case, rng: np.random.Generator) -> None:
    """exp(Ad(a) xi) == a exp(xi) a^-1."""
    a = case.element(rng)
    xi = case.tangent(rng, max_angle=1.0) * 0.3
    Ad = np_(a.adjoint())
    assert Ad.shape == (*case.shape, case.group.tangent_dim, case.group.tangent_dim)
    lhs = case.group.exp(case.arr(np.einsum("...ij,...j->...i", Ad, xi)))
    rhs = a @ case.group.exp(case.arr(xi)) @ a.inverse()
    close(lhs.as_matrix(), rhs.as_matrix(), case.tol * 100, "adjoint")


@lie_law
def test_matrix_roundtrip(case: Case, rng: np.random.Generator) -> None:
    a = case.element(rng)
    b = case.group.from_matrix(a.as_matrix())
    assert b.dtype == a.dtype and b.shape == a.shape
    close(b.as_matrix(), mat(a), case.tol * 10, "from_matrix(as_matrix)")
    # a perturbed matrix is rejected, then projected onto the group
    M = mat(a) + rng.normal(size=(*case.shape, case.group.matrix_dim, case.group.matrix_dim)) * 1e-2
    if case.group in (SE2, SE3):
        M[..., -1, :] = np.eye(case.group.matrix_dim)[-1]
    with pytest.raises(ValueError, match="project=True"):
        case.group.from_matrix(case.arr(M if case.shape else M))
    c = case.group.from_matrix(case.arr(M), project=True)
    R = mat(c)[..., : case.group.space_dim, : case.group.space_dim]
    close(np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(case.group.space_dim), R.shape), case.tol * 10,
          "projected")
    close(mat(c), mat(a), 0.1, "projection is near")


@lie_law
def test_between_interpolate(case: Case, rng: np.random.Generator) -> None:
    a, b = case.element(rng), case.element(rng)
    close(a.between(b).as_matrix(), mat(a.inverse() @ b), case.tol * 10, "between")
    close(a.interpolate(b, 0.0).as_matrix(), mat(a), case.tol * 10, "interp 0")
    close(a.interpolate(b, 1.0).as_matrix(), mat(b), case.tol * 1000, "interp 1")
    mid = a.interpolate(b, 0.5)
    # geodesic: the midpoint is equally far (in the tangent) from both ends
    d1, d2 = np_(a.between(mid).log()), np_(mid.between(b).log())
    close(d1, d2, case.tol * 1000, "midpoint")
    close(a.plus(b.minus(a)).as_matrix(), mat(b), case.tol * 1000, "plus/minus")


@lie_law
def test_normalize_and_batching(case: Case, rng: np.random.Generator) -> None:
    a = case.element(rng)
    close(a.normalize().as_matrix(), mat(a), case.tol, "normalize is a no-op on the group")
    if case.shape:
        assert len(a) == case.shape[0]
        close(a[0].as_matrix(), mat(a)[0], 0.0, "index")
        s = type(a).stack([a, a], axis=0)
        assert s.shape == (2, *case.shape)
        close(s[1].as_matrix(), mat(a), 0.0, "stack")
        s = type(a).stack([a, a], axis=-1)
        assert s.shape == (*case.shape, 2)
        assert len(list(a)) == case.shape[0]
    else:
        with pytest.raises(TypeError):
            len(a)
    assert type(a).__name__ in repr(a)
    # broadcasting: an unbatched element against the batch
    e = case.element(rng, ())
    close((e @ a).as_matrix(), mat(e) @ mat(a), case.tol * 10, "broadcast compose")


@lie_law
def test_planar_roundtrip(case: Case, rng: np.random.Generator) -> None:
    """SE3.from_planar(se2).to_planar() == se2; SE3 lift acts like SE2 on the ground plane."""
    if case.group is not SE2:
        return
    se2 = case.element(rng)
    se3 = SE3.from_planar(se2)
    assert se3.shape == case.shape and se3.dtype == se2.dtype
    close(se3.to_planar().as_matrix(), mat(se2), case.tol * 10, "planar round trip")
    close(np_(se3.to_planar().xytheta), np_(se2.xytheta), case.tol * 100, "xytheta")
    p = case.points(rng)
    p3 = np.concatenate([p, np.zeros((*case.shape, 1))], axis=-1)
    close(np_(se3 @ case.arr(p3))[..., :2], se2 @ case.arr(p), case.tol * 10, "planar action")


@lie_law
def test_quaternion_double_cover(case: Case, rng: np.random.Generator) -> None:
    if case.group not in (SO3, SE3):
        return
    a = case.element(rng)
    q = np_(a.quat_xyzw)
    t = np_(a.translation) if case.group is SE3 else None
    mk = ((lambda q: SO3.from_quat_xyzw(case.arr(q))) if case.group is SO3
          else (lambda q: SE3.from_quat_xyzw(case.arr(q), case.arr(t))))
    b, c = mk(q), mk(-q)
    close(c.as_matrix(), mat(b), case.tol * 10, "-q is the same rotation")
    close(c.log(), np_(b.log()), case.tol * 100, "log(-q) == log(q)")
    close(b.quat_wxyz, np.concatenate([q[..., 3:], q[..., :3]], axis=-1), case.tol, "wxyz vs xyzw")


# ----------------------------------------------------------------------------- edge cases
EDGE_ANGLES = [0.0, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 5e-3, 1e-2, 2e-2, 0.5, 3.0,
               math.pi - 1e-3, math.pi - 1e-6, math.pi - 1e-7]


def _mp_expm_se3(xi: np.ndarray) -> np.ndarray:
    """First principles: the matrix exponential of hat(xi) at 50 digits (mpmath)."""
    import mpmath as mp

    mp.mp.dps = 50
    v, w = [mp.mpf(float(x)) for x in xi[:3]], [mp.mpf(float(x)) for x in xi[3:]]
    X = mp.matrix([[0, -w[2], w[1], v[0]], [w[2], 0, -w[0], v[1]], [-w[1], w[0], 0, v[2]], [0, 0, 0, 0]])
    E = mp.expm(X)
    return np.array([[float(E[i, j]) for j in range(4)] for i in range(4)])


@pytest.mark.parametrize("theta", EDGE_ANGLES)
@pytest.mark.parametrize("tscale", [1.0, 1e3])
def test_se3_exp_first_principles(theta: float, tscale: float) -> None:
    """SE3.exp (and so V) against a 50-digit matrix exponential, including tiny angles with
    large translations (the wrong-V Taylor branch bug), then log back."""
    rng = np.random.default_rng(int(theta * 1e6) % 1000)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    xi = np.concatenate([rng.normal(size=3) * tscale, theta * axis])
    ref = _mp_expm_se3(xi)
    got = SE3.exp(xi).as_matrix()
    close(got, ref, 1e-15 * (1 + tscale) * 4, f"SE3.exp theta={theta}")
    close(SE3.exp(xi).log(), xi, 1e-12 * (1 + tscale), "log(exp(xi))")
    # float32
    x32 = xi.astype(np.float32)
    close(SE3.exp(x32).as_matrix(), _mp_expm_se3(x32.astype(np.float64)), 2e-6 * (1 + tscale), "float32 exp")
    if theta < math.pi - 1e-6 or theta > math.pi:  # pi - 1e-7 rounds past pi in float32
        close(SE3.exp(x32).log(), x32, 1e-5 * (1 + tscale), "float32 log(exp(xi))")


def test_se3_left_jacobian_series() -> None:
    """V(omega) == sum_k hat(omega)^k / (k+1)! near the identity (where a wrong Taylor branch bites)."""
    for theta in [0.0, 1e-9, 1e-5, 9e-3, 1.1e-2, 0.1]:
        w = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]) * theta
        W = SO3.hat(w)
        ref = np.zeros((3, 3))
        term = np.eye(3)
        for k in range(30):
            ref = ref + term / math.factorial(k + 1)
            term = term @ W
        close(SO3.left_jacobian(w), ref, 2e-16 * 4, f"V theta={theta}")


@pytest.mark.parametrize("group", [SO3, SO2])
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("theta", EDGE_ANGLES + [math.pi])
def test_rotation_edge_angles(group: type, dtype: str, theta: float) -> None:
    axis = (np.array([[1.0, 0, 0], [0, 0, 1.0], [0.48, -0.6, 0.64]]) if group is SO3
            else np.array([[1.0], [-1.0], [1.0]]))
    w = (axis / np.linalg.norm(axis, axis=-1, keepdims=True) * theta).astype(dtype)
    g = group.exp(w)
    th = np.linalg.norm(w.astype(np.float64), axis=-1)
    back = g.log()
    assert back.dtype == np.dtype(dtype)
    assert (np.linalg.norm(back, axis=-1) <= math.pi + (1e-6 if dtype == "float32" else 1e-12)).all()
    tol = 1e-12 if dtype == "float64" else 1e-5
    # the same rotation always
    close(group.exp(back).as_matrix(), g.as_matrix(), tol * 10, "exp(log(g))")
    if (th < math.pi).all():
        close(back, w, tol, f"log(exp) theta={theta}")


def test_log_near_pi_from_matrix() -> None:
    """log of a rotation matrix within 1e-7 of pi (matrix -> quaternion -> atan2 is stable)."""
    for theta in [math.pi, math.pi - 1e-7, math.pi - 1e-10]:
        axis = np.array([0.48, -0.6, 0.64])
        from scipy.spatial.transform import Rotation

        R = Rotation.from_rotvec(axis * theta).as_matrix()
        w = SO3.from_matrix(R).log()
        assert abs(np.linalg.norm(w) - theta) < 1e-9
        close(SO3.exp(w).as_matrix(), R, 1e-12, "near pi")


def test_conventions_against_scipy() -> None:
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    ypr = rng.uniform(-1.5, 1.5, size=(20, 3))
    R_ref = Rotation.from_euler("ZYX", ypr).as_matrix()  # intrinsic ZYX: Rz(yaw) Ry(pitch) Rx(roll)
    g = SO3.from_ypr(ypr[:, 0], ypr[:, 1], ypr[:, 2])
    close(g.as_matrix(), R_ref, 1e-12, "ypr")
    close(g.ypr(), ypr, 1e-12, "ypr back")
    q = Rotation.from_matrix(R_ref).as_quat()  # xyzw
    close(SO3.from_quat_xyzw(q).as_matrix(), R_ref, 1e-12, "xyzw")
    close(SO3.from_rotvec(Rotation.from_matrix(R_ref).as_rotvec()).as_matrix(), R_ref, 1e-12, "rotvec")
    close(SO3.from_z_radians(0.3).as_matrix(), Rotation.from_euler("z", 0.3).as_matrix(), 1e-15, "Rz")
    close(SO3.from_x_radians(0.3).as_matrix(), Rotation.from_euler("x", 0.3).as_matrix(), 1e-15, "Rx")
    close(SO3.from_y_radians(0.3).as_matrix(), Rotation.from_euler("y", 0.3).as_matrix(), 1e-15, "Ry")
    T = SE3.from_quat_xyzw(q[0], [1.0, 2.0, 3.0])
    close(T.translation, [1.0, 2.0, 3.0], 0.0, "translation")
    close(T.rotation.as_matrix(), R_ref[0], 1e-12, "rotation")
    # to_planar reads yaw of the ZYX decomposition
    Tp = SE3.from_rotation_translation(SO3.from_ypr(0.7, 0.2, -0.1), np.array([1.0, 2.0, 3.0]))
    close(Tp.to_planar().xytheta, [1.0, 2.0, 0.7], 1e-12, "to_planar")
    close(SE2.from_xytheta(1.0, 2.0, 0.7).as_matrix(),
          [[math.cos(0.7), -math.sin(0.7), 1], [math.sin(0.7), math.cos(0.7), 2], [0, 0, 1]], 1e-15, "SE2 matrix")


def test_so3_left_jacobian_finite_differences() -> None:
    """exp(omega + d) ~= exp(J_l(omega) d) exp(omega): J_l against central differences."""
    rng = np.random.default_rng(3)
    for omega in [np.zeros(3), rng.normal(size=3) * 1e-3, rng.normal(size=3), np.array([0.0, 0.0, 3.0])]:
        J = SO3.left_jacobian(omega)
        R0inv = SO3.exp(omega).inverse()
        eps = 1e-6
        num = np.zeros((3, 3))
        for i in range(3):
            d = np.zeros(3)
            d[i] = eps
            num[:, i] = ((SO3.exp(omega + d) @ R0inv).log() - (SO3.exp(omega - d) @ R0inv).log()) / (2 * eps)
        close(J, num, 1e-8, "J_l")


def test_normalize_keeps_many_compositions_orthonormal() -> None:
    """2^20 (~10^6) compositions by repeated squaring, and 10^4 sequential ones with normalize."""
    g = SE3.exp(np.array([1e-3, 2e-3, 0.0, 1e-7, 2e-7, 3e-7]))
    p = g
    for _ in range(20):
        p = (p @ p).normalize()
    R = p.rotation.as_matrix()
    close(R.T @ R, np.eye(3), 1e-12, "orthonormal after 2^20")
    close(p.log()[3:], np.array([1e-7, 2e-7, 3e-7]) * 2**20, 1e-9, "angle accumulates exactly")
    r = SO3.exp(np.array([0.01, -0.02, 0.03]))
    acc = SO3.identity()
    for _ in range(10_000):
        acc = (acc @ r).normalize()
    q = acc.quat_wxyz
    assert abs(float(q @ q) - 1.0) < 1e-14
    R = acc.as_matrix()
    close(R.T @ R, np.eye(3), 1e-13, "orthonormal after 1e4 sequential")


def test_errors() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        SE3.exp(np.zeros(5))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        SE3.identity() @ np.zeros((4, 2))
    with pytest.raises(ValueError, match=r"\(\.\.\., 4, 4\)"):
        SE3.from_matrix(np.eye(3))
    with pytest.raises(ValueError, match="NaN"):
        SE3.from_matrix(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="NaN"):
        SO3.from_quat_wxyz([np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="zero norm"):
        SO3.from_quat_wxyz([0.0, 0, 0, 0])
    with pytest.raises(ValueError, match="not a rotation"):
        SO3.from_matrix(np.diag([1.0, 1.0, -1.0]))  # a reflection
    R = SO3.from_matrix(np.diag([1.0, 1.0, -1.0]), project=True).as_matrix()
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(TypeError):
        SE3.identity() @ SO3.identity()
    with pytest.raises(AttributeError):
        SE3.identity()._data = None  # type: ignore[misc]
    with pytest.raises(ValueError):  # numpy data is read-only
        SE3.identity().translation[0] = 1.0


def test_import_does_not_import_torch() -> None:
    code = ("import sys, logogeo.lie, logogeo; from logogeo import SE3; SE3.exp([0.1]*6).log(); "
            "assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_python_inputs() -> None:
    g = SE2.from_xytheta(1, 2, 0)
    assert g.dtype == np.float64 and g.shape == ()
    close(SE2.from_xytheta(np.array([[1.0, 2.0, 0.5]])).xytheta, [[1.0, 2.0, 0.5]], 1e-15, "array form")
    close(SE3.identity() @ [1.0, 2.0, 3.0], [1.0, 2.0, 3.0], 0.0, "list points")
    assert SE3.identity((2, 3)).shape == (2, 3)
    assert SO3.exp(np.zeros((4, 3), dtype=np.float32)).dtype == np.float32


# ----------------------------------------------------------------------------- torch
needs_torch = pytest.mark.skipif(torch is None, reason="torch not installed")


@needs_torch
@pytest.mark.parametrize("group", GROUPS)
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_torch_gradients_finite_at_identity(group: type, dtype: str) -> None:
    dt = getattr(torch, dtype)
    xi = torch.zeros(2, group.tangent_dim, dtype=dt, requires_grad=True)
    g = group.exp(xi)
    p = torch.ones(2, group.space_dim, dtype=dt)
    loss = g.log().sum() + g.as_matrix().sum() + (g @ p).sum() + (g @ g).log().sum() + g.inverse().log().sum()
    loss = loss + group.from_matrix(g.as_matrix()).log().sum() + g.adjoint().sum()
    if group is SO3:
        loss = loss + g.ypr().sum()
    (grad,) = torch.autograd.grad(loss, xi)
    assert torch.isfinite(grad).all(), grad
    # d log(exp(xi)) / d xi = I at the identity
    (j,) = torch.autograd.grad(group.exp(xi).log()[:, 0].sum(), xi)
    assert torch.allclose(j[:, 0], torch.ones(2, dtype=dt)) and torch.allclose(j[:, 1:], torch.zeros_like(j[:, 1:]))


@needs_torch
@pytest.mark.parametrize("group", GROUPS)
def test_torch_gradcheck(group: type) -> None:
    rng = np.random.default_rng(0)
    xi0 = Case(group, (3,), "float64", "numpy").tangent(rng, max_angle=2.5)
    xi0[0] = 0.0  # identity
    xi0[1, -1] = 1e-7  # tiny angle (Taylor branch)
    xi = torch.tensor(xi0, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: group.exp(x).log(), (xi,))
    assert torch.autograd.gradcheck(lambda x: group.exp(x).as_matrix(), (xi,))


@needs_torch
def test_torch_keeps_dtype_device_and_mixing_fails() -> None:
    x = torch.zeros(3, 6, dtype=torch.float32)
    g = SE3.exp(x)
    assert g.dtype == torch.float32 and g.device == x.device
    assert isinstance(g.as_matrix(), torch.Tensor) and g.as_matrix().dtype == torch.float32
    with pytest.raises(TypeError):
        _ = g @ SE3.identity((3,))
    s = SE3.sample_uniform(torch.Generator().manual_seed(0), (4,), dtype=torch.float64)
    assert isinstance(s._data, torch.Tensor) and s.dtype == torch.float64


# ----------------------------------------------------------------------------- blocked execution
@pytest.mark.parametrize("group", GROUPS)
def test_blocked_kernels_match_single_pass(group: type, monkeypatch: pytest.MonkeyPatch) -> None:
    """The cache-blocked numpy path (large batches) gives the same results as the single pass,
    including broadcasting of an unbatched or size-1 operand and ragged last blocks."""
    import logogeo.lie._base as base

    case = Case(group, (5, 11), "float64", "numpy")
    rng = np.random.default_rng(7)
    a, b = case.element(rng), case.element(rng)
    one, single = case.element(rng, (1, 11)), case.element(rng, ())
    xi, p = case.tangent(rng), case.points(rng)

    def everything() -> list[np.ndarray]:
        return [
            (a @ b).parameters, a.inverse().parameters, a @ p, group.exp(xi).parameters, a.log(),
            a.as_matrix(), a.normalize().parameters, a.between(b).parameters,
            (one @ a).parameters, (a @ single).parameters, (single @ a).parameters, one @ p,
        ]

    ref = [np.array(x) for x in everything()]
    monkeypatch.setattr(base, "CHUNK", 4)  # 55 elements -> 14 blocks, the last one ragged
    for r, x in zip(ref, everything()):
        assert r.shape == x.shape
        np.testing.assert_array_equal(r, x)
