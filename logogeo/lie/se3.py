"""SE(3): rigid motions stored as a unit quaternion (w, x, y, z) plus a translation.

Parameters ``(..., 7)`` = (qw, qx, qy, qz, tx, ty, tz); tangent ``(..., 6)`` = (v, omega)
(translation first, as Sophus, manif and jaxlie). ``T_a_b @ p_b = p_a``; ``T_a_b @ T_b_c =
T_a_c``. ``exp(v, omega) = (exp(omega), V(omega) v)`` with ``V`` the left Jacobian of SO(3).
"""

from __future__ import annotations

from logogeo._array import Array, as_float_array, namespace
from logogeo.lie._base import SEBase, check_finite, check_last_dim
from logogeo.lie.se2 import SE2
from logogeo.lie.so3 import SO3

__all__ = ["SE3"]


class SE3(SEBase):
    """A batch of 3D poses."""

    __slots__ = ()
    Rot = SO3
    param_dim = 7
    tangent_dim = 6
    matrix_dim = 4
    space_dim = 3
    _identity_params = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    _param_names = "wxyz_xyz"

    @classmethod
    def from_quat_wxyz(cls, quat: Array, translation: Array | None = None) -> SE3:
        """From quaternions ``(..., 4)`` in (w, x, y, z) order and translations ``(..., 3)``."""
        rot = SO3.from_quat_wxyz(quat)
        return cls._with_translation(rot, translation)

    @classmethod
    def from_quat_xyzw(cls, quat: Array, translation: Array | None = None) -> SE3:
        """From quaternions ``(..., 4)`` in (x, y, z, w) order (TUM, ROS, scipy) and translations."""
        rot = SO3.from_quat_xyzw(quat)
        return cls._with_translation(rot, translation)

    @classmethod
    def _with_translation(cls, rot: SO3, translation: Array | None) -> SE3:
        if translation is None:
            xp = namespace(rot._data)
            translation = xp.zeros((*rot.shape, 3), dtype=rot.dtype,
                                   device=None if xp.__name__ == "numpy" else rot._data.device)
        else:
            xp = namespace(rot._data, translation)
            _, t = as_float_array(translation, "SE3 translation", xp=xp)
            check_last_dim(t, 3, "SE3 translation")
            check_finite(xp, t, "SE3 translation")
            translation = t
        return cls.from_rotation_translation(rot, translation)

    @classmethod
    def from_planar(cls, se2: SE2) -> SE3:
        """Lift a planar pose to 3D: translation (x, y, 0), rotation ``Rz(theta)``.

        Inverse of :meth:`to_planar` for poses on the ground plane z = 0.
        """
        if not isinstance(se2, SE2):
            raise TypeError(f"SE3.from_planar expects an SE2, got {type(se2).__name__}")
        xp = namespace(se2._data)
        c, s, x, y = se2._comps()
        half = xp.atan2(s, c) * 0.5
        z = xp.zeros_like(x)
        return cls._from_comps(xp, [xp.cos(half), z, z, xp.sin(half), x, y, z])

    def to_planar(self) -> SE2:
        """Project onto the ground plane: SE2 (x, y, yaw) with yaw the ZYX yaw of the rotation.

        For a chassis pose ``T_world_base`` with z up this drops z, pitch and roll.
        """
        xp = namespace(self._data)
        w, x, y, z, tx, ty, _ = self._comps()
        yaw = xp.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        return SE2._from_comps(xp, [xp.cos(yaw), xp.sin(yaw), tx, ty])

    @property
    def quat_wxyz(self) -> Array:
        """Rotation quaternion ``(..., 4)`` in (w, x, y, z) order."""
        return self.rotation.quat_wxyz

    @property
    def quat_xyzw(self) -> Array:
        """Rotation quaternion ``(..., 4)`` in (x, y, z, w) order."""
        return self.rotation.quat_xyzw

    @property
    def wxyz_xyz(self) -> Array:
        """``(..., 7)`` = (qw, qx, qy, qz, tx, ty, tz)."""
        return self.parameters

    def adjoint(self) -> Array:
        """``(..., 6, 6)`` = ``[[R, hat(t) R], [0, R]]`` for tangents ordered (v, omega)."""
        xp = namespace(self._data)
        R = self.rotation.as_matrix()
        tR = SO3.hat(self.translation) @ R
        zero = xp.zeros_like(R)
        top = xp.concat([R, tR], axis=-1)
        bottom = xp.concat([zero, R], axis=-1)
        return xp.concat([top, bottom], axis=-2)
