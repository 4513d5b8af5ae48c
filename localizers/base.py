"""The localizer protocol, its result type, the shared tracking skeleton and the registry.

A localizer turns a stream of :class:`~logogeo.io.RGBDFrame` into camera poses::

    loc = localizers.create("kiss-icp", voxel_size=0.04)
    loc.reset(camera, mount)            # mount may be None
    for frame in sequence:
        est = loc.update(frame)         # never raises on bad data: est.status says LOST

World frame (the same for every localizer)
------------------------------------------
- With a mount (given to :meth:`Localizer.reset`, or estimated from the first frame's ground
  plane), the world frame is the **start chassis frame** (x forward, y left, z up, ground z = 0):
  the first pose is ``T_world_cam = mount.T_base_cam``.
- Without a mount, the **first camera frame** is the world origin: the first pose is identity.

Internally every localizer tracks ``T_odom_cam``, the camera in its first camera frame ("odom");
:class:`TrackingLocalizer` maps it to the world with ``T_world_cam = T_world_odom @ T_odom_cam``
where ``T_world_odom = mount.T_base_cam`` (or identity without a mount).

Bad frames
----------
A frame with no usable depth (empty, all invalid, NaN), or one whose registration fails or jumps
implausibly, gets status :attr:`Status.LOST` and a constant-velocity prediction; nothing is
raised and the run goes on. The next good frame is :attr:`Status.RECOVERED`.

Ground truth is privileged
--------------------------
Frames reaching a method carry no ground truth. An experiment hands a frame to a localizer with
:func:`feed`, which gives every localizer ``frame.without_truth()`` (``T_world_cam=None``); only a
localizer that declares ``privileged = True`` and has ``set_truth(T_world_cam)`` (the oracle and
the drift injector) is told the true camera pose, through that call, just before its ``update``.
Planners get the stripped frame too. Wheel odometry (``frame.odometry``) is a measurement, not
ground truth, and stays on the frame.

This module imports numpy and logogeo only; each backend (open3d, kiss_icp, gtsam) is imported
lazily by the one module that wraps it.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from logogeo.config import ConfigError, check_min, make_config
from logogeo.lie import SE3
from logogeo.lie.matrix import flatten, orthonormalize, rigid_inverse, rotation_angle, transform_points
from logogeo.registry import Registry

if TYPE_CHECKING:  # pragma: no cover
    from logogeo.camera import PinholeCamera
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE2
    from logogeo.mount import CameraMount

__all__ = [
    "Status", "Estimate", "Localizer", "LocalizerConfig", "TrackingLocalizer", "PrivilegedLocalizer",
    "is_privileged", "feed", "ConfigError", "RegistrationFailed", "depth_consistency", "REGISTRY", "register",
    "create", "available", "registered", "config_class", "make_config", "weights_digest", "NO_FLOOR_PRIOR",
]


# ---------------------------------------------------------------------------------- results
class Status(enum.Enum):
    """Tracking status of one :class:`Estimate`."""

    TRACKING = "tracking"  #: registered normally
    LOST = "lost"  #: bad frame or failed registration: the pose is a constant-velocity prediction
    RECOVERED = "recovered"  #: the first good frame after one or more LOST frames


@dataclass(frozen=True, eq=False)
class Estimate:
    """What a localizer says about one frame.

    Attributes:
        T_world_cam: the camera pose in the localizer's world frame (see the module docstring).
        status: TRACKING, LOST (prediction only) or RECOVERED.
        seconds: wall-clock time :meth:`Localizer.update` took for this frame.
        T_world_base: the chassis pose ``T_world_cam @ mount.T_cam_base``, None without a mount.
        planar: ``T_world_base.to_planar()`` (x, y, yaw on the ground), None without a mount.
        mount: the mount in use (given or estimated), or None.
        mount_estimated: True when the mount was estimated from depth (none was given).
        index, timestamp: copied from the frame.
        info: backend diagnostics (fitness, inlier RMSE, loop closures, the failure reason...).
    """

    T_world_cam: SE3
    status: Status
    seconds: float
    T_world_base: SE3 | None = None
    planar: SE2 | None = None
    mount: CameraMount | None = None
    mount_estimated: bool = False
    index: int = -1
    timestamp: float = math.nan
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True unless the status is LOST."""
        return self.status is not Status.LOST


