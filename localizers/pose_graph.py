"""A keyframe pose graph on top of any front-end, optimised incrementally with GTSAM iSAM2.

Pipeline per frame (reads top to bottom, like KISS-ICP):

1. **Front-end**: a localizer made by name (``front_end``, e.g. ``"kiss-icp"``) gives the
   frame-to-frame motion. It gets the pose graph's mount (given or estimated; it never
   estimates one itself), so a dead-reckoning front-end integrates planar odometry.
2. **Keyframes**: a frame that moved more than ``keyframe_translation`` metres or
   ``keyframe_rotation`` radians from the last keyframe becomes a keyframe ``k`` with an
   odometry factor ``BetweenFactorPose3(k-1, k)`` from the front-end.
3. **Loop closures**: keyframes ``j <= k - loop_min_gap`` whose *estimated* pose is within
   ``loop_distance`` metres and ``loop_angle`` radians of keyframe ``k`` are candidates (nearest
   first, at most ``loop_max_candidates``). Each is verified geometrically with Open3D
   point-to-plane ICP between the keyframes' depth clouds, started at the estimated relative
   pose; it is rejected when the fitness is below ``loop_min_fitness``, the inlier RMSE above
   ``loop_max_rmse`` or the ICP moved further than ``loop_max_correction_*`` from the estimate.
   Accepted loops become Huber-robust ``BetweenFactorPose3`` factors. With ``loop_appearance``
   keyframes whose ORB features match (:mod:`localizers.loop_closure`) are candidates too,
   started at their 3D-3D RANSAC pose; with ``keyframe_edges`` each keyframe is also registered
   to a few earlier keyframes (not only the previous one). Both are off by default: on hand-held
   7-Scenes neither helps (docs/handheld.md).
4. **Planar prior** (with a mount, given or estimated, and ``planar_prior=True``): the camera
   of a ground robot keeps its height and pitch over flat ground, so the chassis pose has
   ``z = roll = pitch = 0``. The graph's variables are then the chassis poses
   ``X_k = T_world_base_k`` and each keyframe gets ``PriorFactorPose3(X_k, M_k)`` where ``M_k``
   is the planar projection of the current estimate (``z = roll = pitch = 0``) and the noise is
   tight on (roll, pitch, z) and loose (``1e3``) on (yaw, x, y). GTSAM's Pose3 tangent is
   ``(rx, ry, rz, tx, ty, tz)`` in the local frame of ``M_k``, which has no tilt, so the tight
   components are exactly roll, pitch and height. Without a mount the variables are camera poses
   and there is no prior.
5. **Output**: the current frame's pose is the optimised pose of its keyframe composed with the
   front-end motion since that keyframe. :meth:`PoseGraphLocalizer.trajectory` gives the whole
   run re-expressed with the final optimised keyframes (a smoothed, after-the-fact trajectory).

This is the only module that imports gtsam; the ICP comes from :mod:`localizers.open3d_common`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from localizers.base import (
    NO_FLOOR_PRIOR,
    REGISTRY,
    ConfigError,
    Estimate,
    LocalizerConfig,
    RegistrationFailed,
    Status,
    TrackingLocalizer,
)
from logogeo.lie import SE3
from logogeo.lie.matrix import flatten, orthonormalize, rigid_inverse, rotation_angle

__all__ = ["PoseGraphConfig", "PoseGraphLocalizer"]


@dataclass
class PoseGraphConfig(LocalizerConfig):
    """Pose-graph options.

    Attributes:
        front_end: registry name of the odometry front-end. "open3d-rgbd".
        front_end_config: config dict of the front-end (``estimate_mount`` is forced off). {}.
        keyframe_translation, keyframe_rotation: keyframe spacing, metres / radians. 0.1, 0.2.
        odometry_sigma_translation, odometry_sigma_rotation: std of an odometry edge, metres /
            radians per edge. 0.01, 0.01.
        loop_distance, loop_angle: loop candidate gates on the estimated poses. 1.0 m, 0.8 rad.
        loop_min_gap: minimum keyframe index gap of a loop. 15.
        loop_max_candidates: candidates verified per new keyframe (nearest first). 2.
        loop_cooldown: after an accepted loop, skip the loop search for this many keyframes
            (bounds the ICP cost while revisiting a place). 3.
        loop_voxel: voxel size of the keyframe clouds, metres. 0.04.
        loop_icp_distances: ICP correspondence distances, coarse to fine, metres. (0.2, 0.06).
        loop_min_fitness: minimum ICP fitness (fraction of points with a match at the finest
            distance). 0.4.
        loop_max_rmse: maximum ICP inlier RMSE, metres. 0.025.
        loop_max_correction_translation, loop_max_correction_rotation: maximum change ICP may
            make to the estimated relative pose, metres / radians. 0.5, 0.5.
        loop_sigma_translation, loop_sigma_rotation: std of a loop factor. 0.02 m, 0.02 rad.
        loop_huber: Huber threshold of loop factors (on the whitened error). 1.345.
        planar_prior: add the planar chassis prior when a mount is known. True.
        planar_sigma_z, planar_sigma_roll_pitch: its tight sigmas, metres / radians. 0.01, 0.01.
        cloud_stride: pixel stride of the keyframe clouds. 0 = automatic (width // 80). 0.
        cloud_depth_max: depth cut of the keyframe clouds, metres. 4.0.
        keyframe_edges: besides the edge to the previous keyframe, register each new keyframe to
            this many earlier ones (k-2, k-3, ...) with the front end's own RGB-D registration
            (``open3d-rgbd``; ICP on the depth clouds for another front end), started at the
            front-end estimate, and add the result as a factor when its fitness is at least
            ``keyframe_edge_min_fitness`` and it moved less than ``loop_max_correction_*``. 0.
        keyframe_edge_sigma_translation, keyframe_edge_sigma_rotation: std of those edges. 0.01, 0.01.
        keyframe_edge_min_fitness: see ``keyframe_edges``. 0.5.
        loop_appearance: also take loop candidates by appearance (:mod:`localizers.loop_closure`:
            ORB matches, at least ``loop_min_matches``, the ``loop_max_candidates`` best), whatever
            the estimated poses say; the relative pose comes from 3D-3D RANSAC on the matched
            points (at least ``loop_min_inliers`` within ``loop_ransac_threshold`` metres), then the
            same ICP check as a proximity candidate (without the ``loop_max_correction_*`` gate,
            which measures the estimate's drift). False.
        loop_orb_features, loop_min_matches, loop_min_inliers, loop_ransac_threshold: 500, 40, 25, 0.03.
        relinearize_threshold: iSAM2 relinearisation threshold. 0.01.
        extra_iterations: extra iSAM2 updates after a loop closure. 2.

    Hand-held platform defaults: no floor prior (:data:`~localizers.base.NO_FLOOR_PRIOR`, so no
    planar prior either) and the front-end's own platform defaults in ``front_end_config``.
    """

    HAND_HELD: ClassVar[dict[str, Any]] = NO_FLOOR_PRIOR

    front_end: str = "open3d-rgbd"
    front_end_config: dict[str, Any] = field(default_factory=dict)
    keyframe_translation: float = 0.1
    keyframe_rotation: float = 0.2
    odometry_sigma_translation: float = 0.01
    odometry_sigma_rotation: float = 0.01
    loop_distance: float = 1.0
    loop_angle: float = 0.8
    loop_min_gap: int = 15
    loop_max_candidates: int = 2
    loop_cooldown: int = 3
    loop_voxel: float = 0.04
    loop_icp_distances: tuple[float, ...] = (0.2, 0.06)
    loop_min_fitness: float = 0.4
    loop_max_rmse: float = 0.025
    loop_max_correction_translation: float = 0.5
    loop_max_correction_rotation: float = 0.5
    loop_sigma_translation: float = 0.02
    loop_sigma_rotation: float = 0.02
    loop_huber: float = 1.345
    planar_prior: bool = True
    planar_sigma_z: float = 0.01
    planar_sigma_roll_pitch: float = 0.01
    cloud_stride: int = 0
    cloud_depth_max: float = 4.0
    keyframe_edges: int = 0
    keyframe_edge_sigma_translation: float = 0.01
    keyframe_edge_sigma_rotation: float = 0.01
    keyframe_edge_min_fitness: float = 0.5
    loop_appearance: bool = False
    loop_orb_features: int = 500
    loop_min_matches: int = 40
    loop_min_inliers: int = 25
    loop_ransac_threshold: float = 0.03
    relinearize_threshold: float = 0.01
    extra_iterations: int = 2
    max_step_translation: float = 1e9  # the front-end applies its own jump checks
    max_step_rotation: float = 1e9
    planar: bool = False  # the graph has its planar prior; the front-end has its own ``planar``

    @classmethod
    def platform_defaults(cls, platform: str | None, given: dict[str, Any] | None = None) -> dict[str, Any]:
        """This class's platform defaults, and the front-end's (for the front end ``given`` names)
        as ``front_end_config``."""
        given = given or {}
        out = super().platform_defaults(platform, given)
        try:
            fe = REGISTRY.config_class(given.get("front_end", cls.front_end))
        except Exception:  # an unknown front end: the config check names it
            return out
        fe_defaults = fe.platform_defaults(platform, given.get("front_end_config") or {})
        if fe_defaults:
            out["front_end_config"] = fe_defaults
        return out

    def validate(self) -> None:
        super().validate()
        if self.front_end == "pose-graph":
            raise ConfigError("front_end cannot be 'pose-graph'")
        if self.keyframe_translation <= 0 and self.keyframe_rotation <= 0:
            raise ConfigError("need keyframe_translation > 0 or keyframe_rotation > 0")
        if not self.loop_icp_distances:
            raise ConfigError("loop_icp_distances must not be empty")


class PoseGraphLocalizer(TrackingLocalizer):
    """Front-end odometry + keyframe pose graph (GTSAM iSAM2) with verified loop closures."""

    name = "pose-graph"
    Config = PoseGraphConfig

    def __init__(self, config: Any = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        fe_cfg = dict(self.config.front_end_config)
        fe_cfg["estimate_mount"] = False
        self._fe = REGISTRY.create(self.config.front_end, fe_cfg)  # checks the front-end config early

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        import gtsam

        self._gtsam = gtsam
        c = self.config
        self._fe.reset(self.camera, self.mount)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(c.relinearize_threshold)
        params.relinearizeSkip = 1
        self._isam = gtsam.ISAM2(params)

        def sig(r: float, t: float) -> Any:
            return gtsam.noiseModel.Diagonal.Sigmas(np.array([r, r, r, t, t, t], dtype=float))

        self._odo_noise = sig(c.odometry_sigma_rotation, c.odometry_sigma_translation)
        self._loop_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(c.loop_huber),
            sig(c.loop_sigma_rotation, c.loop_sigma_translation),
        )
        self._prior_noise = sig(1e-6, 1e-6)
        self._kfe_noise = sig(c.keyframe_edge_sigma_rotation, c.keyframe_edge_sigma_translation)
        self._fe_img: list[Any] = []  # front-end images of the last keyframes (keyframe_edges)
        self._places: Any = None
        if c.loop_appearance:
            from localizers.loop_closure import OrbPlaces

            self._places = OrbPlaces(self.camera, c.loop_orb_features, depth_max=c.cloud_depth_max)
        rp, z = c.planar_sigma_roll_pitch, c.planar_sigma_z
        self._planar_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([rp, rp, 1e3, 1e3, 1e3, z]))
        self._stride = c.cloud_stride or max(1, self.camera.width // 80)
        self._kf_C: list[np.ndarray] = []  # front-end camera pose of each keyframe (fe odom)
        self._kf_X: list[np.ndarray] = []  # current optimised X of each keyframe
        self._kf_cloud: list[Any] = []
        self._loops: list[tuple[int, int]] = []
        self._n_kf_edges = 0
        self._frames: list[tuple[int, np.ndarray]] = []  # (keyframe, T_kfcam_cam) per frame
        self._fed: Any = None
        self._last_info: dict[str, Any] = {}

    @property
    def _planar(self) -> bool:
        if self.mount_estimated and not self.config.planar_with_estimated_mount:
            return False  # see LocalizerConfig.planar_with_estimated_mount
        return self.mount is not None and self.config.planar_prior

    def _T_cam_x(self) -> np.ndarray:
        """Variable frame in the camera frame: the chassis with a planar prior, else the camera."""
        return self.T_cam_base if self._planar else np.eye(4)

    def _x_from_cam(self, T_world_cam: np.ndarray) -> np.ndarray:
        return T_world_cam @ self._T_cam_x()

    def _cam_from_x(self, X: np.ndarray) -> np.ndarray:
        return X @ rigid_inverse(self._T_cam_x())

    # ------------------------------------------------------------------ front-end
    def _front_end(self, frame: Any) -> np.ndarray:
        """The front-end's camera pose in its odom frame (its first camera frame)."""
        self._fed = frame
        est = self._fe.update(frame)
        self._fe_status = est.status
        if est.status is Status.LOST:
            raise RegistrationFailed(f"front-end lost: {est.info.get('reason', '')}")
        return rigid_inverse(self._fe.T_world_odom) @ est.T_world_cam.as_matrix()

    def _on_lost(self, frame: Any, predicted: np.ndarray) -> None:
        if self._fed is not frame:  # a bad frame never reached _track: keep the front-end in step
            self._fed = frame
            self._fe.update(frame)

    # ------------------------------------------------------------------ keyframes
    def _cloud(self, depth: np.ndarray) -> Any:
        from localizers.open3d_common import make_cloud

        s = self._stride
        pts, valid = self.camera.unproject(depth, min_depth=0.1, max_depth=self.config.cloud_depth_max)
        pts, valid = pts[::s, ::s], valid[::s, ::s]
        return make_cloud(pts[valid], self.config.loop_voxel)

    def _add_keyframe(self, C: np.ndarray, depth: np.ndarray) -> None:
        gtsam = self._gtsam
        k = len(self._kf_C)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if k == 0:
            X = self._x_from_cam(self.T_world_odom @ C)
            graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(X), self._prior_noise))
        else:
            T_x = self._T_cam_x()
            Z = rigid_inverse(T_x) @ rigid_inverse(self._kf_C[-1]) @ C @ T_x
            Z = orthonormalize(Z)
            X = orthonormalize(self._kf_X[-1] @ Z)
            graph.add(gtsam.BetweenFactorPose3(k - 1, k, gtsam.Pose3(Z), self._odo_noise))
        if self._planar:  # M_k: the chassis pose projected onto z = roll = pitch = 0
            graph.add(gtsam.PriorFactorPose3(k, gtsam.Pose3(flatten(X)), self._planar_noise))
        values.insert(k, gtsam.Pose3(X))
        self._kf_C.append(C)
        self._kf_X.append(X)
        self._kf_cloud.append(self._cloud(depth) if depth is not None else None)
        if self._places is not None:
            self._places.add(getattr(self._fed, "rgb", None), depth)
        self._keyframe_edges(k, depth, graph)
        n_loops = self._close_loops(k, graph)
        self._isam.update(graph, values)
        for _ in range(self.config.extra_iterations if n_loops else 0):
            self._isam.update()
        est = self._isam.calculateEstimate()
        self._kf_X = [est.atPose3(i).matrix() for i in range(k + 1)]
        self._last_info["loops_added"] = n_loops

    def _keyframe_edges(self, k: int, depth: np.ndarray | None, graph: Any) -> None:
        """Factors from keyframe ``k`` to ``k-2 ... k-1-keyframe_edges`` (see the config)."""
        from localizers.open3d_common import icp

        c = self.config
        if c.keyframe_edges <= 0:
            return
        reg = getattr(self._fe, "register", None) if hasattr(self._fe, "_image") else None
        img = self._fe._image(self._fed, depth) if reg is not None and depth is not None else None
        self._fe_img.append(img)
        del self._fe_img[: -(c.keyframe_edges + 2)]
        T_x = self._T_cam_x()
        n_kf = len(self._fe_img)
        for back in range(2, min(c.keyframe_edges + 1, k) + 1):  # nothing for k < 2
            j = k - back
            init = rigid_inverse(self._kf_C[j]) @ self._kf_C[k]
            if img is not None and n_kf - 1 - back >= 0 and self._fe_img[n_kf - 1 - back] is not None:
                T, fit, _ = reg(img, self._fe_img[n_kf - 1 - back], init)
            elif self._kf_cloud[k] is not None and self._kf_cloud[j] is not None:
                T, fit, _ = icp(self._kf_cloud[k], self._kf_cloud[j], init, c.loop_icp_distances[-1])
            else:
                continue
            corr = rigid_inverse(init) @ T
            if not (np.isfinite(T).all() and fit >= c.keyframe_edge_min_fitness
                    and np.linalg.norm(corr[:3, 3]) <= c.loop_max_correction_translation
                    and rotation_angle(corr) <= c.loop_max_correction_rotation):
                continue
            Z = orthonormalize(rigid_inverse(T_x) @ orthonormalize(T) @ T_x)
            graph.add(self._gtsam.BetweenFactorPose3(j, k, self._gtsam.Pose3(Z), self._kfe_noise))
            self._n_kf_edges += 1

    def _close_loops(self, k: int, graph: Any) -> int:
        from localizers.open3d_common import cloud_size, icp

        c = self.config
        if k < c.loop_min_gap or self._kf_cloud[k] is None or cloud_size(self._kf_cloud[k]) < 50:
            return 0
        if self._loops and k - self._loops[-1][1] <= c.loop_cooldown:
            return 0
        Ck = self._cam_from_x(self._kf_X[k])
        cands = []
        for j in range(k - c.loop_min_gap + 1):
            if self._kf_cloud[j] is None:
                continue
            Cj = self._cam_from_x(self._kf_X[j])
            rel = rigid_inverse(Cj) @ Ck
            d, a = float(np.linalg.norm(Ck[:3, 3] - Cj[:3, 3])), float(rotation_angle(rel))
            if d <= c.loop_distance and a <= c.loop_angle:
                cands.append((d + 0.3 * a, j, rel))
        cands.sort(key=lambda t: t[0])
        tries = [(j, rel, False) for _, j, rel in cands[: c.loop_max_candidates]]
        tries += self._appearance_candidates(k, {j for j, _, _ in tries})
        added = 0
        T_x = self._T_cam_x()
        for j, rel, by_appearance in tries:
            T = rel
            fit = rmse = math.nan
            for dist in c.loop_icp_distances:
                T, fit, rmse = icp(self._kf_cloud[k], self._kf_cloud[j], T, dist)
            corr = rigid_inverse(rel) @ T
            ok = fit >= c.loop_min_fitness and rmse <= c.loop_max_rmse and (by_appearance or (
                np.linalg.norm(corr[:3, 3]) <= c.loop_max_correction_translation
                and rotation_angle(corr) <= c.loop_max_correction_rotation))
            if not ok:
                continue
            Z = orthonormalize(rigid_inverse(T_x) @ T @ T_x)
            graph.add(self._gtsam.BetweenFactorPose3(j, k, self._gtsam.Pose3(Z), self._loop_noise))
            self._loops.append((j, k))
            added += 1
        return added

    def _appearance_candidates(self, k: int, skip: set[int]) -> list[tuple[int, np.ndarray, bool]]:
        """ORB loop candidates of keyframe ``k`` with their RANSAC ``T_j_k`` (``loop_appearance``)."""
        c = self.config
        if self._places is None:
            return []
        out = []
        for j, m in self._places.candidates(k, c.loop_min_gap, c.loop_min_matches, c.loop_max_candidates + len(skip)):
            if j in skip or self._kf_cloud[j] is None:
                continue
            T, n_in = self._places.relative_pose(k, j, m, c.loop_ransac_threshold)
            if n_in >= c.loop_min_inliers:
                out.append((j, T, True))
            if len(out) >= c.loop_max_candidates:
                break
        return out

    # ------------------------------------------------------------------ tracking hooks
    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        if self._fe.mount is not self.mount:  # the mount was just estimated: restart the front-end
            self._fe.reset(self.camera, self.mount)
            self._fe.mount_estimated = self.mount_estimated  # estimated, not given: no planar rule
        C = self._front_end(frame)
        self._add_keyframe(C, depth)

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        self._last_info = {}
        C = self._front_end(frame)
        rel = rigid_inverse(self._kf_C[-1]) @ C
        c = self.config
        if (c.keyframe_translation > 0 and np.linalg.norm(rel[:3, 3]) > c.keyframe_translation) or (
            c.keyframe_rotation > 0 and rotation_angle(rel) > c.keyframe_rotation
        ):
            self._add_keyframe(C, depth)
            rel = np.eye(4)
        T_world_cam = self._cam_from_x(self._kf_X[-1]) @ rel
        return rigid_inverse(self.T_world_odom) @ T_world_cam

    def update(self, frame: Any) -> Estimate:
        est = super().update(frame)
        if self._kf_X:
            T_kf = self._cam_from_x(self._kf_X[-1])
            self._frames.append((len(self._kf_X) - 1, rigid_inverse(T_kf) @ est.T_world_cam.as_matrix()))
        else:
            self._frames.append((-1, est.T_world_cam.as_matrix()))
        return est

    def _info(self) -> dict[str, Any]:
        return {**self._last_info, "keyframes": len(self._kf_X), "loops": len(self._loops),
                "keyframe_edges": self._n_kf_edges}

    # ------------------------------------------------------------------ results
    @property
    def loops(self) -> list[tuple[int, int]]:
        """Accepted loop closures as (old keyframe, new keyframe) pairs."""
        return list(self._loops)

    @property
    def num_keyframes(self) -> int:
        return len(self._kf_X)

    def keyframe_poses(self) -> Any:
        """Optimised keyframe camera poses ``T_world_cam`` (an SE3 batch)."""
        return SE3.stack([SE3.from_matrix(self._cam_from_x(X), project=True) for X in self._kf_X])

    def trajectory(self) -> Any:
        """Every frame so far, re-expressed with the final optimised keyframes (an SE3 batch).

        Frame ``i`` is ``T_world_kf(i) @ T_kf_cam_i`` with the *current* keyframe estimate, so
        loop closures found later also correct earlier frames (the online estimates cannot).
        """
        out = []
        for kf, rel in self._frames:
            base = self._cam_from_x(self._kf_X[kf]) if kf >= 0 else np.eye(4)
            out.append(SE3.from_matrix(base @ rel, project=True))
        return SE3.stack(out)
