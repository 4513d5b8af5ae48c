"""SO(2): planar rotations stored as unit complex numbers (cos theta, sin theta).

``R_a_b @ p_b = p_a`` with ``R = [[cos, -sin], [sin, cos]]``; angles in radians,
counter-clockwise positive. The tangent is the angle ``(..., 1)``; ``log`` returns it in
``(-pi, pi]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from logogeo._array import Array, as_float_array, max_abs, namespace
from logogeo.lie._base import (
    Comps,
    SOBase,
    check_finite,
    check_matrix_shape,
    default_atol,
    draw,
)

__all__ = ["SO2"]

_SMALL = 1e-4  # theta^2 below this uses Taylor series


def v_coeffs(xp: Any, theta: Array) -> tuple[Array, Array, Array, Array]:
    """``(cos, sin, a, b)`` with ``a = sin(t)/t`` and ``b = (1 - cos t)/t`` (V = [[a, -b], [b, a]])."""
    t2 = theta * theta
    small = t2 < _SMALL
    c, s = xp.cos(theta), xp.sin(theta)
    ts = xp.where(small, 1.0, theta)
    a = xp.where(small, 1.0 - t2 * (1.0 / 6.0) + t2 * t2 * (1.0 / 120.0) - t2 * t2 * t2 * (1.0 / 5040.0), s / ts)
    b = xp.where(small, theta * (0.5 - t2 * (1.0 / 24.0) + t2 * t2 * (1.0 / 720.0)), (1.0 - c) / ts)
    return c, s, a, b


def half_cot(xp: Any, c: Array, s: Array) -> tuple[Array, Array]:
    """``(theta, alpha)`` for the unit complex (c, s): ``alpha = (theta/2) cot(theta/2)``."""
    theta = xp.atan2(s, c)
    t2 = theta * theta
    small = t2 < _SMALL
    pos = c >= 0
    # cot(t/2) = (1 + c)/s = s/(1 - c); use the form without cancellation
    num = xp.where(pos, 1.0 + c, s)
    den = xp.where(pos, s, 1.0 - c)
    den = xp.where(small, 1.0, den)
    alpha = xp.where(small, 1.0 - t2 * (1.0 / 12.0) - t2 * t2 * (1.0 / 720.0) - t2 * t2 * t2 * (1.0 / 30240.0),
                     0.5 * theta * num / den)
    return theta, alpha


class SO2(SOBase):
    """A batch of planar rotations (parameters ``(..., 2)`` = (cos, sin))."""

    __slots__ = ()
    param_dim = 2
    tangent_dim = 1
    matrix_dim = 2
    space_dim = 2
    _identity_params = (1.0, 0.0)
    _param_names = "cos_sin"

    @classmethod
    def from_radians(cls, theta: Array) -> SO2:
        """From angles (radians, any shape = the batch shape)."""
        xp, t = as_float_array(theta, "SO2.from_radians")
        return cls._from_comps(xp, [xp.cos(t), xp.sin(t)])

    @classmethod
    def from_matrix(cls, matrix: Array, project: bool = False, atol: float | None = None) -> SO2:
        """From 2x2 rotation matrices ``(..., 2, 2)``; ValueError on a non-rotation unless ``project``."""
        xp, R = as_float_array(matrix, "SO2.from_matrix")
        check_matrix_shape(R, 2, "SO2.from_matrix")
        check_finite(xp, R, "SO2.from_matrix")
        r00, r01, r10, r11 = R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1]
        if project:
            c, s = r00 + r11, r10 - r01  # nearest rotation in the Frobenius norm
        else:
            c, s = r00, r10
            if math.prod(R.shape):
                tol = default_atol(R.dtype) if atol is None else atol
                err = max(
                    max_abs(xp, r00 - r11),
                    max_abs(xp, r01 + r10),
                    max_abs(xp, r00 * r00 + r10 * r10 - 1.0),
                )
                if err > tol:
                    raise ValueError(f"SO2.from_matrix: not a rotation matrix (deviation {err:.3g} > atol {tol:.3g}); "
                                     "pass project=True to project onto SO(2)")
        n2 = c * c + s * s
        if math.prod(R.shape) and bool(xp.any(n2 < 1e-24)):
            raise ValueError("SO2.from_matrix: cannot project a (near) zero matrix")
        inv = 1.0 / xp.sqrt(n2)
        return cls._from_comps(xp, [c * inv, s * inv])

    @classmethod
    def sample_uniform(cls, rng: Any = None, shape: int | Sequence[int] = (), dtype: Any = None,
                       like: Array | None = None) -> SO2:
        """Angles uniform in ``[-pi, pi)``."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        u = draw(rng, "uniform", shape, dtype, like)
        return cls.from_radians(u * 3.141592653589793)

    @property
    def radians(self) -> Array:
        """The angle in ``(-pi, pi]``, batch shape."""
        xp = namespace(self._data)
        c, s = self._comps()
        return xp.atan2(s, c)

    @property
    def unit_complex(self) -> Array:
        """``(..., 2)`` = (cos, sin)."""
        return self.parameters

    def adjoint(self) -> Array:
        """``Ad = 1`` ``(..., 1, 1)``."""
        xp = namespace(self._data)
        c = self._data[0]
        return xp.reshape(xp.ones_like(c), (*c.shape, 1, 1))

    # ------------------------------------------------------------------ kernels
    @classmethod
    def _k_compose(cls, xp: Any, a: Comps, b: Comps) -> Comps:
        ac, as_ = a
        bc, bs = b
        return [ac * bc - as_ * bs, as_ * bc + ac * bs]

    @classmethod
    def _k_inverse(cls, xp: Any, a: Comps) -> Comps:
        return [a[0], -a[1]]

    @classmethod
    def _k_apply(cls, xp: Any, a: Comps, p: Comps) -> Comps:
        c, s = a
        px, py = p
        return [c * px - s * py, s * px + c * py]

    @classmethod
    def _k_exp(cls, xp: Any, tangent: Comps) -> Comps:
        (t,) = tangent
        return [xp.cos(t), xp.sin(t)]

    @classmethod
    def _k_log(cls, xp: Any, a: Comps) -> Comps:
        return [xp.atan2(a[1], a[0])]

    @classmethod
    def _k_exp_V(cls, xp: Any, omega: Comps, v: Comps) -> tuple[Comps, Comps]:
        (theta,) = omega
        c, s, a, b = v_coeffs(xp, theta)
        vx, vy = v
        return [c, s], [a * vx - b * vy, b * vx + a * vy]

    @classmethod
    def _k_log_Vinv(cls, xp: Any, a: Comps, t: Comps) -> tuple[Comps, Comps]:
        c, s = a
        theta, alpha = half_cot(xp, c, s)
        tx, ty = t
        h = 0.5 * theta
        return [theta], [alpha * tx + h * ty, alpha * ty - h * tx]

    @classmethod
    def _k_affine_rows(cls, xp: Any, a: Comps) -> list[list[Array]]:
        c, s = a
        return [[c, -s], [s, c]]

    @classmethod
    def _k_normalize(cls, xp: Any, a: Comps) -> Comps:
        c, s = a
        inv = 1.0 / xp.sqrt(c * c + s * s)
        return [c * inv, s * inv]