@runtime_checkable
class Localizer(Protocol):
    """What every localizer provides (structural: any object with these methods qualifies)."""

    def reset(self, camera: PinholeCamera, mount: CameraMount | None) -> None:
        """Start a new run. ``mount=None`` means unknown: estimate it from depth or go without."""
        ...

    def update(self, frame: RGBDFrame) -> Estimate:
        """Localize one frame; never raises on bad frame data (the status says LOST)."""
        ...


@runtime_checkable
class PrivilegedLocalizer(Localizer, Protocol):
    """A localizer that is meant to see the ground truth (the oracle, the drift injector).

    It sets the class attribute ``privileged = True``; :func:`feed` calls :meth:`set_truth` with the
    true ``T_world_cam`` of the frame (or None where there is none) right before :meth:`update`,
    which then gets the GT-free frame like every other localizer. The truth holds for that one
    update only.
    """

    privileged: ClassVar[bool]

    def set_truth(self, T_world_cam: SE3 | None) -> None:
        """The true camera pose of the frame the next :meth:`update` receives (None: unknown)."""
        ...


def is_privileged(localizer: Any) -> bool:
    """Whether ``localizer`` is a :class:`PrivilegedLocalizer` (``privileged = True`` and ``set_truth``)."""
    return getattr(localizer, "privileged", False) is True and callable(getattr(localizer, "set_truth", None))


def feed(localizer: Any, frame: Any, truth: SE3 | None = None) -> Estimate:
    """The one way an experiment hands a frame to a localizer (see "Ground truth is privileged").

    ``truth`` is the frame's true ``T_world_cam`` (default: ``frame.T_world_cam``); only a
    privileged localizer is told it, through ``set_truth``. Every localizer's ``update`` receives
    the frame without ground truth.
    """
    if truth is None:
        truth = getattr(frame, "T_world_cam", None)
    if is_privileged(localizer):
        localizer.set_truth(truth)
    strip = getattr(frame, "without_truth", None)  # an RGBDFrame; any other frame dataclass is replaced
    return localizer.update(strip() if strip is not None else dataclasses.replace(frame, T_world_cam=None))


# ---------------------------------------------------------------------------------- configs
NO_FLOOR_PRIOR: dict[str, Any] = {"planar": False, "estimate_mount": False, "planar_with_estimated_mount": False}
"""The hand-held platform defaults of the classical odometries: no mount estimated from the floor, no planar rule."""


class RegistrationFailed(RuntimeError):
    """Raised by a backend inside ``_track`` when a frame cannot be registered (becomes LOST)."""


