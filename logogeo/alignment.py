"""Umeyama alignment of trajectories, with evo's semantics.

:func:`umeyama` is Umeyama's closed form (IEEE PAMI 1991) for ``dst ~ s R src + t`` between point
sets; :func:`align` moves an estimated :class:`~logogeo.trajectory.Trajectory` onto a reference
(``se3``, ``sim3``, ``origin``, ``none``, as evo's ``--align`` / ``--correct_scale`` /
``--align_origin``). The one home of both: :mod:`logogeo.metrics` builds ATE and RPE on it. The
names are also exported by :mod:`logogeo.trajectory`, where they were first defined.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

import numpy as np

from logogeo._trajectory import Trajectory, compose_left

__all__ = ["Aligned", "AlignmentError", "AlignMethod", "umeyama", "align", "compose_left"]

AlignMethod = Literal["se3", "sim3", "origin", "none"]


class AlignmentError(ValueError):
    """Raised when Umeyama alignment is impossible (too few points, collinear points...)."""


def umeyama(src: Any, dst: Any, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Umeyama's least-squares similarity ``dst_i ~ s R src_i + t`` between point sets
    (Umeyama 1991, eqs. 34-43).

    Args:
        src, dst: ``(N, 3)`` (or ``(N, 2)`` for planar alignment) corresponding points.
        with_scale: estimate the scale ``s`` (Sim3 / Sim2); otherwise ``s = 1``.

    Returns:
        ``(R, t, s)``: rotation ``(d, d)`` with ``det R = +1``, translation ``(d,)``, scale.

    Raises:
        AlignmentError: (a ``ValueError``) in 3-D for fewer than 3 points or collinear points
            (cross-covariance of rank < 2), in 2-D for fewer than 2 points or coincident points.
            No silent fallback: the rotation would be arbitrary.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape != dst.shape or src.shape[1] not in (2, 3):
        raise ValueError(
            f"umeyama: src and dst must both be (N, 3) or (N, 2) arrays, got {src.shape} and "
            f"{dst.shape}"
        )
    n, d = src.shape
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise ValueError("umeyama: src and dst must be finite")
    need = 3 if d == 3 else 2
    if n < need:
        raise AlignmentError(f"umeyama: {d}-D alignment needs at least {need} point pairs, got {n}")
    mu_src = src.mean(axis=0)
    mu_dst = dst.mean(axis=0)
    src_c = src - mu_src
    dst_c = dst - mu_dst
    var_src = float(np.sum(src_c * src_c)) / n
    cov = dst_c.T @ src_c / n  # (d, d), sum_i (dst_i - mu)(src_i - mu)^T / n
    U, D, Vt = np.linalg.svd(cov)
    # The rotation is determined when the covariance has rank >= d - 1 (for d = 3: the points
    # must not be collinear). Relative threshold, independent of the data's units.
    tol = 1e-12 * max(float(D[0]), np.finfo(np.float64).tiny)
    if D[0] <= np.finfo(np.float64).tiny or (d == 3 and D[1] <= tol):
        raise AlignmentError(
            "umeyama: degenerate point configuration (rank of the cross-covariance "
            f"{int(np.sum(D > tol))} < {d - 1}: all points coincide"
            + (" or are collinear)" if d == 3 else ")")
        )
    S = np.ones(d)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0.0:
        S[-1] = -1.0  # reflection -> proper rotation
    R = (U * S) @ Vt
    if with_scale:
        if var_src <= 0.0:
            raise AlignmentError("umeyama: source points have zero variance, scale undefined")
        s = float(np.sum(D * S)) / var_src
    else:
        s = 1.0
    t = mu_dst - s * (R @ mu_src)
    return R, t, s


class Aligned(NamedTuple):
    """Result of :func:`align`: the moved estimate and the similarity that moved it.

    ``trajectory`` has positions ``scale * R p + t`` and rotations ``R R_i`` where
    ``transform = (R, t)`` is an ``SE3`` (``SE2`` for planar trajectories).
    """

    trajectory: Trajectory
    transform: Any  # SE3 | SE2
    scale: float


def align(
    ref: Trajectory,
    est: Trajectory,
    method: AlignMethod = "se3",
    n: int | None = None,
) -> Aligned:
    """Align ``est`` onto ``ref`` (already associated: equal lengths, pose ``i`` <-> pose ``i``).

    Methods (as evo's ``--align`` / ``--correct_scale`` / ``--align_origin``):

    * ``"se3"``: rigid Umeyama on the positions (evo ``-a``);
    * ``"sim3"``: Umeyama with scale (evo ``-as``);
    * ``"origin"``: ``ref[0] @ est[0]^-1`` so that the first poses coincide;
    * ``"none"``: identity.

    ``n``: use only the first ``n`` pose pairs to estimate the alignment (evo ``--n_to_align``).
    Planar (SE2) trajectories are aligned in the plane (2-D Umeyama, SE2 transform).
    """
    from logogeo.lie import SE2, SE3
    from logogeo.lie.matrix import rigid_inverse

    _check_pair(ref, est)
    d = est.dim
    group = SE2 if d == 2 else SE3
    if method == "none":
        return Aligned(est, group.identity(), 1.0)
    if method == "origin":
        if len(est) == 0:
            raise AlignmentError("align: cannot align the origin of an empty trajectory")
        Tm = ref.matrices[0] @ rigid_inverse(est.matrices[0])
        T = group.from_matrix(Tm, project=True)
        return Aligned(est.transform(T), T, 1.0)
    if method not in ("se3", "sim3"):
        raise ValueError(f"align: unknown method {method!r} (use 'se3', 'sim3', 'origin', 'none')")
    k = len(est) if n is None or n < 0 else min(int(n), len(est))
    R, t, s = umeyama(est.positions[:k], ref.positions[:k], with_scale=(method == "sim3"))
    Tm = np.eye(d + 1)
    Tm[:d, :d] = R
    Tm[:d, d] = t
    T = group.from_matrix(Tm, project=True)
    # products of rotations are re-projected onto the group (a change of ~1e-16)
    moved = Trajectory.from_matrices(est.timestamps, compose_left(Tm, est.matrices, scale=s), project=True)
    return Aligned(moved, T, float(s))


def _check_kinds(ref: Trajectory, est: Trajectory) -> None:
    """TypeError unless ``ref`` and ``est`` are both SE3 or both SE2 :class:`~logogeo.trajectory.Trajectory`."""
    for name, tr in (("ref", ref), ("est", est)):
        if not isinstance(tr, Trajectory):
            raise TypeError(f"{name} must be a logogeo Trajectory, got {type(tr).__name__}")
    if ref.is_planar != est.is_planar:
        raise TypeError(
            "ref and est must both be SE3 or both SE2 trajectories "
            f"(got {'SE2' if ref.is_planar else 'SE3'} and {'SE2' if est.is_planar else 'SE3'}); "
            "use Trajectory.to_planar() or to_se3()"
        )


def _check_pair(ref: Trajectory, est: Trajectory) -> None:
    _check_kinds(ref, est)
    if len(ref) != len(est):
        raise ValueError(
            f"ref and est must be associated (equal lengths), got {len(ref)} and {len(est)}; "
            "call associate(ref, est) first"
        )
