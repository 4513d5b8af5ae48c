"""The yaw-free camera mount of a ground robot, and conversions between chassis and camera poses.

Frames
------
- chassis (base): x forward, y left, z up; the ground plane is z = 0 and the chassis origin
  lies on it.
- camera: OpenCV, x right, y down, z forward.
- world (for :func:`decompose`): z up, the ground plane is z = 0.

The mount
---------
A :class:`CameraMount` ``(height, pitch, forward)`` puts the camera centre at
``(forward, 0, height)`` in the chassis frame, pitched *down* by ``pitch`` radians (positive =
looking at the ground), with no yaw and no roll. In chassis coordinates the camera axes are::

    x_c = ( 0,        -1,  0       )
    y_c = (-sin(pitch), 0, -cos(pitch))
    z_c = ( cos(pitch), 0, -sin(pitch))

so at pitch 0 the optical axis is the chassis x axis. ``T_base_cam`` has these columns and that
translation; ``T_cam_base`` is its inverse, the paper's ``T_ext``:
``T_world_base = T_world_cam @ T_cam_base``.

Goals are given once in the start chassis frame; :func:`goal_in_current` expresses them in the
current chassis frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from logogeo.camera import PinholeCamera, _check_finite
from logogeo.lie import SE2, SE3
from logogeo.lie.matrix import rigid_inverse

__all__ = [
    "CameraMount",
    "MountDecomposition",
    "GroundPlane",
    "GroundPlaneNotFoundError",
    "decompose",
    "fit_ground_plane",
    "goal_in_current",
    "mount_rotation",
    "mount_matrix",
]

# Pitch at which the camera looks straight down/up; the decomposition is singular there.
_MAX_ABS_PITCH = math.pi / 2


def mount_rotation(pitch: Any) -> Any:
    """``R_base_cam`` ``(..., 3, 3)`` of yaw-free mounts pitched down by ``pitch`` radians: its columns
    are the camera axes in the chassis frame, ``x_c = (0, -1, 0)``, ``y_c = (-sin, 0, -cos)``,
    ``z_c = (cos, 0, -sin)`` (see the module docstring).

    The one definition of the mount rotation: :class:`CameraMount` and the implicit model's training
    targets and camera-head start use it. A Python float gives a float64 ``(3, 3)`` numpy array (cos
    and sin from :mod:`math`); numpy arrays and torch tensors give a batch of the pitch's shape, in
    its array library, dtype and device.
    """
    if isinstance(pitch, (float, int)):
        c, s = math.cos(pitch), math.sin(pitch)
        return np.array([[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]], dtype=np.float64)
    M = mount_matrix(0.0, pitch)
    return M[..., :3, :3]


def mount_matrix(height: Any, pitch: Any, forward: Any = 0.0) -> Any:
    """``T_base_cam`` ``(..., 4, 4)`` of yaw-free mounts ``(height, pitch, forward)`` (broadcast): the
    rotation :func:`mount_rotation` and the camera centre ``(forward, 0, height)``.

    Python floats give a float64 ``(4, 4)`` numpy array (``CameraMount.matrix_base_cam``); numpy
    arrays (float64) and torch tensors give a batch in their array library.
    """
    if all(isinstance(v, (float, int)) for v in (height, pitch, forward)):
        M = np.zeros((4, 4))
        M[:3, :3] = mount_rotation(pitch)
        M[:3, 3] = (forward, 0.0, height)
        M[3, 3] = 1.0
        return M
    if _is_torch(height) or _is_torch(pitch) or _is_torch(forward):
        import torch  # only reached when the caller handed in tensors

        ref = next(v for v in (pitch, height, forward) if _is_torch(v))
        height, pitch, forward = torch.broadcast_tensors(
            *(torch.as_tensor(v, dtype=ref.dtype, device=ref.device) for v in (height, pitch, forward)))
        sp, cp = torch.sin(pitch), torch.cos(pitch)
        M = torch.zeros((*pitch.shape, 4, 4), dtype=ref.dtype, device=ref.device)
    else:
        sp, cp = np.sin(pitch), np.cos(pitch)
        M = np.zeros(np.broadcast_shapes(np.shape(height), np.shape(pitch), np.shape(forward)) + (4, 4))
    # columns: x_c = (0,-1,0), y_c = (-sin, 0, -cos), z_c = (cos, 0, -sin)
    M[..., 1, 0] = -1.0
    M[..., 0, 1], M[..., 2, 1] = -sp, -cp
    M[..., 0, 2], M[..., 2, 2] = cp, -sp
    M[..., 0, 3] = forward
    M[..., 2, 3] = height
    M[..., 3, 3] = 1.0
    return M


def _is_torch(x: object) -> bool:
    return type(x).__module__.startswith("torch")


def _to_numpy(x: Any) -> NDArray[np.float64]:
    if _is_torch(x):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _matrix_like(matrix: NDArray[np.float64], ref: Any) -> Any:
    """``matrix`` in the array library, dtype and device of ``ref`` (numpy or torch)."""
    if _is_torch(ref):
        import torch  # only reached when the caller handed in tensors

        return torch.as_tensor(matrix, dtype=ref.dtype, device=ref.device)
    ref = np.asarray(ref)
    dtype = ref.dtype if np.issubdtype(ref.dtype, np.floating) else np.float64
    return matrix.astype(dtype)


def _check_se3(name: str, T: object) -> SE3:
    if not isinstance(T, SE3):
        raise TypeError(f"{name} must be a logogeo.lie.SE3, got {type(T).__name__}")
    return T


@dataclass(frozen=True)
class CameraMount:
    """A yaw-free camera mount on a ground robot (see the module docstring for the frames).

    Parameters
    ----------
    height:
        Height of the camera centre above the ground plane (the chassis origin), metres; finite
        and > 0.
    pitch:
        Downward pitch of the optical axis in radians (positive = down), ``|pitch| < pi/2``.
    forward:
        Offset of the camera centre along the chassis x axis, metres.
    """

    height: float
    pitch: float
    forward: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "height", _check_finite("height", self.height))
        object.__setattr__(self, "pitch", _check_finite("pitch", self.pitch))
        object.__setattr__(self, "forward", _check_finite("forward", self.forward))
        if not self.height > 0.0:
            raise ValueError(
                f"height must be > 0 (metres above the ground plane), got {self.height!r}"
            )
        if not abs(self.pitch) < _MAX_ABS_PITCH:
            raise ValueError(
                f"pitch must be in (-pi/2, pi/2) radians (positive = down), got {self.pitch!r}"
            )

    # ------------------------------------------------------------------ transforms
    @property
    def R_base_cam(self) -> NDArray[np.float64]:
        """Rotation matrix (3, 3) whose columns are the camera axes in chassis coordinates."""
        return mount_rotation(self.pitch)

    @property
    def matrix_base_cam(self) -> NDArray[np.float64]:
        """``T_base_cam`` as a float64 (4, 4) homogeneous matrix."""
        return mount_matrix(self.height, self.pitch, self.forward)

    @property
    def matrix_cam_base(self) -> NDArray[np.float64]:
        """``T_cam_base`` as a float64 (4, 4) homogeneous matrix (exact inverse of ``T_base_cam``)."""
        return rigid_inverse(self.matrix_base_cam)

    @property
    def T_base_cam(self) -> SE3:
        """Pose of the camera in the chassis frame (maps camera coordinates to chassis coordinates)."""
        return SE3.from_matrix(self.matrix_base_cam)

    @property
    def T_cam_base(self) -> SE3:
        """Pose of the chassis in the camera frame; the paper's ``T_ext``:
        ``T_world_base = T_world_cam @ T_cam_base``."""
        return SE3.from_matrix(self.matrix_cam_base)

    def _constant_like(self, matrix: NDArray[np.float64], T: SE3) -> SE3:
        # The mount transform in the pose's array library, dtype and device (no batch axes).
        return SE3.from_matrix(_matrix_like(matrix, T.translation))

    def base_from_camera(self, T_world_cam: SE3) -> SE3:
        """Chassis poses from camera poses: ``T_world_base = T_world_cam @ T_cam_base`` (batched).

        The result keeps the array library and dtype of ``T_world_cam``. It is a full SE3 pose:
        for an exact yaw-free mount on flat ground it has z = 0 and only yaw; use
        :meth:`planar_from_camera` (or ``.to_planar()``) for the SE2 chassis pose.
        """
        T_world_cam = _check_se3("T_world_cam", T_world_cam)
        return T_world_cam @ self._constant_like(self.matrix_cam_base, T_world_cam)

    def camera_from_base(self, T_world_base: SE3 | SE2) -> SE3:
        """Camera poses from chassis poses: ``T_world_cam = T_world_base @ T_base_cam`` (batched).

        ``T_world_base`` may be an SE2 planar chassis pose (lifted with ``SE3.from_planar``).
        """
        if isinstance(T_world_base, SE2):
            T_world_base = SE3.from_planar(T_world_base)
        T_world_base = _check_se3("T_world_base", T_world_base)
        return T_world_base @ self._constant_like(self.matrix_base_cam, T_world_base)

    def planar_from_camera(self, T_world_cam: SE3) -> SE2:
        """The SE2 chassis pose (x, y, yaw on the ground plane) for camera poses, with this mount."""
        return self.base_from_camera(T_world_cam).to_planar()

    # ------------------------------------------------------------------ estimation
    @classmethod
    def decompose(cls, T_world_cam: SE3, forward: float = 0.0) -> MountDecomposition:
        """See :func:`decompose`."""
        return decompose(T_world_cam, forward=forward)

    @classmethod
    def estimate_from_depth(
        cls,
        depth: NDArray[np.floating],
        camera: PinholeCamera,
        rng: np.random.Generator | int | None = None,
        *,
        forward: float = 0.0,
        min_depth: float = 0.1,
        max_depth: float = 8.0,
        lower_fraction: float = 0.5,
        threshold: float = 0.02,
        iterations: int = 200,
        max_tilt: float = math.radians(60.0),
        max_points: int = 20000,
        min_inliers: int = 100,
        min_inlier_fraction: float = 0.0,
    ) -> CameraMount:
        """Estimate height and pitch from the ground plane seen in one depth image (no calibration).

        The depth image (float32 metres, 0 = invalid) is unprojected with ``camera``; a RANSAC
        plane fit (:func:`fit_ground_plane`) on the points of the lowest ``lower_fraction`` of
        the image rows (the whole image when those hold fewer than ``min_inliers`` valid points)
        finds the largest plane below the camera whose upward normal is within ``max_tilt`` of
        ``-y_c`` (camera "up"). Then ``height`` = distance from the camera centre to the plane
        and ``pitch`` = angle of the optical axis below the plane (positive = down).
        ``forward`` is not observable from the ground plane and is passed through.

        Raises :class:`GroundPlaneNotFoundError` (a ValueError) when no such plane has at least
        ``min_inliers`` inliers and ``min_inlier_fraction`` of the points fitted.
        """
        if not isinstance(camera, PinholeCamera):
            raise TypeError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        if not 0.0 < lower_fraction <= 1.0:
            raise ValueError(f"lower_fraction must be in (0, 1], got {lower_fraction!r}")
        if isinstance(depth, np.ndarray) and depth.ndim != 2:
            raise ValueError(f"depth must be a single (H, W) image, got shape {depth.shape}")
        points, valid = camera.unproject(depth, min_depth=min_depth, max_depth=max_depth)
        row0 = min(int(math.floor(camera.height * (1.0 - lower_fraction))), camera.height - 1)
        pts = points[row0:][valid[row0:]]
        if pts.shape[0] < min_inliers and row0 > 0:
            pts = points[valid]
        plane = fit_ground_plane(pts, rng, threshold=threshold, iterations=iterations, max_tilt=max_tilt,
                                 max_points=max_points, min_inliers=min_inliers,
                                 min_inlier_fraction=min_inlier_fraction)
        return plane.mount(forward=forward)


@dataclass(frozen=True)
class MountDecomposition:
    """A camera trajectory split into a planar chassis trajectory, a mount and residuals.

    Attributes
    ----------
    planar:
        SE2 chassis poses (x, y, yaw) on the world ground plane, shaped like the input.
    mount:
        The estimated :class:`CameraMount` (median over the trajectory).
    roll_rad:
        Per pose, the residual rotation of the camera about its own optical axis (right-handed
        about camera z): ``R_world_cam = R_world_cam_ideal @ Rz(roll)``. Zero for an ideal mount.
    pitch_residual_rad:
        Per pose, the camera's pitch minus ``mount.pitch`` (positive = more downward).
    height_residual_m:
        Per pose, the camera centre's height minus ``mount.height``.
    """

    planar: SE2
    mount: CameraMount
    roll_rad: NDArray[np.float64]
    pitch_residual_rad: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    height_residual_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def decompose(T_world_cam: SE3, forward: float = 0.0) -> MountDecomposition:
    """Split camera poses of a robot on flat ground into chassis poses and a yaw-free mount.

    The world frame must be z up with the ground plane at z = 0 (for a SLAM trajectory in the
    first camera's frame, first apply the known world-from-camera-0 transform).

    Each camera rotation is written as ``R_world_cam = Rz(yaw) Ry(pitch) Rx(roll) R0`` (R0 the
    pitch-0 mount rotation): ``yaw`` = heading of the optical axis, ``pitch`` = angle of the
    optical axis below the horizon, ``roll`` = rotation about the optical axis. The mount is
    ``CameraMount(median(camera z), median(pitch), forward)``; the chassis pose is
    ``(x, y) = camera (x, y) - forward * (cos yaw, sin yaw)`` with that yaw. ``forward`` is not
    observable from camera poses alone (any point on the chassis x axis fits as well); pass it
    when known. Singular for a camera looking straight down or up.

    Works on numpy- or torch-backed poses (the computation is done in float64 numpy; the
    returned SE2 is float64 numpy).
    """
    T_world_cam = _check_se3("T_world_cam", T_world_cam)
    forward = _check_finite("forward", forward)
    M = _to_numpy(T_world_cam.as_matrix())
    R = M[..., :3, :3]
    p = M[..., :3, 3]
    x_c, y_c, z_c = R[..., :, 0], R[..., :, 1], R[..., :, 2]
    # Angles of the camera's axes, not a planar projection of the pose: the chassis heading is
    # the optical axis's (z_c), which planar_of (the heading of the x axis) would not give.
    yaw = np.arctan2(z_c[..., 1], z_c[..., 0])
    pitch = np.arctan2(-z_c[..., 2], np.hypot(z_c[..., 0], z_c[..., 1]))
    roll = np.arctan2(-x_c[..., 2], -y_c[..., 2])
    if pitch.size == 0:
        raise ValueError("decompose needs at least one camera pose")
    if np.any(np.abs(pitch) > math.radians(89.0)):
        raise ValueError(
            "decompose: a camera looks (nearly) straight down or up; the yaw is undefined there"
        )
    height = float(np.median(p[..., 2]))
    if not height > 0.0:
        raise ValueError(
            f"decompose: the median camera height is {height!r} m, not above the ground plane z = 0; "
            "the world frame must be z up with the ground at z = 0"
        )
    pitch_m = float(np.median(pitch))
    mount = CameraMount(height=height, pitch=pitch_m, forward=forward)
    x = p[..., 0] - forward * np.cos(yaw)
    y = p[..., 1] - forward * np.sin(yaw)
    planar = SE2.from_xytheta(x, y, yaw)
    return MountDecomposition(
        planar=planar,
        mount=mount,
        roll_rad=roll,
        pitch_residual_rad=pitch - pitch_m,
        height_residual_m=p[..., 2] - height,
    )


class GroundPlaneNotFoundError(ValueError):
    """No plane below the camera with an upward normal and enough inliers was found."""


@dataclass(frozen=True)
class GroundPlane:
    """A plane ``normal . x + offset = 0`` in the camera frame (OpenCV), metres.

    ``normal`` is a unit vector pointing from the plane towards the camera (up), so ``offset``
    is the camera centre's height above the plane (positive). ``inliers`` is the number of
    points within the RANSAC threshold, out of ``num_points``.
    """

    normal: NDArray[np.float64]
    offset: float
    inliers: int
    num_points: int

    @property
    def height(self) -> float:
        """Distance from the camera centre to the plane, metres."""
        return self.offset

    @property
    def pitch(self) -> float:
        """Angle of the optical axis below the plane, radians (positive = down)."""
        n = self.normal
        return float(math.atan2(-n[2], math.hypot(n[0], n[1])))

    @property
    def roll(self) -> float:
        """Rotation of the camera about its optical axis relative to the plane, radians.

        Same convention as :attr:`MountDecomposition.roll_rad`:
        ``R_plane_cam = R_plane_cam_ideal @ Rz(roll)``.
        """
        n = self.normal
        return float(math.atan2(-n[0], -n[1]))

    def mount(self, forward: float = 0.0) -> CameraMount:
        """The yaw-free :class:`CameraMount` this plane implies (roll is dropped)."""
        return CameraMount(height=self.offset, pitch=self.pitch, forward=forward)


def _fit_plane_lsq(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    centroid = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    n = vt[-1]
    if n[1] > 0:  # orient "up" in the camera frame (towards -y_c)
        n = -n
    return n, float(-n @ centroid)


def fit_ground_plane(
    points: ArrayLike,
    rng: np.random.Generator | int | None = None,
    *,
    threshold: float = 0.02,
    iterations: int = 200,
    max_tilt: float = math.radians(60.0),
    max_points: int = 20000,
    min_inliers: int = 100,
    score_points: int = 4000,
    min_inlier_fraction: float = 0.0,
) -> GroundPlane:
    """RANSAC fit of the ground plane to camera-frame points (N, 3) (OpenCV frame, metres).

    Candidate planes from random point triples are kept only when the camera centre lies above
    them and their upward normal is within ``max_tilt`` radians of ``-y_c`` (camera up); the one
    with most points within ``threshold`` metres wins and is refined by least squares on its
    inliers (twice). Deterministic for a given ``rng`` seed. A plane with fewer than
    ``min_inliers`` inliers, or fewer than ``min_inlier_fraction`` of the points, is not found.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {P.shape}")
    P = P[np.isfinite(P).all(axis=1)]
    rng = np.random.default_rng(rng)
    if P.shape[0] < max(3, min_inliers):
        raise GroundPlaneNotFoundError(
            f"ground plane: only {P.shape[0]} valid points, need at least {max(3, min_inliers)}"
        )
    if P.shape[0] > max_points:
        P = P[rng.choice(P.shape[0], size=max_points, replace=False)]
    n_pts = P.shape[0]
    S = P if n_pts <= score_points else P[rng.choice(n_pts, size=score_points, replace=False)]

    idx = rng.integers(0, n_pts, size=(iterations, 3))
    a, b, c = P[idx[:, 0]], P[idx[:, 1]], P[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals[ok] /= norms[ok, None]
    normals[normals[:, 1] > 0] *= -1.0  # upward in the camera frame
    offsets = -np.einsum("ij,ij->i", normals, a)
    cos_tilt = -normals[:, 1]
    ok &= (offsets > 0) & (cos_tilt >= math.cos(max_tilt))
    if not np.any(ok):
        raise GroundPlaneNotFoundError(
            f"ground plane: no candidate plane below the camera within {math.degrees(max_tilt):.0f}"
            f" deg of camera up among {iterations} RANSAC samples of {n_pts} points"
        )
    normals, offsets = normals[ok], offsets[ok]
    counts = (np.abs(S @ normals.T + offsets) < threshold).sum(axis=0)
    best = int(np.argmax(counts))
    n, d = normals[best], float(offsets[best])

    for _ in range(2):
        inl = np.abs(P @ n + d) < threshold
        if inl.sum() < 3:
            break
        n, d = _fit_plane_lsq(P[inl])
    inl = np.abs(P @ n + d) < threshold
    count = int(inl.sum())
    need = max(min_inliers, math.ceil(min_inlier_fraction * n_pts))
    if count < need or d <= 0 or -n[1] < math.cos(max_tilt):
        raise GroundPlaneNotFoundError(
            f"ground plane: best plane has {count} inliers of {n_pts} points (need {need}),"
            f" offset {d:.3f} m, tilt {math.degrees(math.acos(min(1.0, max(-1.0, -n[1])))):.1f} deg"
        )
    return GroundPlane(normal=n, offset=d, inliers=count, num_points=n_pts)


def goal_in_current(T_start_base: SE2, goal_start: ArrayLike) -> Any:
    """A goal given in the start chassis frame, expressed in the current chassis frame.

    ``T_start_base`` is the pose of the current chassis in the start chassis frame (SE2,
    batched); ``goal_start`` is ``(..., 2)`` metres in the start frame. Returns
    ``T_start_base.inverse() @ goal_start``, ``(..., 2)``, broadcasting the pose batch against
    the goal's leading axes (one goal for a whole trajectory, or one per pose). The result is
    in the array library of the pose (numpy, or torch for torch-backed poses).
    """
    if not isinstance(T_start_base, SE2):
        raise TypeError(f"T_start_base must be a logogeo.lie.SE2, got {type(T_start_base).__name__}")
    ref = T_start_base.xytheta
    if _is_torch(goal_start) or _is_torch(ref):
        g = _matrix_like(_to_numpy(goal_start), ref) if not _is_torch(goal_start) else goal_start
    else:
        g = np.asarray(goal_start, dtype=np.result_type(np.asarray(ref).dtype, np.float32))
    if g.ndim < 1 or g.shape[-1] != 2:
        raise ValueError(f"goal_start must have shape (..., 2), got {tuple(g.shape)}")
    return T_start_base.inverse() @ g