@dataclass
class LocalizerConfig:
    """Options every localizer shares (each localizer's config dataclass extends this).

    Attributes:
        estimate_mount: when :meth:`reset` gets ``mount=None``, estimate the mount from the
            first good frame's ground plane (``CameraMount.estimate_from_depth``); when no ground
            plane is found the run continues without a mount. Default True.
        min_valid_fraction: a frame with fewer valid depth pixels than this fraction is LOST.
            Default 0.01.
        max_step_translation: a registration whose result differs from the constant-velocity
            prediction by more than this many metres (in one frame) is rejected as failed
            (LOST). Default 0.5 m.
        max_step_rotation: the same for rotation, radians. Default 0.6 rad (about 34 degrees).
        planar: with a given mount, constrain every pose to planar chassis motion over flat
            ground: the chassis pose is projected onto ``z = roll = pitch = 0`` (SE3 -> SE2 ->
            SE3) before the backend stores it, so the camera keeps its height and pitch. A ground
            robot's 3 missing degrees of freedom then cannot drift. Default True; it has no
            effect without a mount.
        planar_with_estimated_mount: apply ``planar`` also when the mount was estimated from the
            first frame's ground plane. Default False: a floor in view does not make the camera a
            ground robot's (a hand-held 7-Scenes camera sees one too, and the constraint then
            ruins its trajectory: ATE 0.024 -> 0.072 m on frames 0-299).

    Platform defaults: :meth:`platform_defaults` gives the options a sequence's platform
    (``seq.meta["platform"]``, "ground-robot" or "hand-held") sets, merged as class defaults <
    platform defaults < the user's ``--config`` (``eval.drift_job.effective_config``). Here:
    :attr:`HAND_HELD` on hand-held data, nothing otherwise; the classical odometries set
    ``HAND_HELD = NO_FLOOR_PRIOR`` (and their own), the others keep their class defaults.
    """

    HAND_HELD: ClassVar[dict[str, Any]] = {}
    HAND_HELD_WHY: ClassVar[str] = "a hand-held camera has no mount: no floor prior, no planar motion"
    """Why :attr:`HAND_HELD` holds what it holds: ``logogeo drift`` prints it with the options."""

    estimate_mount: bool = True
    min_valid_fraction: float = 0.01
    max_step_translation: float = 0.5
    max_step_rotation: float = 0.6
    planar: bool = True
    planar_with_estimated_mount: bool = False

    def validate(self) -> None:
        """Raise :class:`ConfigError` for out-of-range values (subclasses extend this)."""
        if not 0.0 <= self.min_valid_fraction <= 1.0:
            raise ConfigError(f"min_valid_fraction must be in [0, 1], got {self.min_valid_fraction}")
        check_min(self, 0, "max_step_translation", "max_step_rotation", strict=True)

    @classmethod
    def platform_defaults(cls, platform: str | None, given: dict[str, Any] | None = None) -> dict[str, Any]:
        """The options ``platform`` sets (``given``: the user's options, which win over them)."""
        return dict(cls.HAND_HELD) if platform == "hand-held" else {}


def depth_consistency(camera: PinholeCamera, depth_src: np.ndarray, depth_tgt: np.ndarray,
                      T_tgt_src: np.ndarray, tolerance: float, stride: int = 1) -> float:
    """The fraction of the valid pixels of ``depth_src`` that, moved by ``T_tgt_src`` (4x4) into the
    target camera, land inside the target image on a valid target depth within ``tolerance``
    metres of their own depth (0.0 when ``depth_src`` has no valid pixel).

    A check of a registered relative pose that needs no backend: a pose that explains the motion
    makes most of the overlapping surface agree, a wrong one (a frame from another place
    registered to the reference) leaves few pixels consistent. Both images are ``(H, W)`` float
    metres (0 = invalid) for ``camera``; ``stride`` subsamples the source pixels.
    """
    pts, valid = camera.unproject(np.asarray(depth_src, dtype=np.float64))
    pts = pts[::stride, ::stride][valid[::stride, ::stride]]
    if pts.shape[0] == 0:
        return 0.0
    T = np.asarray(T_tgt_src, dtype=np.float64)
    q = transform_points(T, pts)
    uv, ok = camera.project(q, within_image=True)
    col = np.rint(np.where(ok, uv[:, 0], 0)).astype(np.intp).clip(0, camera.width - 1)
    row = np.rint(np.where(ok, uv[:, 1], 0)).astype(np.intp).clip(0, camera.height - 1)
    d = np.asarray(depth_tgt)[row, col]
    good = ok & (d > 0) & (np.abs(d - q[:, 2]) <= tolerance)
    return float(np.count_nonzero(good)) / pts.shape[0]


