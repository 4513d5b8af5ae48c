"""The :class:`Trajectory` type (timestamps and SE3 or SE2 poses) and :func:`compose_left`, the similarity
applied to a batch of pose matrices that moving a trajectory needs.

The lowest of the trajectory modules: :mod:`logogeo.alignment` and :mod:`logogeo.tum_file` build on it, and
:mod:`logogeo.trajectory` (the public home of all their names, with the timestamp association) re-exports it;
``compose_left`` is also importable from :mod:`logogeo.alignment`, where it was first defined. See
:mod:`logogeo.trajectory` for the conventions.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.lie import SE2, SE3

__all__ = ["Trajectory", "TimedPose", "compose_left"]


class TimedPose(NamedTuple):
    """One element of a trajectory: ``traj[i]`` returns ``(timestamp, pose)``."""

    timestamp: float
    pose: Any  # SE3 | SE2


def _lie() -> Any:
    # Imported lazily so that this module (and `import logogeo`) stays light.
    from logogeo import lie

    return lie


def compose_left(T: np.ndarray, M: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """The similarity ``x -> T (s x)`` applied to poses ``M`` ``(N, d+1, d+1)``: rotations
    ``R_T R_i``, positions ``s R_T t_i + t_T`` (``T`` one ``(d+1, d+1)`` rigid transform)."""
    d = M.shape[-1] - 1
    R_T = T[:d, :d]
    out = np.zeros_like(M)
    out[:, :d, :d] = R_T @ M[:, :d, :d]
    out[:, :d, d] = scale * (M[:, :d, d] @ R_T.T) + T[:d, d]
    out[:, d, d] = 1.0
    return out


# --------------------------------------------------------------------------------------------
# Trajectory
# --------------------------------------------------------------------------------------------


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


class Trajectory:
    """An immutable, timestamped sequence of poses (``SE3`` in space or ``SE2`` on the ground).

    Args:
        timestamps: ``(N,)`` seconds, finite and non-decreasing (repeated stamps are allowed,
            as in real TUM ground-truth files; a decreasing stamp raises ``ValueError``).
        poses: a batch of ``N`` poses, ``SE3`` or ``SE2`` with ``poses.shape == (N,)``;
            pose ``i`` is ``T_world_body`` at ``timestamps[i]``.

    ``len(traj)``, ``traj[i] -> TimedPose(timestamp, pose)``, ``traj[a:b]`` / ``traj[index_array]``
    / ``traj[bool_mask] -> Trajectory``. Arrays returned by properties are read-only.
    """

    __slots__ = ("_timestamps", "_poses", "_matrices", "_cumdist")

    def __init__(self, timestamps: Any, poses: SE3 | SE2) -> None:
        lie = _lie()
        if not isinstance(poses, (lie.SE3, lie.SE2)):
            raise TypeError(
                f"Trajectory poses must be logogeo.lie.SE3 or SE2, got {type(poses).__name__}"
            )
        ts = np.asarray(timestamps, dtype=np.float64)
        if ts.ndim != 1:
            raise ValueError(f"Trajectory timestamps must be 1-D (N,), got shape {ts.shape}")
        if tuple(poses.shape) != (ts.shape[0],):
            raise ValueError(
                f"Trajectory needs one pose per timestamp: {ts.shape[0]} timestamps but poses "
                f"of shape {tuple(poses.shape)} (expected ({ts.shape[0]},))"
            )
        if not np.all(np.isfinite(ts)):
            bad = int(np.flatnonzero(~np.isfinite(ts))[0])
            raise ValueError(f"Trajectory timestamps must be finite (index {bad} is {ts[bad]})")
        if ts.size > 1:
            dec = np.flatnonzero(np.diff(ts) < 0)
            if dec.size:
                i = int(dec[0])
                raise ValueError(
                    "Trajectory timestamps must be non-decreasing: "
                    f"timestamps[{i + 1}] = {ts[i + 1]!r} < timestamps[{i}] = {ts[i]!r}"
                )
        M = np.asarray(poses.as_matrix(), dtype=np.float64)
        if not np.all(np.isfinite(M)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(M.reshape(M.shape[0], -1)), axis=1))[0])
            raise ValueError(f"Trajectory poses must be finite (pose {bad} is not)")
        self._timestamps = _readonly(ts)
        self._poses = poses
        self._matrices = _readonly(M)
        self._cumdist: np.ndarray | None = None

    # -- construction ----------------------------------------------------------------------

    @classmethod
    def from_matrices(cls, timestamps: Any, matrices: Any, project: bool = False) -> Trajectory:
        """Build from homogeneous matrices: ``(N, 4, 4)`` -> SE3, ``(N, 3, 3)`` -> SE2.

        ``project=True`` re-orthonormalises slightly non-orthogonal rotations.
        """
        M = np.asarray(matrices, dtype=np.float64)
        if M.ndim != 3 or M.shape[1:] not in ((4, 4), (3, 3)):
            raise ValueError(f"matrices must be (N, 4, 4) or (N, 3, 3), got {M.shape}")
        lie = _lie()
        group = lie.SE3 if M.shape[1] == 4 else lie.SE2
        return cls(timestamps, group.from_matrix(M, project=project))

    # -- basic protocol --------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self._timestamps.shape[0])

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, (int, np.integer)):
            n = len(self)
            i = int(index)
            if not -n <= i < n:
                raise IndexError(f"Trajectory index {i} out of range for length {n}")
            i %= n
            return TimedPose(float(self._timestamps[i]), self._poses[i])
        if isinstance(index, slice):
            idx = np.arange(len(self))[index]
        else:
            idx = np.asarray(index)
            if idx.dtype == bool:
                if idx.shape != (len(self),):
                    raise IndexError(
                        f"boolean mask of shape {idx.shape} for a trajectory of length {len(self)}"
                    )
                idx = np.flatnonzero(idx)
            elif idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
                raise IndexError(
                    "Trajectory index must be an int, a slice, a 1-D integer array or a bool mask"
                )
        return self._take(idx)

    def _take(self, idx: np.ndarray) -> Trajectory:
        """Sub-trajectory at integer indices (exact: poses are indexed, not rebuilt)."""
        idx = np.asarray(idx, dtype=np.intp)
        out = object.__new__(Trajectory)
        out._timestamps = _readonly(self._timestamps[idx])
        out._poses = self._poses[idx]
        out._matrices = _readonly(self._matrices[idx])
        out._cumdist = None
        return out

    def _replace(self, timestamps: np.ndarray, matrices: np.ndarray) -> Trajectory:
        """New trajectory of the same kind from computed rigid matrices (products of rotations
        are re-projected onto the group, a change of ~1e-16)."""
        return Trajectory.from_matrices(timestamps, matrices, project=True)

    def __iter__(self) -> Any:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        kind = "SE2" if self.is_planar else "SE3"
        if len(self) == 0:
            return f"Trajectory({kind}, 0 poses)"
        return (
            f"Trajectory({kind}, {len(self)} poses, t = {self._timestamps[0]:.6f} .. "
            f"{self._timestamps[-1]:.6f} s, path {self.path_length():.3f} m)"
        )

    # -- accessors -------------------------------------------------------------------------

    @property
    def timestamps(self) -> np.ndarray:
        """``(N,)`` float64 seconds (read-only)."""
        return self._timestamps

    @property
    def poses(self) -> Any:
        """The poses, ``SE3`` or ``SE2`` of shape ``(N,)``."""
        return self._poses

    @property
    def matrices(self) -> np.ndarray:
        """Homogeneous matrices ``(N, 4, 4)`` (SE3) or ``(N, 3, 3)`` (SE2), read-only."""
        return self._matrices

    @property
    def dim(self) -> int:
        """3 for SE3 trajectories, 2 for planar SE2 trajectories."""
        return self._matrices.shape[-1] - 1

    @property
    def is_planar(self) -> bool:
        """True for an SE2 (planar chassis) trajectory."""
        return self.dim == 2

    @property
    def positions(self) -> np.ndarray:
        """``(N, 3)`` positions (SE3) or ``(N, 2)`` (SE2), read-only view."""
        d = self.dim
        return self._matrices[:, :d, d]

    @property
    def duration(self) -> float:
        """Last minus first timestamp (0 for fewer than two poses)."""
        return float(self._timestamps[-1] - self._timestamps[0]) if len(self) > 1 else 0.0

    def cumulative_distances(self) -> np.ndarray:
        """``(N,)`` distance travelled from the first pose (``[0, |p1-p0|, ...]``), read-only."""
        if self._cumdist is None:
            p = self.positions
            if p.shape[0] == 0:
                self._cumdist = _readonly(np.zeros(0))
            else:
                steps = np.linalg.norm(p[:-1] - p[1:], axis=1)
                self._cumdist = _readonly(np.concatenate(([0.0], np.cumsum(steps))))
        return self._cumdist

    def path_length(self) -> float:
        """Total distance travelled (sum of the distances between consecutive positions)."""
        return float(self.cumulative_distances()[-1]) if len(self) else 0.0

    # -- conversions -----------------------------------------------------------------------

    def to_planar(self) -> Trajectory:
        """SE3 -> SE2 (x, y of the translation and yaw of the rotation, via ``SE3.to_planar``).

        A planar trajectory is returned unchanged.
        """
        if self.is_planar:
            return self
        return Trajectory(self._timestamps, self._poses.to_planar())

    def to_se3(self) -> Trajectory:
        """SE2 -> SE3 on the ground plane ``z = 0`` (via ``SE3.from_planar``); SE3 unchanged."""
        if not self.is_planar:
            return self
        return Trajectory(self._timestamps, _lie().SE3.from_planar(self._poses))

    def transform(self, T: Any) -> Trajectory:
        """Left-multiply every pose: ``T @ pose_i`` (a change of world frame).

        ``T`` is an ``SE3`` (``SE2`` for a planar trajectory) or its homogeneous matrix.
        """
        Tm = np.asarray(T.as_matrix() if hasattr(T, "as_matrix") else T, dtype=np.float64)
        d = self.dim
        if Tm.shape != (d + 1, d + 1):
            raise ValueError(
                f"transform of a {'SE2' if d == 2 else 'SE3'} trajectory needs a single "
                f"{d + 1}x{d + 1} transform, got shape {Tm.shape}"
            )
        return self._replace(self._timestamps, compose_left(Tm, self._matrices))

    def scaled(self, s: float) -> Trajectory:
        """Positions multiplied by ``s`` (rotations unchanged), as evo's ``scale``."""
        s = float(s)
        if not math.isfinite(s) or s <= 0.0:
            raise ValueError(f"scale must be finite and > 0, got {s}")
        d = self.dim
        M = np.array(self._matrices)
        M[:, :d, d] *= s
        return self._replace(self._timestamps, M)

    def with_timestamps(self, timestamps: Any) -> Trajectory:
        """The same poses with new timestamps (e.g. shifted by a clock offset)."""
        return Trajectory(timestamps, self._poses)
