"""Trajectory error metrics with evo's definitions: ATE (APE), RPE and drift per metre.

All functions take a reference (ground truth) and an estimated :class:`~logogeo.trajectory.Trajectory`,
both SE3 or both SE2 (planar chassis trajectories: 2-D alignment, yaw error). By default they
first associate the two by timestamp (:func:`logogeo.trajectory.associate`, evo's
``associate_trajectories``); pass ``associate=False`` for trajectories that are already
associated (equal lengths, pose ``i`` <-> pose ``i``).

Definitions (Sturm et al., "A Benchmark for the Evaluation of RGB-D SLAM Systems", IROS 2012, as
implemented by evo 1.38):

* **ATE** (evo ``APE``, translation part): after aligning ``est`` to ``ref``,
  ``e_i = || t(P_i) - t(Q_i) ||``; rotation part: the angle of ``R(P_i)^T R(Q_i)``.
* **RPE**: ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` for index pairs ``(i, j)`` at distance
  ``delta`` (in frames or in metres of travelled path); ``e = || t(E_ij) ||`` (``"trans"``) or
  the rotation angle of ``E_ij`` in degrees (``"rot_deg"``). Pairs are taken from the
  estimate's path by default, as evo (``pairs_from="ref"`` = evo's ``--pairs_from_reference``).
* **drift** (KITTI-style): for every start pose ``i`` (every ``step``-th), the first ``j`` with
  at least ``segment_m`` metres of *reference* path between ``i`` and ``j``; translational
  drift ``100 * ||t(E_ij)|| / L_ij`` percent and rotational drift ``angle(E_ij) / L_ij`` degrees
  per metre, ``L_ij`` being the reference path length of the segment; averaged over segments.

Statistics are evo's: rmse, mean, median, population std (``ddof = 0``), min, max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from logogeo import alignment as _alignment
from logogeo import trajectory as _traj
from logogeo.lie.matrix import rigid_inverse, rotation_angle
from logogeo.trajectory import Trajectory

__all__ = ["ErrorStats", "Drift", "ate", "rpe", "drift", "relative_pairs"]

Component = Literal["trans", "rot_deg"]
DeltaUnit = Literal["frames", "m"]


@dataclass(frozen=True, eq=False)
class ErrorStats:
    """Summary of a per-pose (or per-pair) error array, with evo's statistics.

    ``errors`` is the read-only ``(n,)`` array (metres or degrees, see the producing function);
    ``std`` is the population standard deviation (``ddof = 0``) as in evo.
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    errors: np.ndarray = field(repr=False)
    n: int
    unit: str = "m"

    @classmethod
    def from_errors(cls, errors: Any, unit: str = "m") -> ErrorStats:
        """Statistics of a non-empty 1-D array of errors."""
        e = np.array(errors, dtype=np.float64, copy=True).reshape(-1)
        if e.size == 0:
            raise ValueError("ErrorStats: no errors to summarise (empty array)")
        e.flags.writeable = False
        return cls(
            rmse=math.sqrt(float(np.mean(e * e))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            errors=e,
            n=int(e.size),
            unit=unit,
        )

    def as_dict(self) -> dict[str, float]:
        """The scalar statistics as a dict (for reports / JSON)."""
        return {
            "rmse": self.rmse,
            "mean": self.mean,
            "median": self.median,
            "std": self.std,
            "min": self.min,
            "max": self.max,
            "n": float(self.n),
        }


@dataclass(frozen=True, eq=False)
class Drift:
    """KITTI-style drift over segments of ``segment_m`` metres of reference path.

    ``trans_pct``: mean translational error in percent of the segment length;
    ``rot_deg_per_m``: mean rotational error in degrees per metre; ``trans`` / ``rot``: the
    per-segment statistics (``%`` and ``deg/m``); ``n``: number of segments.
    """

    trans_pct: float
    rot_deg_per_m: float
    segment_m: float
    n: int
    trans: ErrorStats = field(repr=False)
    rot: ErrorStats = field(repr=False)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def _prepare(
    ref: Trajectory,
    est: Trajectory,
    associate: bool,
    max_diff: float,
    offset: float,
    align: str,
    n_align: int | None = None,
) -> tuple[Trajectory, Trajectory]:
    _alignment._check_kinds(ref, est)
    if associate:
        ref, est = _traj.associate(ref, est, max_diff=max_diff, offset=offset)
    elif len(ref) != len(est):
        raise ValueError(
            f"associate=False needs equal lengths, got {len(ref)} (ref) and {len(est)} (est)"
        )
    if align != "none":
        est = _alignment.align(ref, est, method=align, n=n_align).trajectory  # type: ignore[arg-type]
    return ref, est


def _relative_errors(
    Qm: np.ndarray, Pm: np.ndarray, pairs: np.ndarray
) -> np.ndarray:
    """``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` for pairs ``(M, 2)`` -> ``(M, d+1, d+1)``."""
    i, j = pairs[:, 0], pairs[:, 1]
    Q_rel = rigid_inverse(Qm[i]) @ Qm[j]
    P_rel = rigid_inverse(Pm[i]) @ Pm[j]
    return rigid_inverse(Q_rel) @ P_rel


def _component(E: np.ndarray, component: str) -> tuple[np.ndarray, str]:
    d = E.shape[-1] - 1
    if component == "trans":
        return np.linalg.norm(E[:, :d, d], axis=1), "m"
    if component == "rot_deg":
        return np.degrees(rotation_angle(E[:, :d, :d])), "deg"
    raise ValueError(f"unknown component {component!r} (use 'trans' or 'rot_deg')")


def _first_at_least(
    f: Any, lo: np.ndarray, hi: int, c: np.ndarray
) -> np.ndarray:
    """Vectorised bisection: for each k the first ``j`` in ``[lo_k, hi)`` with ``f(k, j) >= c_k``
    (``hi`` when none); ``f`` must be non-decreasing in ``j``."""
    lo = lo.copy()
    hi_a = np.full_like(lo, hi)
    rows = np.arange(lo.size)
    active = lo < hi_a
    while np.any(active):
        mid = (lo + hi_a) // 2
        midc = np.minimum(mid, hi - 1)
        ok = f(rows, midc) >= c
        hi_a = np.where(active & ok, mid, hi_a)
        lo = np.where(active & ~ok, mid + 1, lo)
        active = lo < hi_a
    return lo


def _pairs_by_path_all(cum: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For every ``i`` the ``j > i`` whose path distance ``cum[j] - cum[i]`` is nearest to
    ``delta`` (first such ``j`` on ties), kept when within ``tol`` (evo's all-pairs rule)."""
    n = cum.size
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    starts = np.arange(n - 1)

    def f(rows: np.ndarray, j: np.ndarray) -> np.ndarray:
        return (cum[j] - cum[starts[rows]]) - delta

    zero = np.zeros(starts.size)
    jstar = _first_at_least(f, starts + 1, n, zero)  # first j with f >= 0, n if none
    rows = np.arange(starts.size)
    has_pos = jstar < n
    has_neg = jstar > starts + 1
    f_pos = np.where(has_pos, f(rows, np.minimum(jstar, n - 1)), np.inf)
    f_neg = np.where(has_neg, f(rows, np.maximum(jstar - 1, 0)), -np.inf)
    use_neg = has_neg & (np.abs(f_neg) <= np.abs(f_pos))
    # first index attaining the value f_neg (f is non-decreasing, so the first j with f >= f_neg)
    j_neg = _first_at_least(f, starts + 1, n, np.where(use_neg, f_neg, 0.0))
    best = np.where(use_neg, j_neg, jstar)
    best_err = np.where(use_neg, np.abs(f_neg), np.abs(f_pos))
    keep = best_err <= tol
    return np.stack([starts[keep], best[keep]], axis=1).astype(np.intp)


def relative_pairs(
    traj: Trajectory,
    delta: float = 1,
    unit: DeltaUnit = "frames",
    *,
    all_pairs: bool = False,
    rel_delta_tol: float = 0.1,
) -> np.ndarray:
    """Index pairs ``(M, 2)`` for the RPE, evo's ``id_pairs_from_delta`` rules.

    * ``unit="frames"``: consecutive pairs ``(0, d), (d, 2d), ...`` or, with ``all_pairs``,
      ``(i, i + d)`` for every ``i``.
    * ``unit="m"``: consecutive pairs: walk the path, close a pair as soon as the path travelled
      since its start reaches ``delta``; with ``all_pairs``: for every ``i`` the ``j > i`` whose
      path distance is nearest to ``delta``, kept if within ``delta * rel_delta_tol``.
    """
    n = len(traj)
    if unit == "frames":
        if float(delta) != int(delta) or int(delta) < 1:
            raise ValueError(f"delta must be a positive integer for unit='frames', got {delta}")
        k = int(delta)
        if all_pairs:
            i = np.arange(max(n - k, 0))
            return np.stack([i, i + k], axis=1).astype(np.intp)
        ids = np.arange(0, n, k)
        return np.stack([ids[:-1], ids[1:]], axis=1).astype(np.intp)
    if unit == "m":
        delta = float(delta)
        if not (delta > 0.0 and math.isfinite(delta)):
            raise ValueError(f"delta must be a finite positive distance for unit='m', got {delta}")
        if all_pairs:
            return _pairs_by_path_all(
                traj.cumulative_distances(), delta, delta * float(rel_delta_tol)
            )
        p = traj.positions
        steps = p[1:] - p[:-1]
        ids = [0] if n else []
        travelled = 0.0
        for k in range(1, n):
            s = steps[k - 1]
            travelled += math.sqrt(float(s @ s))
            if travelled >= delta:
                ids.append(k)
                travelled = 0.0
        a = np.asarray(ids, dtype=np.intp)
        return np.stack([a[:-1], a[1:]], axis=1).astype(np.intp)
    raise ValueError(f"unknown delta unit {unit!r} (use 'frames' or 'm')")


# --------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------


def ate(
    ref: Trajectory,
    est: Trajectory,
    align: Literal["se3", "sim3", "origin", "none"] = "se3",
    *,
    associate: bool = True,
    max_diff: float = 0.02,
    offset: float = 0.0,
    component: Component = "trans",
    n_align: int | None = None,
) -> ErrorStats:
    """Absolute trajectory error (evo ``APE``) after association and alignment.

    Args:
        ref, est: reference and estimate (both SE3 or both SE2).
        align: ``"se3"`` (rigid Umeyama, default; evo ``-a``), ``"sim3"`` (with scale, evo
            ``-as``), ``"origin"`` (first poses coincide) or ``"none"``.
        associate: match timestamps first (``max_diff`` seconds, ``offset`` added to ``est``);
            ``False`` for already associated trajectories.
        component: ``"trans"`` (metres, ``|t(P_i) - t(Q_i)|``) or ``"rot_deg"`` (degrees,
            angle of ``R(P_i)^T R(Q_i)``; yaw difference for SE2).
        n_align: estimate the alignment from the first ``n_align`` pairs only.

    Returns:
        :class:`ErrorStats` over the associated poses.
    """
    Q, P = _prepare(ref, est, associate, max_diff, offset, align, n_align)
    d = Q.dim
    if component == "trans":
        e = np.linalg.norm(P.positions - Q.positions, axis=1)
        return ErrorStats.from_errors(e, "m")
    if component == "rot_deg":
        Rp = P.matrices[:, :d, :d]
        Rq = Q.matrices[:, :d, :d]
        e = np.degrees(rotation_angle(np.swapaxes(Rp, -1, -2) @ Rq))
        return ErrorStats.from_errors(e, "deg")
    raise ValueError(f"unknown component {component!r} (use 'trans' or 'rot_deg')")


def rpe(
    ref: Trajectory,
    est: Trajectory,
    delta: float = 1,
    unit: DeltaUnit = "frames",
    *,
    all_pairs: bool = False,
    component: Component = "trans",
    rel_delta_tol: float = 0.1,
    pairs_from: Literal["est", "ref"] = "est",
    align: Literal["se3", "sim3", "origin", "none"] = "none",
    associate: bool = True,
    max_diff: float = 0.02,
    offset: float = 0.0,
) -> ErrorStats:
    """Relative pose error (evo ``RPE``) over pose pairs ``delta`` frames or metres apart.

    ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``; ``component="trans"`` gives ``|t(E_ij)|`` in
    metres, ``"rot_deg"`` the rotation angle of ``E_ij`` in degrees (yaw for SE2). Pairs follow
    :func:`relative_pairs` on the estimate (``pairs_from="ref"``: on the reference). A rigid
    alignment does not change the RPE; ``align="sim3"`` rescales the estimate first.

    Raises ``ValueError`` when no pair is found (trajectory shorter than ``delta``).
    """
    Q, P = _prepare(ref, est, associate, max_diff, offset, align)
    if pairs_from not in ("est", "ref"):
        raise ValueError(f"pairs_from must be 'est' or 'ref', got {pairs_from!r}")
    pairs = relative_pairs(
        P if pairs_from == "est" else Q,
        delta,
        unit,
        all_pairs=all_pairs,
        rel_delta_tol=rel_delta_tol,
    )
    if pairs.shape[0] == 0:
        raise ValueError(
            f"rpe: delta = {delta} ({unit}) produced no pose pairs among {len(P)} poses; "
            "use a smaller delta (or a larger rel_delta_tol with all_pairs)"
        )
    E = _relative_errors(Q.matrices, P.matrices, pairs)
    e, u = _component(E, component)
    return ErrorStats.from_errors(e, u)


def drift(
    ref: Trajectory,
    est: Trajectory,
    segment_m: float = 1.0,
    *,
    step: int = 1,
    align: Literal["se3", "sim3", "origin", "none"] = "none",
    associate: bool = True,
    max_diff: float = 0.02,
    offset: float = 0.0,
) -> Drift:
    """Drift per metre travelled (KITTI odometry style) over ``segment_m`` of reference path.

    For every ``step``-th pose ``i``, ``j`` is the first pose with at least ``segment_m``
    metres of reference path travelled since ``i`` (segments running past the end are
    dropped). With ``E_ij`` the relative pose error and ``L_ij`` the reference path length of
    the segment: ``trans_pct = mean(100 |t(E_ij)| / L_ij)`` and
    ``rot_deg_per_m = mean(angle_deg(E_ij) / L_ij)``.

    Segments are measured on the associated reference poses (with ``associate=True`` the
    reference is first reduced to the poses matched with the estimate). A rigid alignment does
    not change the drift; ``align="sim3"`` rescales the estimate first.

    Raises ``ValueError`` when the reference path is shorter than ``segment_m``.
    """
    segment_m = float(segment_m)
    if not (segment_m > 0.0 and math.isfinite(segment_m)):
        raise ValueError(f"segment_m must be a finite positive length, got {segment_m}")
    if int(step) < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    Q, P = _prepare(ref, est, associate, max_diff, offset, align)
    cum = Q.cumulative_distances()
    starts = np.arange(0, len(Q), int(step))
    ends = np.searchsorted(cum, cum[starts] + segment_m, side="left")
    ok = ends < len(Q)
    if not np.any(ok):
        raise ValueError(
            f"drift: the reference path ({Q.path_length():.3f} m) is shorter than one segment "
            f"of {segment_m} m"
        )
    pairs = np.stack([starts[ok], ends[ok]], axis=1).astype(np.intp)
    lengths = cum[pairs[:, 1]] - cum[pairs[:, 0]]
    E = _relative_errors(Q.matrices, P.matrices, pairs)
    t_err, _ = _component(E, "trans")
    r_err, _ = _component(E, "rot_deg")
    trans = ErrorStats.from_errors(100.0 * t_err / lengths, "%")
    rot = ErrorStats.from_errors(r_err / lengths, "deg/m")
    return Drift(
        trans_pct=trans.mean,
        rot_deg_per_m=rot.mean,
        segment_m=segment_m,
        n=int(pairs.shape[0]),
        trans=trans,
        rot=rot,
    )
