"""Timestamped trajectories: the :class:`Trajectory` type and timestamp association.

A :class:`Trajectory` is a sequence of ``N`` timestamps (seconds) and ``N`` poses, either
:class:`~logogeo.lie.SE3` (``T_world_body`` of a camera or a chassis in space) or
:class:`~logogeo.lie.SE2` (a planar chassis trajectory on the ground plane ``z = 0``).
Poses follow the project's naming convention: pose ``i`` maps body coordinates into the world
frame, so its translation is the body's position in the world.

The definitions follow evo (https://github.com/MichaelGrupp/evo) so that figures agree with
``evo_ape`` / ``evo_rpe``; :mod:`logogeo.metrics` builds ATE, RPE and drift on top of them:

* :func:`associate` (here) reproduces ``evo.core.sync.associate_trajectories`` (nearest
  timestamp of the trajectory with fewer poses in the one with more poses, within ``max_diff``).
* :func:`~logogeo.alignment.umeyama` is Umeyama's closed form (IEEE PAMI 1991) for
  ``dst ~ s R src + t``, and :func:`~logogeo.alignment.align` moves the estimate onto the
  reference (``se3``, ``sim3``, ``origin``, ``none``): their home is :mod:`logogeo.alignment`.
* :func:`~logogeo.tum_file.read_tum` / :func:`~logogeo.tum_file.write_tum`: TUM trajectory
  files, in :mod:`logogeo.tum_file`.

All of these names are importable from this module too (``from logogeo.trajectory import align``);
:class:`Trajectory` itself is defined in :mod:`logogeo._trajectory`, below the alignment and the TUM
files that build on it.

Timestamps must be finite and **non-decreasing** (repeated stamps are allowed: real TUM ground
truth files contain them, e.g. ``fr2_desk_groundtruth.txt``); a decreasing stamp is an error.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from logogeo._trajectory import TimedPose, Trajectory
from logogeo.alignment import Aligned, AlignmentError, AlignMethod, align, umeyama
from logogeo.tum_file import TUMFormatError, read_tum, write_tum

__all__ = [
    "Trajectory",
    "TimedPose",
    "Aligned",
    "AlignmentError",
    "AlignMethod",
    "TUMFormatError",
    "read_tum",
    "write_tum",
    "associate",
    "associate_indices",
    "umeyama",
    "align",
]


# --------------------------------------------------------------------------------------------
# timestamp matching
# --------------------------------------------------------------------------------------------


def _nearest_matches(
    s1: np.ndarray, s2: np.ndarray, max_diff: float
) -> tuple[np.ndarray, np.ndarray]:
    """For each stamp of ``s1`` the nearest stamp of sorted ``s2`` within ``max_diff``.

    Ties go to the earlier stamp of ``s2``; stamps of ``s1`` without a partner are dropped.
    Returns the matched indices into ``s1`` (increasing) and ``s2`` (non-decreasing).
    """
    n2 = s2.size
    if s1.size == 0 or n2 == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty
    inside = (s1 >= s2[0] - max_diff) & (s1 <= s2[-1] + max_diff)
    upper = np.minimum(np.searchsorted(s2, s1, side="right"), n2 - 1)
    lower = np.maximum(upper - 1, 0)
    d_up = s2[upper] - s1
    d_low = np.where(upper > 0, s1 - s2[lower], np.inf)
    take_up = (d_up <= max_diff) & (d_up < d_low)
    take_low = ~take_up & (d_low <= max_diff) & (d_low <= d_up)
    ok = inside & (take_up | take_low)
    idx1 = np.flatnonzero(ok)
    idx2 = np.where(take_up, upper, lower)[ok]
    return idx1.astype(np.intp), idx2.astype(np.intp)


# --------------------------------------------------------------------------------------------
# association
# --------------------------------------------------------------------------------------------


def associate_indices(
    ref_stamps: Any, est_stamps: Any, max_diff: float = 0.02, offset: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_ref, i_est)`` of matched timestamps, as ``evo.core.sync.associate_trajectories``.

    ``offset`` is added to the estimate's stamps before matching. The trajectory with fewer
    stamps (the estimate on a tie) is matched pose by pose: each of its stamps takes the
    nearest stamp of the other within ``max_diff`` (ties to the earlier one) or is dropped.
    So every pose of the sparser trajectory appears at most once; a pose of the denser one can
    in principle be taken twice (only when the sparser one is locally denser), exactly as evo.
    Both index arrays are non-decreasing. Stamps must be sorted (non-decreasing).
    """
    ref = np.asarray(ref_stamps, dtype=np.float64)
    est = np.asarray(est_stamps, dtype=np.float64)
    if ref.ndim != 1 or est.ndim != 1:
        raise ValueError("associate: timestamps must be 1-D")
    for name, s in (("reference", ref), ("estimate", est)):
        if s.size > 1 and np.any(np.diff(s) < 0):
            raise ValueError(f"associate: {name} timestamps must be non-decreasing")
    max_diff = float(max_diff)
    offset = float(offset)
    if not (max_diff >= 0.0 and math.isfinite(max_diff)) or not math.isfinite(offset):
        raise ValueError(f"associate: need finite max_diff >= 0 and offset, got {max_diff}, {offset}")
    if est.size > ref.size:
        i_ref, i_est = _nearest_matches(ref, est + offset, max_diff)
    else:
        i_est, i_ref = _nearest_matches(est, ref - offset, max_diff)
    return i_ref, i_est


def associate(
    ref: Trajectory, est: Trajectory, max_diff: float = 0.02, offset: float = 0.0
) -> tuple[Trajectory, Trajectory]:
    """Keep the poses of ``ref`` and ``est`` whose timestamps match (see :func:`associate_indices`).

    Returns two trajectories of equal length; each keeps its own timestamps (the offset only
    drives the matching). Raises ``ValueError`` when nothing matches.
    """
    i_ref, i_est = associate_indices(ref.timestamps, est.timestamps, max_diff, offset)
    if i_ref.size == 0:
        raise ValueError(
            f"associate: no matching timestamps within max_diff = {max_diff} s "
            f"(offset {offset} s): reference {_span(ref)}, estimate {_span(est)}"
        )
    return ref._take(i_ref), est._take(i_est)


def _span(traj: Trajectory) -> str:
    if len(traj) == 0:
        return "empty"
    return f"{len(traj)} poses in [{traj.timestamps[0]:.6f}, {traj.timestamps[-1]:.6f}] s"
