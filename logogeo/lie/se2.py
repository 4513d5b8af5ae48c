"""SE(2): planar rigid motions (rotation as a unit complex number plus a translation).

Parameters ``(..., 4)`` = (cos theta, sin theta, x, y); tangent ``(..., 3)`` = (vx, vy, omega)
(translation first). For a chassis pose ``T_world_base``, (x, y) is the base origin on the
ground plane and theta the heading (x forward, y left, counter-clockwise positive).
"""

from __future__ import annotations

from logogeo._array import Array, as_float_array, namespace
from logogeo.lie._base import SEBase, check_finite, check_last_dim, matrix_from_rows, stack_last
from logogeo.lie.so2 import SO2

__all__ = ["SE2"]


class SE2(SEBase):
    """A batch of planar poses."""

    __slots__ = ()
    Rot = SO2
    param_dim = 4
    tangent_dim = 3
    matrix_dim = 3
    space_dim = 2
    _identity_params = (1.0, 0.0, 0.0, 0.0)
    _param_names = "cos_sin_xy"

    @classmethod
    def from_xytheta(cls, x: Array, y: Array | None = None, theta: Array | None = None) -> SE2:
        """From (x, y, theta) (batch shapes broadcast), or from one ``(..., 3)`` array."""
        if y is None and theta is None:
            xp, a = as_float_array(x, "SE2.from_xytheta")
            check_last_dim(a, 3, "SE2.from_xytheta")
            x, y, theta = a[..., 0], a[..., 1], a[..., 2]
        elif y is None or theta is None:
            raise TypeError("SE2.from_xytheta takes x, y, theta (or a single (..., 3) array)")
        xp = namespace(x, y, theta)
        _, x = as_float_array(x, "SE2.from_xytheta(x)", xp=xp)
        _, y = as_float_array(y, "SE2.from_xytheta(y)", xp=xp)
        _, theta = as_float_array(theta, "SE2.from_xytheta(theta)", xp=xp)
        for v, nm in ((x, "x"), (y, "y"), (theta, "theta")):
            check_finite(xp, v, f"SE2.from_xytheta({nm})")
        return cls._from_comps(xp, [xp.cos(theta), xp.sin(theta), x, y])

    @property
    def xytheta(self) -> Array:
        """``(..., 3)`` = (x, y, theta), theta in ``(-pi, pi]``."""
        xp = namespace(self._data)
        c, s, x, y = self._comps()
        return stack_last(xp, [x, y, xp.atan2(s, c)])

    @property
    def theta(self) -> Array:
        """The heading in ``(-pi, pi]``, batch shape."""
        xp = namespace(self._data)
        return xp.atan2(self._data[1], self._data[0])

    @property
    def unit_complex_xy(self) -> Array:
        """``(..., 4)`` = (cos, sin, x, y)."""
        return self.parameters

    def adjoint(self) -> Array:
        """``(..., 3, 3)`` = ``[[R, (ty, -tx)^T], [0, 1]]`` for tangents ordered (vx, vy, omega)."""
        xp = namespace(self._data)
        c, s, x, y = self._comps()
        z = xp.zeros_like(c)
        return matrix_from_rows(xp, [[c, -s, y], [s, c, -x], [z, z, z + 1.0]])
