"""Raw batched helpers on homogeneous pose matrices and planar (x, y, theta) arrays.

The one home for the pose formulas that the layers above the core need on plain arrays, where
wrapping each value in :class:`~logogeo.lie.SE3` / :class:`~logogeo.lie.SE2` would cost more than
the formula (per-frame tracking loops, training batches of thousands of 4x4 matrices). Every
function works on numpy arrays and torch tensors (same namespace in, same namespace out), over any
leading batch shape, and agrees with the group types to rounding (``tests/test_lie_matrix.py``
checks each one against them).

Conventions: a pose matrix is ``(..., d+1, d+1)`` with d = 2 or 3; a planar pose is
``(..., 3)`` = (x, y, theta), theta in ``(-pi, pi]``; the planar part of a 3-D pose is its
ground-plane position and its yaw ``atan2(R[1, 0], R[0, 0])`` (chassis frame: x forward, y left,
z up).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from logogeo._array import Array, namespace

__all__ = [
    "wrap_angle",
    "rigid_inverse",
    "transform_points",
    "inverse_transform_points",
    "transform_points_xy",
    "act_points",
    "axis_rotation",
    "yaw_quat_wxyz",
    "rotation_angle",
    "orthonormalize",
    "planar_matrix",
    "planar_of",
    "flatten",
    "xytheta_compose",
    "xytheta_between",
    "xytheta_inverse",
    "xytheta_act",
    "xytheta_act_inverse",
    "xytheta_integrate",
]


def wrap_angle(a: Any) -> Any:
    """Angles wrapped into ``(-pi, pi]`` (a Python float stays a float)."""
    if isinstance(a, (float, int)):
        return math.atan2(math.sin(a), math.cos(a))
    xp = namespace(a)
    return xp.atan2(xp.sin(a), xp.cos(a))


def rigid_inverse(M: Array) -> Array:
    """Inverse of rigid transforms ``(..., d+1, d+1)``: ``[R^T, -R^T t; 0, 1]``."""
    xp = namespace(M)
    d = M.shape[-1] - 1
    Rt = _transpose(M[..., :d, :d])
    out = xp.zeros_like(M)
    out[..., :d, :d] = Rt
    out[..., :d, d] = -(Rt @ M[..., :d, d:])[..., 0]
    out[..., d, d] = 1.0
    return out


def transform_points(T: Array, points: Array) -> Array:
    """Points ``(..., N, d)`` moved by the rigid transform ``T`` ``(d+1, d+1)``: ``p R^T + t``.

    The raw-array form of ``SE3 @ points`` (``T_a_b`` maps b-coordinates into a) for per-frame loops
    over many points; the arithmetic is exactly ``points @ T[:d, :d].T + T[:d, d]``.
    """
    d = T.shape[-1] - 1
    return points @ _transpose(T[..., :d, :d]) + T[..., :d, d]


def inverse_transform_points(T: Array, points: Array) -> Array:
    """Points ``(..., N, d)`` moved by the inverse of the rigid transform ``T`` ``(d+1, d+1)``:
    ``(p - t) R`` (row vectors), i.e. ``R^T (p - t)``.

    The raw-array form of ``SE3.inverse() @ points`` without forming the inverse: points given in
    a's coordinates, expressed in b's for ``T = T_a_b``; the arithmetic is exactly
    ``(points - T[:d, d]) @ T[:d, :d]``.
    """
    d = T.shape[-1] - 1
    return (points - T[..., :d, d]) @ T[..., :d, :d]


def transform_points_xy(T: Array, points: Array) -> Array:
    """The ground-plane coordinates ``(..., N, 2)`` of points moved by a 3-D pose ``T`` ``(4, 4)``.

    ``points`` are ``(..., N, 3)``, or ``(..., N, 2)`` on the ground plane (z = 0); the result is the
    x and y of ``T @ p`` (for a yaw-only chassis pose and 2-D points, the SE(2) action of its planar
    part). The arithmetic is exactly ``points @ T[:2, :k].T + T[:2, 3]`` with ``k`` the points' width.
    """
    d, k = T.shape[-1] - 1, points.shape[-1]
    return points @ _transpose(T[..., :2, :k]) + T[..., :2, d]


def act_points(T: Array, points: Array) -> Array:
    """Points ``(..., d)`` each moved by its own rigid transform ``T`` ``(..., d+1, d+1)``, the batch
    shapes broadcast against each other: ``R p + t`` (column vectors).

    The raw-array form of ``SE3.act`` with broadcasting (a pose per frame acting on that frame's
    pixel grid: ``T`` ``(B, 1, 1, 4, 4)`` against points ``(B, H, W, 3)``), where
    :func:`transform_points` moves many points by one transform; the arithmetic is exactly
    ``(T[..., :d, :d] @ points[..., None])[..., 0] + T[..., :d, d]``.
    """
    d = T.shape[-1] - 1
    return (T[..., :d, :d] @ points[..., None])[..., 0] + T[..., :d, d]


def _transpose(R: Array) -> Array:
    return np.swapaxes(R, -1, -2) if isinstance(R, np.ndarray) else R.transpose(-1, -2)


def _is_scalar(*xs: Any) -> bool:
    """Python or numpy scalars (not arrays): the helpers take the :mod:`math` path for them."""
    return all(isinstance(x, (float, int, np.floating, np.integer)) for x in xs)


def _matrix(xp: Any, rows: list[list[Array]]) -> Array:
    """``(..., r, c)`` from a row-major nested list of same-shape component arrays."""
    if xp is np:
        return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)
    import torch

    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


def axis_rotation(angle: Any, axis: str) -> Array:
    """Rotation matrices ``(..., 3, 3)`` by ``angle`` radians about the ``axis`` ``"x"``, ``"y"`` or
    ``"z"`` (right-handed), from cos and sin of the angle.

    The raw-matrix form of ``SO3.from_x_radians`` (and ``_y_``, ``_z_``), for per-frame loops: a
    Python float gives a float64 ``(3, 3)`` numpy array built with :mod:`math`; arrays (numpy or
    torch) give a batch of the angle's shape. E.g. ``axis_rotation(a, "x")`` is
    ``[[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]``.
    """
    if axis not in ("x", "y", "z"):
        raise ValueError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    if _is_scalar(angle):
        xp, c, s = np, np.float64(math.cos(angle)), np.float64(math.sin(angle))
    else:
        xp = namespace(angle)
        c, s = xp.cos(angle), xp.sin(angle)
    o, z = xp.ones_like(c), xp.zeros_like(c)
    if axis == "x":
        rows = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "y":
        rows = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        rows = [[c, -s, z], [s, c, z], [z, z, o]]
    return _matrix(xp, rows)


def yaw_quat_wxyz(theta: Any) -> Array:
    """The unit quaternions ``(..., 4)`` (w, x, y, z) of rotations by ``theta`` about z (a chassis
    yaw): ``(cos(theta/2), 0, 0, sin(theta/2))``.

    The raw form of ``SO3.from_z_radians(theta).quat_wxyz`` for per-step loops (writing a body's
    pose into a simulator): a Python float gives a float64 ``(4,)`` numpy array built with
    :mod:`math`; arrays (numpy or torch) give a batch of the angle's shape.
    """
    if _is_scalar(theta):
        return np.array([math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)])
    xp = namespace(theta)
    c, s = xp.cos(theta / 2), xp.sin(theta / 2)
    z = xp.zeros_like(c)
    return _stack(xp, [c, z, z, s])


def rotation_angle(R: Array) -> Array:
    """Rotation angle in ``[0, pi]`` of rotation blocks: ``(..., 2, 2)`` (SO(2)), ``(..., 3, 3)``
    (SO(3)) or the top-left 3x3 of ``(..., 4, 4)`` poses.

    ``atan2(|sin|, cos)`` from the skew part and the trace: accurate near 0 and near pi, where
    ``arccos((trace - 1) / 2)`` loses half the digits.
    """
    xp = namespace(R)
    if R.shape[-1] == 2:
        return xp.abs(xp.atan2(R[..., 1, 0] - R[..., 0, 1], R[..., 0, 0] + R[..., 1, 1]))
    wx = R[..., 2, 1] - R[..., 1, 2]
    wy = R[..., 0, 2] - R[..., 2, 0]
    wz = R[..., 1, 0] - R[..., 0, 1]
    sin = 0.5 * xp.sqrt(wx * wx + wy * wy + wz * wz)
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return xp.atan2(sin, cos)


def orthonormalize(T: Array) -> Array:
    """The nearest proper rotation (SVD) in the rotation block of ``(..., 4, 4)`` transforms (the
    bottom row reset to (0, 0, 0, 1)) or of ``(..., 3, 3)`` rotations; float64 for numpy input."""
    xp = namespace(T)
    if xp is np:
        T = np.asarray(T, dtype=np.float64)
    U, _, Vt = xp.linalg.svd(T[..., :3, :3])
    flip = xp.linalg.det(U @ Vt) < 0
    U = U * 1.0 if xp is np else U.clone()
    U[..., :, 2] = xp.where(flip[..., None], -U[..., :, 2], U[..., :, 2])
    R = U @ Vt
    if T.shape[-1] == 3:
        return R
    out = T.copy() if xp is np else T.clone()
    out[..., :3, :3] = R
    out[..., 3, :3] = 0.0
    out[..., 3, 3] = 1.0
    return out


def planar_matrix(x: Any, y: Any = None, theta: Any = None, dim: int = 4) -> Array:
    """Pose matrices of planar poses on the ground plane: ``(..., 4, 4)`` (``dim=4``, the SE(3)
    pose of a chassis at (x, y) with yaw theta) or ``(..., 3, 3)`` (``dim=3``, SE(2)).

    Takes x, y, theta (broadcast) or one ``(..., 3)`` array.
    """
    if y is None and theta is None:
        xyt = x if not isinstance(x, (list, tuple)) else np.asarray(x, dtype=np.float64)
        x, y, theta = xyt[..., 0], xyt[..., 1], xyt[..., 2]
    elif y is None or theta is None:
        raise TypeError("planar_matrix takes x, y, theta or one (..., 3) array")
    if all(isinstance(v, (float, int, np.floating, np.integer)) for v in (x, y, theta)):
        x, y, theta = (np.float64(v) for v in (x, y, theta))
    xp = namespace(x, y, theta)
    if xp is np:
        x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, theta)))
        out = np.zeros((*x.shape, dim, dim))
    else:
        import torch

        x, y, theta = torch.broadcast_tensors(*(torch.as_tensor(v) for v in (x, y, theta)))
        out = torch.zeros((*x.shape, dim, dim), dtype=theta.dtype, device=theta.device)
    c, s = xp.cos(theta), xp.sin(theta)
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 0, dim - 1] = x
    out[..., 1, dim - 1] = y
    for i in range(2, dim):
        out[..., i, i] = 1.0
    return out


def planar_of(T: Array) -> Array:
    """The planar part ``(..., 3)`` = (x, y, yaw) of ``(..., 4, 4)`` or ``(..., 3, 3)`` poses.

    The yaw is ``atan2(R[1, 0], R[0, 0])``: the heading of the x axis projected on the ground plane
    (for an SE(3) pose with roll and pitch this is the yaw of a yaw-pitch-roll decomposition).
    """
    xp = namespace(T)
    d = T.shape[-1] - 1
    comps = [T[..., 0, d], T[..., 1, d], xp.atan2(T[..., 1, 0], T[..., 0, 0])]
    return np.stack(comps, axis=-1) if xp is np else xp.stack(comps, axis=-1)


def flatten(T: Array) -> Array:
    """Poses ``(..., 4, 4)`` projected onto the ground plane: keep (x, y, yaw), drop z, roll, pitch."""
    return planar_matrix(planar_of(T), dim=T.shape[-1])


def _split(p: Array) -> tuple[Array, Array, Array]:
    return p[..., 0], p[..., 1], p[..., 2]


def _stack(xp: Any, comps: list[Array]) -> Array:
    if xp is np:
        return np.stack(np.broadcast_arrays(*comps), axis=-1)
    import torch

    return torch.stack(torch.broadcast_tensors(*comps), dim=-1)


def xytheta_compose(a: Array, b: Array) -> Array:
    """``a ⊕ b`` of planar poses ``(..., 3)``: b expressed in a's frame, moved into a's parent."""
    xp = namespace(a, b)
    ax, ay, at = _split(a)
    bx, by, bt = _split(b)
    c, s = xp.cos(at), xp.sin(at)
    return _stack(xp, [ax + c * bx - s * by, ay + s * bx + c * by, wrap_angle(at + bt)])


def xytheta_inverse(a: Array) -> Array:
    """Inverse of planar poses ``(..., 3)``."""
    xp = namespace(a)
    x, y, t = _split(a)
    c, s = xp.cos(t), xp.sin(t)
    return _stack(xp, [-(c * x + s * y), s * x - c * y, -t])


def xytheta_between(a: Array, b: Array) -> Array:
    """``a^-1 ⊕ b``: pose b in the frame of pose a (planar, ``(..., 3)``)."""
    xp = namespace(a, b)
    ax, ay, at = _split(a)
    bx, by, bt = _split(b)
    c, s = xp.cos(at), xp.sin(at)
    dx, dy = bx - ax, by - ay
    return _stack(xp, [c * dx + s * dy, -s * dx + c * dy, wrap_angle(bt - at)])


def xytheta_act(pose: Array, xy: Array) -> Array:
    """Points ``(..., 2)`` given in the frame of planar poses ``(..., 3)``, moved to the parent."""
    xp = namespace(pose, xy)
    px, py, pt = _split(pose)
    c, s = xp.cos(pt), xp.sin(pt)
    x, y = xy[..., 0], xy[..., 1]
    return _stack(xp, [px + c * x - s * y, py + s * x + c * y])


def xytheta_act_inverse(pose: Array, xy: Array) -> Array:
    """Points ``(..., 2)`` in the parent frame, expressed in the frame of planar poses ``(..., 3)``
    (e.g. "the goal in the current chassis frame")."""
    xp = namespace(pose, xy)
    px, py, pt = _split(pose)
    c, s = xp.cos(pt), xp.sin(pt)
    dx, dy = xy[..., 0] - px, xy[..., 1] - py
    return _stack(xp, [c * dx + s * dy, -s * dx + c * dy])


def xytheta_integrate(pose: Array, v: Any, w: Any, dt: Any) -> Array:
    """Planar poses ``(..., 3)`` after driving at forward speed ``v`` and turn rate ``w`` for ``dt``
    (the unicycle, integrated exactly): ``pose ⊕ exp(v dt, 0, w dt)``, the SE(2) exponential of the
    twist composed on the right.

    The arc ``x + r (sin θ' - sin θ)``, ``y - r (cos θ' - cos θ)`` with ``r = v / w`` and
    ``θ' = θ + w dt`` (wrapped); for ``|w| < 1e-9`` the straight line ``x + v dt cos θ``,
    ``y + v dt sin θ`` with the heading unchanged (not re-wrapped). A ``(3,)`` pose with Python
    scalars ``v, w, dt`` is computed with :mod:`math` and returned as a float64 ``(3,)`` array;
    arrays (numpy or torch) broadcast.
    """
    if _is_scalar(v, w, dt) and isinstance(pose, (np.ndarray, list, tuple)) and np.ndim(pose) == 1:
        x, y, th = (float(p) for p in pose)
        if abs(w) < 1e-9:
            return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
        th2 = th + w * dt
        r = v / w
        return np.array([x + r * (math.sin(th2) - math.sin(th)), y - r * (math.cos(th2) - math.cos(th)),
                         wrap_angle(th2)])
    xp = namespace(pose, v, w, dt)
    x, y, th = _split(pose)
    c, s = xp.cos(th), xp.sin(th)
    line = [x + v * dt * c, y + v * dt * s, th]
    if _is_scalar(w) and abs(w) < 1e-9:
        return _stack(xp, line)
    straight = abs(w) < 1e-9 if _is_scalar(w) else xp.abs(w) < 1e-9
    th2 = th + w * dt
    r = v / (w if _is_scalar(w) else xp.where(straight, 1.0, w))
    arc = [x + r * (xp.sin(th2) - s), y - r * (xp.cos(th2) - c), wrap_angle(th2)]
    if _is_scalar(w):
        return _stack(xp, arc)
    return _stack(xp, [xp.where(straight, a, b) for a, b in zip(line, arc)])