# ---------------------------------------------------------------------------------- skeleton
class TrackingLocalizer(abc.ABC):
    """Shared skeleton: world frame, mount estimation, timing, bad frames, constant velocity.

    A subclass sets ``name`` and ``Config`` and implements

    - ``_reset()``: clear backend state (``self.camera``, ``self.mount``, ``self.config`` are set);
    - ``_start(frame, depth) -> None``: take the first good frame as the reference (pose identity
      in the odom frame, i.e. the first camera frame);
    - ``_track(frame, depth, guess) -> T_odom_cam`` (4x4): register a good frame; ``guess`` is the
      constant-velocity prediction ``T_odom_cam`` (4x4). Raise :class:`RegistrationFailed` (or
      anything) when it fails: the frame becomes LOST.

    and may override

    - ``_accept(frame, T_odom_cam)``: called once the pose that ``_track`` returned has passed the
      skeleton's checks (finite, projected onto planar motion by :meth:`_planarize`, within
      ``max_step_translation`` / ``max_step_rotation`` of the prediction), with that final pose. A
      backend that keeps a map commits the frame here, so a rejected registration never enters it
      (``kiss-icp``). Not called for the first frame (``_start``) nor for LOST frames;
    - ``_on_lost(frame, predicted)``: called for every LOST frame;
    - ``_info()``: per-frame diagnostics merged into :attr:`Estimate.info`;
    - ``needs_depth`` (False: a frame with bad depth is still passed to ``_track``).

    ``depth`` is the frame's depth as float32 metres with NaN/inf/negatives set to 0. Pose maths
    on the 4x4 matrices goes through :mod:`logogeo.lie.matrix` (``rigid_inverse``,
    ``rotation_angle``, ``orthonormalize``, ``planar_matrix``, ``flatten``).
    """

    name: ClassVar[str] = "?"
    Config: ClassVar[type[LocalizerConfig]] = LocalizerConfig
    needs_depth: ClassVar[bool] = True
    needs_odometry: ClassVar[bool] = False  # integrates the frames' wheel odometry (data without it: a setup error)

    def __init__(self, config: LocalizerConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        self.config = make_config(self.Config, config, overrides, owner=self.name)
        self.camera: PinholeCamera | None = None
        self._use_mount(None, estimated=False)

    # -- protocol ---------------------------------------------------------------------
    def reset(self, camera: PinholeCamera, mount: CameraMount | None = None) -> None:
        """Start a new run with this camera and (optionally) mount."""
        self.camera = camera
        self._use_mount(mount, estimated=False)
        self._mount_tried = mount is not None
        self._T_odom_cam = np.eye(4)
        self._velocity = np.eye(4)  # T_prev_cur of the last frame pair
        self._started = False
        self._lost = False
        self._n_frames = 0
        self._reset()

    def update(self, frame: RGBDFrame) -> Estimate:
        """Localize one frame (see the module docstring for the world frame and LOST)."""
        t0 = time.perf_counter()
        if self.camera is None:
            raise RuntimeError(f"{type(self).__name__}.update() called before reset(camera, mount)")
        self._n_frames += 1
        predicted = self._T_odom_cam @ self._velocity if self._started else self._T_odom_cam
        info: dict[str, Any] = {}
        depth, reason = self._clean_depth(frame)
        status = Status.TRACKING
        was_started = self._started
        try:
            if depth is None and self.needs_depth:
                raise RegistrationFailed(reason)
            if not self._started:
                if not self._mount_tried:
                    self._try_estimate_mount(depth, info)
                self._start(frame, depth)
                T = predicted  # identity: nothing moves before the first good frame
                self._started = True
            else:
                T = np.asarray(self._track(frame, depth, predicted), dtype=np.float64)
                if T.shape != (4, 4) or not np.isfinite(T).all():
                    raise RegistrationFailed("registration returned a non-finite pose")
                T = self._planarize(T)
                self._check_step(predicted, T)
                self._accept(frame, T)
            if self._lost:
                status = Status.RECOVERED
            self._lost = False
        except Exception as exc:  # a bad frame never stops the run
            status = Status.LOST
            info["reason"] = f"{type(exc).__name__}: {exc}"
            T = predicted
            self._lost = True
            try:
                self._on_lost(frame, predicted)
            except Exception as exc2:  # pragma: no cover - defensive
                info["on_lost_error"] = repr(exc2)
        if not np.isfinite(T).all():  # defensive: never hand out a non-finite pose
            T, self._velocity = self._T_odom_cam, np.eye(4)
        # keep rotations on SO(3): backends may return slightly non-orthonormal matrices, and a
        # constant-velocity loop feeds them back (the error then grows geometrically)
        T = orthonormalize(T)
        # constant velocity: the last frame-to-frame motion (a LOST frame keeps it)
        self._velocity = orthonormalize(rigid_inverse(self._T_odom_cam) @ T) if was_started else np.eye(4)
        self._T_odom_cam = T
        info.update(self._info())
        return self._estimate(frame, T, status, time.perf_counter() - t0, info)

    # -- hooks ------------------------------------------------------------------------
    def _reset(self) -> None:  # pragma: no cover - trivial
        pass

    @abc.abstractmethod
    def _start(self, frame: RGBDFrame, depth: np.ndarray | None) -> None: ...

    @abc.abstractmethod
    def _track(self, frame: RGBDFrame, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray: ...

    def _accept(self, frame: RGBDFrame, T_odom_cam: np.ndarray) -> None:
        """The pose ``_track`` returned passed every check and is final (see the class docstring)."""

    def _on_lost(self, frame: RGBDFrame, predicted: np.ndarray) -> None:
        pass

    def _info(self) -> dict[str, Any]:
        """Per-frame diagnostics merged into :attr:`Estimate.info`."""
        return {}

    # -- helpers ----------------------------------------------------------------------
    @property
    def T_world_odom(self) -> np.ndarray:
        """The odom (first camera) frame in the world frame, 4x4: ``mount.T_base_cam`` with a
        mount, identity without one."""
        return self._T_world_odom

    @property
    def T_cam_base(self) -> np.ndarray | None:
        """The mount's ``T_cam_base`` as a 4x4 float64 matrix (None without a mount)."""
        return self._T_cam_base

    @property
    def T_base_cam(self) -> np.ndarray | None:
        """The mount's ``T_base_cam`` as a 4x4 float64 matrix (None without a mount)."""
        return self._T_base_cam

    def _use_mount(self, mount: CameraMount | None, estimated: bool) -> None:
        """Set the mount (given, estimated or None) and the matrices that follow from it."""
        self.mount = mount
        self.mount_estimated = estimated
        if mount is None:
            self._T_cam_base = self._T_base_cam = None
            self._T_world_odom = np.eye(4)
        else:
            self._T_cam_base = np.asarray(mount.T_cam_base.as_matrix(), dtype=np.float64)
            self._T_base_cam = np.asarray(mount.T_base_cam.as_matrix(), dtype=np.float64)
            self._T_world_odom = self._T_base_cam

    def _planarize(self, T_odom_cam: np.ndarray) -> np.ndarray:
        """Project a camera pose onto planar chassis motion (``config.planar`` with a mount): the
        chassis pose ``T_world_base`` keeps its (x, y, yaw) and loses z, roll and pitch."""
        if self.mount is None or not self.config.planar:
            return T_odom_cam
        if self.mount_estimated and not self.config.planar_with_estimated_mount:
            return T_odom_cam
        T_world_base = flatten(self._T_world_odom @ T_odom_cam @ self._T_cam_base)
        return rigid_inverse(self._T_world_odom) @ T_world_base @ rigid_inverse(self._T_cam_base)

    def _check_step(self, predicted: np.ndarray, T_odom_cam: np.ndarray) -> None:
        """Raise :class:`RegistrationFailed` when a registered pose is further from the
        constant-velocity prediction than ``max_step_translation`` / ``max_step_rotation``."""
        dev = rigid_inverse(predicted) @ T_odom_cam
        dt, dr = float(np.linalg.norm(dev[:3, 3])), float(rotation_angle(dev))
        if not (dt <= self.config.max_step_translation and dr <= self.config.max_step_rotation):
            raise RegistrationFailed(f"registration jumped {dt:.3f} m / {math.degrees(dr):.1f} deg from the prediction")

    def _clean_depth(self, frame: Any) -> tuple[np.ndarray | None, str]:
        depth = getattr(frame, "depth", None)
        if depth is None:
            return None, "frame has no depth"
        depth = np.asarray(depth)
        cam = self.camera
        if depth.ndim != 2 or depth.size == 0:
            return None, f"depth has shape {depth.shape}"
        if cam is not None and depth.shape != (cam.height, cam.width):
            return None, f"depth is {depth.shape}, camera is {(cam.height, cam.width)}"
        if not np.issubdtype(depth.dtype, np.floating):
            return None, f"depth must be float metres, got {depth.dtype}"
        depth = depth.astype(np.float32, copy=False)
        finite = np.isfinite(depth)
        if not finite.all() or (depth < 0).any():
            depth = np.where(finite & (depth > 0), depth, np.float32(0.0)).astype(np.float32)
        n_valid = int(np.count_nonzero(depth > 0))
        if n_valid < max(1, self.config.min_valid_fraction * depth.size):
            return None, f"only {n_valid} valid depth pixels"
        return depth, ""

    def _try_estimate_mount(self, depth: np.ndarray | None, info: dict[str, Any]) -> None:
        self._mount_tried = True
        if not self.config.estimate_mount or depth is None:
            return
        try:
            from logogeo.mount import CameraMount

            mount = CameraMount.estimate_from_depth(depth, self.camera, rng=np.random.default_rng(0))
        except Exception as exc:  # no ground plane: go on without a mount
            info["mount_error"] = f"{type(exc).__name__}: {exc}"
            return
        if mount is None:
            info["mount_error"] = "no ground plane found"
            return
        self._use_mount(mount, estimated=True)

    def _estimate(self, frame: Any, T_odom_cam: np.ndarray, status: Status, seconds: float,
                  info: dict[str, Any]) -> Estimate:
        T_world_cam = SE3.from_matrix(self._T_world_odom @ T_odom_cam, project=True)
        T_world_base = planar = None
        if self.mount is not None:
            T_world_base = T_world_cam @ self.mount.T_cam_base
            planar = T_world_base.to_planar()
        return Estimate(
            T_world_cam=T_world_cam,
            status=status,
            seconds=float(seconds),
            T_world_base=T_world_base,
            planar=planar,
            mount=self.mount,
            mount_estimated=self.mount_estimated,
            index=int(getattr(frame, "index", -1)),
            timestamp=float(getattr(frame, "timestamp", math.nan)),
            info=info,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"


# ---------------------------------------------------------------------------------- registry
REGISTRY = Registry("localizer", {
    "oracle": ("localizers.oracle:OracleLocalizer", ()),
    "dead-reckoning": ("localizers.dead_reckoning:DeadReckoningLocalizer", ()),
    "open3d-rgbd": ("localizers.open3d_rgbd:Open3DRGBDLocalizer", ("open3d",)),
    "open3d-model": ("localizers.open3d_model:Open3DModelLocalizer", ("open3d",)),
    "kiss-icp": ("localizers.kiss_icp:KissICPLocalizer", ("kiss_icp",)),
    "pose-graph": ("localizers.pose_graph:PoseGraphLocalizer", ("gtsam", "open3d")),
    "drifted": ("localizers.drifted:DriftedLocalizer", ()),
    "implicit": ("localizers.implicit:ImplicitLocalizer", ("safetensors", "cv2")),  # regression head: + torch
})
"""Every localizer by name: ``create(name, config=None, **overrides)`` makes one (see
:class:`logogeo.registry.Registry`)."""
_REGISTRY = REGISTRY.entries  # name -> ("module:Class", (optional dependency modules,))

# the module's registry functions: localizers.create("kiss-icp"), localizers.available(), ...
register, create, config_class = REGISTRY.register, REGISTRY.create, REGISTRY.config_class
registered, available, weights_digest = REGISTRY.registered, REGISTRY.available, REGISTRY.weights_digest
