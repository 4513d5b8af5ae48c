"""SO(3): 3D rotations stored as unit quaternions (w, x, y, z).

Conventions: Hamilton quaternions, ``q = w + x i + y j + z k``; ``R(q) p = q p q*``. A
rotation ``R_a_b`` maps b-coordinates into a (``SO3 @ p``). Accessors and constructors always
name the quaternion order (``wxyz`` or ``xyzw``). The tangent is the rotation vector
``omega = theta * axis`` ``(..., 3)``; ``log`` returns ``theta in [0, pi]`` whatever the sign of
the stored quaternion (the double cover). Yaw-pitch-roll are intrinsic ZYX angles:
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

Small-angle branches use Taylor series below ``theta^2 < 1e-4`` (errors below 1e-17), and the
"double where" trick keeps gradients finite at the identity.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from logogeo._array import Array, as_float_array, max_abs, namespace
from logogeo.lie._base import (
    Comps,
    SOBase,
    check_finite,
    check_last_dim,
    check_matrix_shape,
    default_atol,
    draw,
    matrix_from_rows,
    stack_last,
)

__all__ = ["SO3"]

_SMALL = 1e-4  # theta^2 below this uses Taylor series


def _cross(xp: Any, a: Comps, b: Comps) -> Comps:
    ax, ay, az = a
    bx, by, bz = b
    return [ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx]


def quat_rotate(w: Array, x: Array, y: Array, z: Array, p: Comps) -> Comps:
    """Rotate points ``p`` by the unit quaternion (w, x, y, z): ``p + w t + u x t``, ``t = 2 u x p``."""
    px, py, pz = p
    tx = (y * pz - z * py) * 2.0
    ty = (z * px - x * pz) * 2.0
    tz = (x * py - y * px) * 2.0
    return [px + w * tx + (y * tz - z * ty), py + w * ty + (z * tx - x * tz), pz + w * tz + (x * ty - y * tx)]


def exp_coeffs(xp: Any, theta2: Array) -> tuple[Array, Array, Array]:
    """``(k, c, safe)``: ``k = sin(theta/2)/theta``, ``c = cos(theta/2)``, ``safe`` = theta^2 or 1 where small."""
    small = theta2 < _SMALL
    safe = xp.where(small, 1.0, theta2)
    theta = xp.sqrt(safe)
    half = theta * 0.5
    k = xp.where(small, 0.5 - theta2 * (1.0 / 48.0) + theta2 * theta2 * (1.0 / 3840.0), xp.sin(half) / theta)
    c = xp.where(small, 1.0 - theta2 * 0.125 + theta2 * theta2 * (1.0 / 384.0), xp.cos(half))
    return k, c, safe


def log_coeffs(xp: Any, q: Comps) -> tuple[Array, Array, Array, Array]:
    """``(f, w, n2, small)`` for a quaternion with the sign chosen so that ``w >= 0``.

    ``omega = f * s * (x, y, z)`` with ``s = sign`` folded into ``f``; ``theta = |f| * n``,
    ``f = 2 atan2(n, w) / n``. Scale-invariant (q need not be exactly unit).
    """
    w0, x, y, z = q
    w = xp.abs(w0)
    n2 = x * x + y * y + z * z
    w2 = w * w
    small = n2 < (_SMALL * 0.25) * w2
    n = xp.sqrt(xp.where(small, 1.0, n2))
    ws = xp.where(small, w, 1.0)
    r2 = n2 / (ws * ws)
    f_small = (2.0 - r2 * (2.0 / 3.0) + r2 * r2 * 0.4) / ws
    f = xp.where(small, f_small, 2.0 * xp.atan2(n, w) / n)
    return xp.where(w0 < 0, -f, f), w, n2, small


class SO3(SOBase):
    """A batch of 3D rotations (unit quaternions, parameters ``(..., 4)`` in wxyz order)."""

    __slots__ = ()
    param_dim = 4
    tangent_dim = 3
    matrix_dim = 3
    space_dim = 3
    _identity_params = (1.0, 0.0, 0.0, 0.0)
    _param_names = "wxyz"

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_quat_wxyz(cls, quat: Array) -> SO3:
        """From quaternions ``(..., 4)`` ordered (w, x, y, z); normalised, zero norm rejected."""
        xp, q = as_float_array(quat, "SO3.from_quat_wxyz")
        check_last_dim(q, 4, "SO3.from_quat_wxyz")
        return cls._from_quat(xp, [q[..., 0], q[..., 1], q[..., 2], q[..., 3]], "SO3.from_quat_wxyz", q)

    @classmethod
    def from_quat_xyzw(cls, quat: Array) -> SO3:
        """From quaternions ``(..., 4)`` ordered (x, y, z, w) (scipy, ROS, TUM files)."""
        xp, q = as_float_array(quat, "SO3.from_quat_xyzw")
        check_last_dim(q, 4, "SO3.from_quat_xyzw")
        return cls._from_quat(xp, [q[..., 3], q[..., 0], q[..., 1], q[..., 2]], "SO3.from_quat_xyzw", q)

    @classmethod
    def _from_quat(cls, xp: Any, comps: Comps, what: str, raw: Array) -> SO3:
        check_finite(xp, raw, what)
        n2 = comps[0] ** 2 + comps[1] ** 2 + comps[2] ** 2 + comps[3] ** 2
        if math.prod(raw.shape) and bool(xp.any(n2 < 1e-12)):
            raise ValueError(f"{what}: quaternion of (near) zero norm")
        inv = 1.0 / xp.sqrt(n2)
        return cls._from_comps(xp, [c * inv for c in comps])

    @classmethod
    def from_rotvec(cls, rotvec: Array) -> SO3:
        """From rotation vectors ``(..., 3)`` (axis times angle in radians); same as :meth:`exp`."""
        return cls.exp(rotvec)

    @classmethod
    def _axis_angle(cls, angle: Array, axis: int) -> SO3:
        xp, a = as_float_array(angle, "SO3 angle")
        h = a * 0.5
        c, s = xp.cos(h), xp.sin(h)
        z = xp.zeros_like(c)
        comps = [c, z, z, z]
        comps[axis + 1] = s
        return cls._from_comps(xp, comps)

    @classmethod
    def from_x_radians(cls, angle: Array) -> SO3:
        """Rotation about the x axis by ``angle`` (batch shape = ``angle.shape``)."""
        return cls._axis_angle(angle, 0)

    @classmethod
    def from_y_radians(cls, angle: Array) -> SO3:
        """Rotation about the y axis by ``angle``."""
        return cls._axis_angle(angle, 1)

    @classmethod
    def from_z_radians(cls, angle: Array) -> SO3:
        """Rotation about the z axis by ``angle``."""
        return cls._axis_angle(angle, 2)

    @classmethod
    def from_ypr(cls, yaw: Array, pitch: Array, roll: Array) -> SO3:
        """Intrinsic ZYX angles: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (batch shapes broadcast)."""
        xp = namespace(yaw, pitch, roll)
        _, yaw = as_float_array(yaw, "SO3.from_ypr(yaw)", xp=xp)
        _, pitch = as_float_array(pitch, "SO3.from_ypr(pitch)", xp=xp)
        _, roll = as_float_array(roll, "SO3.from_ypr(roll)", xp=xp)
        cy, sy = xp.cos(yaw * 0.5), xp.sin(yaw * 0.5)
        cp, sp = xp.cos(pitch * 0.5), xp.sin(pitch * 0.5)
        cr, sr = xp.cos(roll * 0.5), xp.sin(roll * 0.5)
        return cls._from_comps(
            xp,
            [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ],
        )

    @classmethod
    def from_matrix(cls, matrix: Array, project: bool = False, atol: float | None = None) -> SO3:
        """From rotation matrices ``(..., 3, 3)``.

        Raises ValueError when ``R^T R`` differs from I or ``det R`` from 1 by more than ``atol``
        (default 1e-5 for float64, 1e-4 for float32), unless ``project=True``: then the nearest
        rotation in the Frobenius norm (SVD, ``U diag(1, 1, det(U V^T)) V^T``) is used.
        """
        xp, R = as_float_array(matrix, "SO3.from_matrix")
        check_matrix_shape(R, 3, "SO3.from_matrix")
        check_finite(xp, R, "SO3.from_matrix")
        if project:
            U, _, Vh = xp.linalg.svd(R)
            d = xp.linalg.det(U @ Vh)
            Vh = xp.concat([Vh[..., :2, :], Vh[..., 2:, :] * d[..., None, None]], axis=-2)
            R = U @ Vh
        elif math.prod(R.shape):
            tol = default_atol(R.dtype) if atol is None else atol
            RtR = xp.matrix_transpose(R) @ R if hasattr(xp, "matrix_transpose") else xp.linalg.matrix_transpose(R) @ R
            eye = xp.eye(3, dtype=R.dtype, device=None if xp is np else R.device)
            err = max_abs(xp, RtR - eye)
            det_err = max_abs(xp, xp.linalg.det(R) - 1.0)
            if err > tol or det_err > tol:
                raise ValueError(
                    f"SO3.from_matrix: not a rotation matrix (max |R^T R - I| = {err:.3g}, "
                    f"max |det R - 1| = {det_err:.3g}, atol {tol:.3g}); pass project=True to project onto SO(3)"
                )
        return cls._from_comps(xp, cls._k_from_matrix(xp, R))

    @classmethod
    def _k_from_matrix(cls, xp: Any, R: Array) -> Comps:
        r = [[R[..., i, j] for j in range(3)] for i in range(3)]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
        e0 = 1.0 + r00 + r11 + r22
        e1 = 1.0 + r00 - r11 - r22
        e2 = 1.0 - r00 + r11 - r22
        e3 = 1.0 - r00 - r11 + r22
        cands = [
            [e0, r21 - r12, r02 - r20, r10 - r01],
            [r21 - r12, e1, r01 + r10, r02 + r20],
            [r02 - r20, r01 + r10, e2, r12 + r21],
            [r10 - r01, r02 + r20, r12 + r21, e3],
        ]
        # Shepperd: use the candidate with the largest diagonal term (well conditioned)
        use1 = (e1 > e0) & (e1 >= e2) & (e1 >= e3)
        use2 = (e2 > e0) & (e2 > e1) & (e2 >= e3)
        use3 = (e3 > e0) & (e3 > e1) & (e3 > e2)
        q = cands[0]
        for mask, cand in ((use1, cands[1]), (use2, cands[2]), (use3, cands[3])):
            q = [xp.where(mask, ci, qi) for ci, qi in zip(cand, q)]
        n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
        inv = 1.0 / xp.sqrt(n2)
        inv = xp.where(q[0] < 0, -inv, inv)  # canonical sign: w >= 0
        return [qi * inv for qi in q]

    @classmethod
    def sample_uniform(cls, rng: Any = None, shape: int | Sequence[int] = (), dtype: Any = None,
                       like: Array | None = None) -> SO3:
        """Rotations uniform in the Haar measure (normalised Gaussian quaternions).

        ``rng``: a ``numpy.random.Generator``, a seed, ``None``, or a ``torch.Generator``.
        """
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        q = draw(rng, "normal", (*shape, 4), dtype, like)
        xp = namespace(q)
        comps = [q[..., i] for i in range(4)]
        inv = 1.0 / xp.sqrt(comps[0] ** 2 + comps[1] ** 2 + comps[2] ** 2 + comps[3] ** 2)
        return cls._from_comps(xp, [c * inv for c in comps])

    # ------------------------------------------------------------------ accessors
    @property
    def quat_wxyz(self) -> Array:
        """The unit quaternion ``(..., 4)`` in (w, x, y, z) order (sign as stored)."""
        return self.parameters

    @property
    def quat_xyzw(self) -> Array:
        """The unit quaternion ``(..., 4)`` in (x, y, z, w) order (sign as stored)."""
        xp = namespace(self._data)
        w, x, y, z = self._comps()
        return stack_last(xp, [x, y, z, w])

    def rotvec(self) -> Array:
        """The rotation vector ``(..., 3)`` (= :meth:`log`), angle in [0, pi]."""
        return self.log()

    def ypr(self) -> Array:
        """Intrinsic ZYX angles ``(..., 3)`` ordered (yaw, pitch, roll); pitch in [-pi/2, pi/2]."""
        xp = namespace(self._data)
        w, x, y, z = self._comps()
        r00 = 1.0 - 2.0 * (y * y + z * z)
        r10 = 2.0 * (x * y + w * z)
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        yaw = xp.atan2(r10, r00)
        pitch = xp.atan2(-r20, xp.sqrt(r00 * r00 + r10 * r10))
        roll = xp.atan2(r21, r22)
        return stack_last(xp, [yaw, pitch, roll])

    def adjoint(self) -> Array:
        """``Ad(R) = R`` ``(..., 3, 3)``."""
        return self.as_matrix()

    @staticmethod
    def hat(omega: Array) -> Array:
        """Skew matrices ``(..., 3, 3)`` with ``hat(w) @ p == cross(w, p)``."""
        xp, w = as_float_array(omega, "SO3.hat")
        check_last_dim(w, 3, "SO3.hat")
        x, y, z = w[..., 0], w[..., 1], w[..., 2]
        o = xp.zeros_like(x)
        return matrix_from_rows(xp, [[o, -z, y], [z, o, -x], [-y, x, o]])

    @classmethod
    def left_jacobian(cls, omega: Array) -> Array:
        """Left Jacobian ``J_l(omega)`` ``(..., 3, 3)`` (= the V matrix of SE3.exp).

        ``exp(omega + d) ~= exp(J_l(omega) d) @ exp(omega)`` for small ``d``.
        """
        xp, w = as_float_array(omega, "SO3.left_jacobian")
        check_last_dim(w, 3, "SO3.left_jacobian")
        cols = []
        for i in range(3):
            e = [xp.zeros_like(w[..., 0]) for _ in range(3)]
            e[i] = e[i] + 1.0
            _, col = cls._k_exp_V(xp, [w[..., 0], w[..., 1], w[..., 2]], e)
            cols.append(col)
        return matrix_from_rows(xp, [[cols[j][i] for j in range(3)] for i in range(3)])

    # ------------------------------------------------------------------ kernels
    @classmethod
    def _k_compose(cls, xp: Any, a: Comps, b: Comps) -> Comps:
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]

    @classmethod
    def _k_inverse(cls, xp: Any, a: Comps) -> Comps:
        w, x, y, z = a
        return [w, -x, -y, -z]

    @classmethod
    def _k_apply(cls, xp: Any, a: Comps, p: Comps) -> Comps:
        return quat_rotate(*a, p)

    @classmethod
    def _k_exp(cls, xp: Any, tangent: Comps) -> Comps:
        wx, wy, wz = tangent
        k, c, _ = exp_coeffs(xp, wx * wx + wy * wy + wz * wz)
        return [c, k * wx, k * wy, k * wz]

    @classmethod
    def _k_log(cls, xp: Any, a: Comps) -> Comps:
        f, _, _, _ = log_coeffs(xp, a)
        return [f * a[1], f * a[2], f * a[3]]

    @classmethod
    def _k_exp_V(cls, xp: Any, omega: Comps, v: Comps) -> tuple[Comps, Comps]:
        wx, wy, wz = omega
        theta2 = wx * wx + wy * wy + wz * wz
        k, c, safe = exp_coeffs(xp, theta2)
        # V = I + A [w]x + B [w]x^2 with A = (1 - cos t)/t^2 = 2 k^2, B = (t - sin t)/t^3 = (1 - 2 k c)/t^2
        A = 2.0 * k * k
        B = xp.where(
            theta2 < _SMALL,
            1.0 / 6.0 - theta2 * (1.0 / 120.0) + theta2 * theta2 * (1.0 / 5040.0)
            - theta2 * theta2 * theta2 * (1.0 / 362880.0),
            (1.0 - 2.0 * k * c) / safe,
        )
        wv = _cross(xp, omega, v)
        wwv = _cross(xp, omega, wv)
        t = [vi + A * a1 + B * a2 for vi, a1, a2 in zip(v, wv, wwv)]
        return [c, k * wx, k * wy, k * wz], t

    @classmethod
    def _k_log_Vinv(cls, xp: Any, a: Comps, t: Comps) -> tuple[Comps, Comps]:
        f, w, n2, small = log_coeffs(xp, a)
        omega = [f * a[1], f * a[2], f * a[3]]
        theta2 = f * f * n2
        # V^-1 = I - 1/2 [w]x + C [w]x^2, C = (1 - (t/2) cot(t/2)) / t^2, (t/2) cot(t/2) = |f| w / 2
        C = xp.where(
            small,
            1.0 / 12.0 + theta2 * (1.0 / 720.0) + theta2 * theta2 * (1.0 / 30240.0),
            (1.0 - xp.abs(f) * w * 0.5) / xp.where(small, 1.0, theta2),
        )
        wt = _cross(xp, omega, t)
        wwt = _cross(xp, omega, wt)
        v = [ti - 0.5 * a1 + C * a2 for ti, a1, a2 in zip(t, wt, wwt)]
        return omega, v

    @classmethod
    def _k_affine_rows(cls, xp: Any, a: Comps) -> list[list[Array]]:
        w, x, y, z = a
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz = x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        return [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]

    @classmethod
    def _k_normalize(cls, xp: Any, a: Comps) -> Comps:
        w, x, y, z = a
        inv = 1.0 / xp.sqrt(w * w + x * x + y * y + z * z)
        return [w * inv, x * inv, y * inv, z * inv]

