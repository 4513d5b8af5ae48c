"""Tests of the localizers package: registry, configs, world frame, LOST/RECOVERED, mount
estimation, every localizer on a synthetic sequence, and the pose graph closing a loop.

The synthetic sequences are rendered analytically (ray casting a textured room with boxes), so
they need neither data files nor MuJoCo. Tests on 7-Scenes are marked ``data`` and skip with a
message where ``../shared/data`` (or ``$LOGOGEO_SHARED_DATA``) is absent.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import localizers
from localizers import ConfigError, Estimate, Localizer, Status
from logogeo.camera import PinholeCamera
from logogeo.io import RGBDFrame
from logogeo.lie import SE3
from logogeo.mount import CameraMount

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("LOGOGEO_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
SEVEN = SHARED / "7scenes_500"

HAS_O3D = "open3d-rgbd" in localizers.available()
HAS_KISS = "kiss-icp" in localizers.available()
HAS_PG = "pose-graph" in localizers.available()
needs_o3d = pytest.mark.skipif(not HAS_O3D, reason="open3d not installed")
needs_kiss = pytest.mark.skipif(not HAS_KISS, reason="kiss-icp not installed")
needs_pg = pytest.mark.skipif(not HAS_PG, reason="gtsam/open3d not installed")


# ------------------------------------------------------------------------------ synthetic world
CAM = PinholeCamera.from_fov(160, 120, math.radians(58.0))  # the embedded world's camera
MOUNT = CameraMount(0.5, 0.2)
ROOM = (np.array([-2.5, -2.5, 0.0]), np.array([2.5, 2.5, 2.5]))
BOXES = [
    (np.array([1.5, -0.6, 0.0]), np.array([2.0, 0.2, 1.0])),
    (np.array([-2.0, 0.9, 0.0]), np.array([-1.5, 1.6, 0.6])),
    (np.array([0.2, 1.7, 0.0]), np.array([0.6, 2.1, 2.5])),
    (np.array([-0.6, -2.1, 0.0]), np.array([0.4, -1.7, 0.8])),
]


def _texture(p: np.ndarray) -> np.ndarray:
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    a = np.sin(2.1 * x + 1.3 * z) * np.cos(1.7 * y - 0.9 * z)
    b = np.sin(4.3 * x - 3.1 * y + 2.7 * z)
    c = np.cos(3.3 * y + 5.1 * z + 1.9 * x)
    g = 0.5 + 0.25 * a + 0.15 * b + 0.1 * c
    rgb = np.stack([g, 0.8 * g + 0.2 * (0.5 + 0.5 * b), 0.7 * g + 0.3 * (0.5 + 0.5 * c)], axis=-1)
    return np.clip(rgb * 255.0, 0, 255).astype(np.uint8)


def render(T_world_cam: np.ndarray, cam: PinholeCamera = CAM) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast the room: rgb (H, W, 3) uint8 and depth (H, W) float32 metres."""
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = cam.rays_as(np.float64) @ R.T  # z_cam = 1, so the ray parameter is the depth
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        lo, hi = ROOM
        t_room = np.min(np.where(d > 0, (hi - o) * inv, (lo - o) * inv), axis=-1)
        t = t_room
        for blo, bhi in BOXES:
            t1, t2 = (blo - o) * inv, (bhi - o) * inv
            tn = np.max(np.minimum(t1, t2), axis=-1)
            tf = np.min(np.maximum(t1, t2), axis=-1)
            hit = (tn <= tf) & (tn > 1e-6)
            t = np.where(hit & (tn < t), tn, t)
    p = o + t[..., None] * d
    return _texture(p), t.astype(np.float32)


def planar_T(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:2, :2] = ((c, -s), (s, c))
    T[:2, 3] = (x, y)
    return T


ODOMETRY_NOISE = dict(odom_trans=0.03, odom_rot=0.03)
"""The wheel odometry the synthetic frames carry: the library's one wheel-noise model (seeded)."""


def wheel_odometry_of(chassis: list[np.ndarray], seed: int = 0, **noise: float) -> np.ndarray:
    """``(N, 3)`` cumulative noisy wheel-odometry poses of chassis poses (4x4), as the world writes them."""
    from logogeo.lie.matrix import planar_of, xytheta_compose
    from logogeo.sim import NoiseSpec
    from logogeo.sim.noise import noisy_odometry, relative_increments

    inc = relative_increments(np.stack([planar_of(T) for T in chassis]))
    if noise or not ODOMETRY_NOISE:
        spec = NoiseSpec(**{**dict(odom_trans=0.0, odom_rot=0.0, odom_rot_per_m=0.0), **noise})
    else:
        spec = NoiseSpec(**ODOMETRY_NOISE)
    meas = noisy_odometry(inc, np.random.default_rng(seed), spec)
    out = np.zeros((len(chassis), 3))
    for k in range(len(meas)):
        out[k + 1] = xytheta_compose(out[k], meas[k])
    return out


def make_sequence(chassis: list[np.ndarray], mount: CameraMount = MOUNT, dt: float = 0.1,
                  cam: PinholeCamera | None = None) -> list[RGBDFrame]:
    cam = cam or CAM
    frames = []
    T_base_cam = mount.T_base_cam.as_matrix()
    odo = wheel_odometry_of(chassis)
    for i, Tb in enumerate(chassis):
        Tc = Tb @ T_base_cam
        rgb, depth = render(Tc, cam)
        frames.append(RGBDFrame(i * dt, rgb, depth, cam, SE3.from_matrix(Tc, project=True), i, odometry=odo[i]))
    return frames


def arc_path(n: int, step: float = 0.04, yaw_rate: float = 0.05) -> list[np.ndarray]:
    """Forward motion with a steady turn, starting near the room centre."""
    x, y, th, out = -0.8, -0.6, 0.3, []
    for _ in range(n):
        out.append(planar_T(x, y, th))
        x += step * math.cos(th)
        y += step * math.sin(th)
        th += yaw_rate
    return out


def circle_path(n: int, radius: float = 1.0, step: float = 0.05) -> list[np.ndarray]:
    """Counter-clockwise circle about the origin, heading along the tangent."""
    out = []
    for i in range(n):
        s = i * step / radius
        out.append(planar_T(radius * math.cos(s), radius * math.sin(s), s + math.pi / 2))
    return out


@pytest.fixture(scope="module")
def arc_frames() -> list[RGBDFrame]:
    return make_sequence(arc_path(30))


@pytest.fixture(scope="module")
def loop_frames() -> list[RGBDFrame]:
    return make_sequence(circle_path(160))  # 8 m: about 1.27 laps


@dataclass
class FakeFrame:
    """A frame that RGBDFrame would refuse (NaN depth, empty images): what a sensor may deliver."""

    timestamp: float
    rgb: np.ndarray
    depth: np.ndarray
    camera: Any
    T_world_cam: Any = None
    index: int = 0


def run(loc: Any, frames: list, mount: CameraMount | None = MOUNT) -> list[Estimate]:
    loc.reset(CAM, mount)
    return [loc.update(f) for f in frames]


def ate(frames: list, ests: list[Estimate]) -> float:
    from logogeo import metrics
    from logogeo.trajectory import Trajectory

    t = np.array([f.timestamp for f in frames])
    ref = Trajectory(t, SE3.stack([f.T_world_cam for f in frames]))
    est = Trajectory(t, SE3.stack([e.T_world_cam for e in ests]))
    return float(metrics.ate(ref, est).rmse)


FAST_SPECS = [
    ("oracle", {}),
    ("dead-reckoning", {}),
    pytest.param("open3d-rgbd", {"method": "intensity"}, marks=needs_o3d),
    pytest.param("open3d-rgbd", {"method": "hybrid"}, marks=needs_o3d),
    pytest.param("open3d-rgbd", {"method": "point-to-plane"}, marks=needs_o3d),
    pytest.param("open3d-rgbd", {"method": "legacy-color"}, marks=needs_o3d),
    pytest.param("open3d-rgbd", {"method": "legacy-hybrid"}, marks=needs_o3d),
    pytest.param("kiss-icp", {}, marks=needs_kiss),
    pytest.param("pose-graph", {"front_end": "open3d-rgbd"}, marks=needs_pg),
]
# ATE bounds on the 30-frame synthetic arc (1.2 m, 87 degrees of turn); depth-only methods
# slide along the room's planes, so they get a looser bound
ATE_BOUND = {"point-to-plane": 0.2, "kiss-icp": 0.06}


# ------------------------------------------------------------------------------ registry
def test_registry_lists_and_creates() -> None:
    names = localizers.registered()
    assert {"oracle", "dead-reckoning", "open3d-rgbd", "kiss-icp", "pose-graph"} <= set(names)
    assert set(localizers.available()) <= set(names)
    for name in localizers.available():
        loc = localizers.create(name)
        assert isinstance(loc, Localizer)
        assert isinstance(loc.config, localizers.config_class(name))


def test_unknown_name_lists_registered() -> None:
    with pytest.raises(KeyError, match="registered: .*kiss-icp"):
        localizers.create("no-such-localizer")


def test_unknown_config_key_lists_valid_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown config key\(s\) 'voxel'.*valid keys: .*voxel_size"):
        localizers.create("kiss-icp" if HAS_KISS else "dead-reckoning", voxel=0.1)
    with pytest.raises(ConfigError, match="seed"):
        localizers.create("drifted", sed=1)


def test_config_type_and_value_errors() -> None:
    with pytest.raises(ConfigError, match="must be a number"):
        localizers.create("drifted", strength_pct="much")
    with pytest.raises(ConfigError, match=">= 0"):
        localizers.create("drifted", rot_deg_per_pct=-1.0)
    if HAS_O3D:
        with pytest.raises(ConfigError, match="method must be one of"):
            localizers.create("open3d-rgbd", method="magic")
        cfg = localizers.create("open3d-rgbd", iterations=[5, 3]).config
        assert cfg.iterations == (5, 3)
    if HAS_PG:
        with pytest.raises(ConfigError, match="unknown config key"):
            localizers.create("pose-graph", front_end="dead-reckoning", front_end_config={"bogus": 1})


def test_config_dataclass_and_dict_are_accepted() -> None:
    cls = localizers.config_class("drifted")
    loc = localizers.create("drifted", cls(seed=3), strength_pct=0.5)
    assert loc.config.seed == 3 and loc.config.strength_pct == 0.5
    loc = localizers.create("drifted", {"seed": 4})
    assert loc.config.seed == 4


def test_import_is_light() -> None:
    code = (
        "import sys, localizers; localizers.available(); "
        "heavy = [m for m in ('open3d', 'kiss_icp', 'gtsam', 'torch', 'mujoco') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})


# ------------------------------------------------------------------------------ world frame
def test_world_frame_with_and_without_mount(arc_frames: list) -> None:
    oracle = localizers.create("oracle")
    ests = run(oracle, arc_frames[:5], MOUNT)
    np.testing.assert_allclose(ests[0].T_world_cam.as_matrix(), MOUNT.T_base_cam.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(ests[0].planar.xytheta, 0.0, atol=1e-9)
    assert ests[0].T_world_base is not None and not ests[0].mount_estimated
    # the chassis pose in the start chassis frame is the ground-truth relative chassis motion
    gt = [f.T_world_cam.as_matrix() @ MOUNT.T_cam_base.as_matrix() for f in arc_frames[:5]]
    np.testing.assert_allclose(ests[4].T_world_base.as_matrix(), np.linalg.inv(gt[0]) @ gt[4], atol=1e-9)

    oracle = localizers.create("oracle", estimate_mount=False)
    ests = run(oracle, arc_frames[:5], None)
    np.testing.assert_allclose(ests[0].T_world_cam.as_matrix(), np.eye(4), atol=1e-12)
    assert ests[0].planar is None and ests[0].T_world_base is None and ests[0].mount is None


def test_estimate_fields(arc_frames: list) -> None:
    e = run(localizers.create("dead-reckoning"), arc_frames[:3])[-1]
    assert isinstance(e.status, Status) and e.status is Status.TRACKING and e.ok
    assert e.seconds >= 0 and e.index == 2 and e.timestamp == pytest.approx(0.2)
    assert isinstance(e.T_world_cam, SE3) and e.planar.xytheta.shape == (3,)


# ------------------------------------------------------------------------------ every localizer
@pytest.mark.parametrize(("name", "cfg"), FAST_SPECS)
def test_localizer_tracks_synthetic_sequence(name: str, cfg: dict, arc_frames: list) -> None:
    loc = localizers.create(name, **cfg)
    ests = run(loc, arc_frames)
    lost = sum(e.status is Status.LOST for e in ests)
    assert lost == 0, [e.info.get("reason") for e in ests if e.status is Status.LOST][:3]
    err = ate(arc_frames, ests)
    bound = ATE_BOUND.get(cfg.get("method", name), 0.04)
    assert err < bound, f"{name} {cfg}: ATE {err:.4f} m over {len(arc_frames)} frames"
    assert all(e.planar is not None for e in ests)


# ------------------------------------------------------------------------------ LOST / RECOVERED
def _bad_frames(frames: list) -> list:
    f = frames[10]
    zero = FakeFrame(f.timestamp, np.asarray(f.rgb), np.zeros_like(f.depth), CAM, f.T_world_cam, f.index)
    g = frames[11]
    nan = FakeFrame(g.timestamp, np.asarray(g.rgb), np.full_like(g.depth, np.nan), CAM, g.T_world_cam, g.index)
    return [*frames[:10], zero, nan, *frames[12:20]]


def _spec_name(p: Any) -> str:
    return p[0] if isinstance(p, tuple) else p.values[0]


@pytest.mark.parametrize(("name", "cfg"), [p for p in FAST_SPECS if _spec_name(p) not in ("oracle", "dead-reckoning")])
def test_lost_and_recovered_on_bad_depth(name: str, cfg: dict, arc_frames: list) -> None:
    frames = _bad_frames(arc_frames)
    ests = run(localizers.create(name, **cfg), frames)
    status = [e.status for e in ests]
    assert status[10] is Status.LOST and status[11] is Status.LOST, status
    assert status[12] is Status.RECOVERED, (status[12], ests[12].info)
    assert all(s is Status.TRACKING for s in status[13:]), status
    assert "reason" in ests[10].info
    # the LOST poses follow the constant-velocity prediction
    T9, T8 = ests[9].T_world_cam.as_matrix(), ests[8].T_world_cam.as_matrix()
    pred = T9 @ np.linalg.inv(T8) @ T9
    np.testing.assert_allclose(ests[10].T_world_cam.as_matrix(), pred, atol=1e-6)
    assert ate(frames[12:], ests[12:]) < ATE_BOUND.get(cfg.get("method", name), 0.04)


def test_lost_without_ground_truth_and_odd_frames(arc_frames: list) -> None:
    f = arc_frames[3]
    no_gt = FakeFrame(f.timestamp, np.asarray(f.rgb), np.asarray(f.depth), CAM, None, f.index)
    empty = FakeFrame(f.timestamp, np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0), np.float32), CAM, None, f.index)
    for name in ("oracle", "dead-reckoning"):
        ests = run(localizers.create(name), [*arc_frames[:3], no_gt, *arc_frames[4:8]])
        assert [e.status for e in ests[2:5]] == [Status.TRACKING, Status.LOST, Status.RECOVERED]
    if HAS_KISS:
        ests = run(localizers.create("kiss-icp"), [*arc_frames[:3], empty, *arc_frames[4:8]])
        assert [e.status for e in ests[2:5]] == [Status.TRACKING, Status.LOST, Status.RECOVERED]


@needs_o3d
def test_bad_first_frame_then_start(arc_frames: list) -> None:
    f = arc_frames[0]
    zero = FakeFrame(f.timestamp, np.asarray(f.rgb), np.zeros_like(f.depth), CAM, f.T_world_cam, 0)
    ests = run(localizers.create("open3d-rgbd", estimate_mount=False), [zero, *arc_frames[1:10]], None)
    assert ests[0].status is Status.LOST and ests[1].status is Status.RECOVERED
    np.testing.assert_allclose(ests[1].T_world_cam.as_matrix(), np.eye(4), atol=1e-12)


def test_update_before_reset_is_an_error(arc_frames: list) -> None:
    with pytest.raises(RuntimeError, match="reset"):
        localizers.create("oracle").update(arc_frames[0])


# ------------------------------------------------------------------------------ skeleton hooks
class _Scripted(localizers.TrackingLocalizer):
    """A skeleton subclass whose ``_track`` returns scripted poses and records ``_accept``."""

    name = "scripted"

    def __init__(self, poses: dict[int, np.ndarray], **cfg: Any) -> None:
        super().__init__(**cfg)
        self.poses = poses

    def _reset(self) -> None:
        self.accepted: list[tuple[int, np.ndarray]] = []

    def _start(self, frame: Any, depth: np.ndarray | None) -> None:
        pass

    def _track(self, frame: Any, depth: np.ndarray | None, guess: np.ndarray) -> np.ndarray:
        return self.poses[frame.index]

    def _accept(self, frame: Any, T_odom_cam: np.ndarray) -> None:
        self.accepted.append((frame.index, T_odom_cam.copy()))


def test_skeleton_accept_hook_gets_checked_planar_poses(arc_frames: list) -> None:
    """``_accept`` sees every pose that passed the finite, planar and jump checks, projected onto
    planar motion, and nothing of a LOST frame (this is where kiss-icp updates its map)."""
    T_base_cam, T_cam_base = MOUNT.T_base_cam.as_matrix(), MOUNT.T_cam_base.as_matrix()
    step = planar_T(0.05, 0.0, 0.02)
    lifted = np.eye(4)
    lifted[2, 3] = 0.03  # the chassis 3 cm off the ground: planar=True puts it back
    chassis = {1: step, 2: step @ step @ lifted, 3: planar_T(2.0, 0.0, 0.0), 4: step @ step @ step}
    poses = {i: np.linalg.inv(T_base_cam) @ B @ T_base_cam for i, B in chassis.items()}  # T_odom_cam
    poses[5] = np.full((4, 4), np.nan)
    loc = _Scripted(poses, max_step_translation=0.2)
    ests = run(loc, arc_frames[:6], MOUNT)
    assert [e.status for e in ests] == [Status.TRACKING, Status.TRACKING, Status.TRACKING, Status.LOST,
                                        Status.RECOVERED, Status.LOST]
    assert "jumped" in ests[3].info["reason"] and "non-finite" in ests[5].info["reason"]
    assert [i for i, _ in loc.accepted] == [1, 2, 4]
    for i, T in loc.accepted:  # the pose handed to _accept is the one the estimate reports
        np.testing.assert_allclose(T_base_cam @ T, ests[i].T_world_cam.as_matrix(), atol=1e-12)
    np.testing.assert_allclose((T_base_cam @ loc.accepted[1][1] @ T_cam_base)[2, 3], 0.0, atol=1e-12)


# ------------------------------------------------------------------------------ mount estimation
@pytest.mark.parametrize("name", ["oracle", pytest.param("open3d-rgbd", marks=needs_o3d)])
def test_mount_estimated_from_depth(name: str, arc_frames: list) -> None:
    ests = run(localizers.create(name), arc_frames[:6], None)
    e = ests[-1]
    assert e.mount_estimated and e.mount is not None
    assert e.mount.height == pytest.approx(MOUNT.height, abs=0.02)
    assert e.mount.pitch == pytest.approx(MOUNT.pitch, abs=0.02)
    assert e.planar is not None
    np.testing.assert_allclose(ests[0].planar.xytheta, 0.0, atol=1e-9)
    # the estimated chassis trajectory matches the true one (start chassis frame)
    gt = [f.T_world_cam.as_matrix() @ MOUNT.T_cam_base.as_matrix() for f in arc_frames[:6]]
    rel = np.linalg.inv(gt[0]) @ gt[5]
    np.testing.assert_allclose(e.T_world_base.as_matrix()[:2, 3], rel[:2, 3], atol=0.03)


def test_no_ground_plane_goes_on_without_mount() -> None:
    wall = np.full((CAM.height, CAM.width), 2.0, np.float32)  # a fronto-parallel wall: no floor
    rgb = np.full((CAM.height, CAM.width, 3), 128, np.uint8)
    frames = [RGBDFrame(0.1 * i, rgb, wall, CAM, SE3.identity(), i) for i in range(3)]
    ests = run(localizers.create("oracle"), frames, None)
    assert ests[-1].mount is None and not ests[-1].mount_estimated
    assert "mount_error" in ests[0].info
    assert all(e.status is Status.TRACKING for e in ests)


# ------------------------------------------------------------------------------ dead reckoning
def test_dead_reckoning_integrates_the_frames_wheel_odometry(loop_frames: list) -> None:
    """The noisy odometry on the frames drifts; exact odometry reproduces the truth; GT is never read."""
    import dataclasses

    stripped = [f.without_truth() for f in loop_frames[:60]]
    a = run(localizers.create("dead-reckoning"), stripped)
    assert ate(loop_frames[:60], a) > 1e-3
    chassis = [np.asarray(MOUNT.base_from_camera(f.T_world_cam).as_matrix()) for f in loop_frames[:60]]
    exact = wheel_odometry_of(chassis, odom_trans=0.0)
    quiet = run(localizers.create("dead-reckoning"),
                [dataclasses.replace(f, odometry=o) for f, o in zip(stripped, exact)])
    assert ate(loop_frames[:60], quiet) < 1e-9
    # planar: the chassis stays on the ground
    assert abs(a[-1].T_world_base.translation[2]) < 1e-9


def test_dead_reckoning_uses_recorded_odometry(arc_frames: list) -> None:
    frames = []
    for i, f in enumerate(arc_frames[:5]):
        odo = None if i == 0 else np.array([0.1 * i, 0.0, 0.0])  # cumulative: 0.3 m from frame 1 to 4
        frames.append(FakeFrame(f.timestamp, np.asarray(f.rgb), np.asarray(f.depth), CAM, None, i))
        frames[-1].odometry = odo  # type: ignore[attr-defined]
    ests = run(localizers.create("dead-reckoning"), frames[1:], MOUNT)
    assert ests[-1].planar.xytheta[0] == pytest.approx(0.3)


# ------------------------------------------------------------------------------ pose graph
LOOP_DR: dict[str, Any] = {}  # the front end's noise is the frames' wheel odometry (ODOMETRY_NOISE)


@needs_pg
def test_pose_graph_closes_loop_and_beats_front_end(loop_frames: list) -> None:
    fe = run(localizers.create("dead-reckoning", **LOOP_DR), loop_frames, MOUNT)
    pg = localizers.create("pose-graph", front_end="dead-reckoning", front_end_config=LOOP_DR)
    ests = run(pg, loop_frames, MOUNT)
    assert pg.loops, "no loop closure accepted"
    fe_ate, pg_ate = ate(loop_frames, fe), ate(loop_frames, ests)
    smooth = pg.trajectory()
    assert len(smooth) == len(loop_frames)
    from logogeo import metrics
    from logogeo.trajectory import Trajectory

    t = np.array([f.timestamp for f in loop_frames])
    ref = Trajectory(t, SE3.stack([f.T_world_cam for f in loop_frames]))
    smooth_ate = float(metrics.ate(ref, Trajectory(t, smooth)).rmse)
    # the smoothed trajectory (every frame on the final keyframe estimates) halves the ATE
    assert smooth_ate < 0.5 * fe_ate, (smooth_ate, fe_ate)
    # online, a loop closure makes the pose jump back (which SE3-aligned ATE does not reward):
    # the error of the current pose in the start chassis frame is what a robot needs
    G0 = np.linalg.inv(loop_frames[0].T_world_cam.as_matrix() @ MOUNT.T_cam_base.as_matrix())

    def err(e: Estimate, f: Any) -> float:
        return float(np.linalg.norm(e.T_world_cam.translation - (G0 @ f.T_world_cam.as_matrix())[:3, 3]))

    after = range(130, len(loop_frames))  # after the first loop closure
    fe_err = np.mean([err(fe[i], loop_frames[i]) for i in after])
    pg_err = np.mean([err(ests[i], loop_frames[i]) for i in after])
    assert pg_err < 0.5 * fe_err, (pg_err, fe_err)
    assert pg_ate < 1.5 * fe_ate, (pg_ate, fe_ate)
    # the planar prior keeps the chassis on the ground
    assert max(abs(e.T_world_base.translation[2]) for e in ests) < 0.05
    assert ests[-1].info["keyframes"] == pg.num_keyframes


@needs_pg
def test_pose_graph_rejects_wrong_loops(loop_frames: list) -> None:
    """With verification that nothing can pass, no loop factor is added and it equals the front-end."""
    fe = run(localizers.create("dead-reckoning", estimate_mount=False, **LOOP_DR), loop_frames[:140], MOUNT)
    pg = localizers.create("pose-graph", front_end="dead-reckoning", front_end_config=LOOP_DR,
                           loop_min_fitness=1.01, planar_prior=False, estimate_mount=False)
    ests = run(pg, loop_frames[:140], MOUNT)
    # the front end tracks (dead reckoning needs the mount), so loops were there to be proposed and rejected
    assert all(e.ok for e in fe[1:]) and all(e.ok for e in ests[1:])
    assert pg.loops == []
    np.testing.assert_allclose(ests[-1].T_world_cam.as_matrix(), fe[-1].T_world_cam.as_matrix(), atol=1e-6)


# ------------------------------------------------------------------------------ 7-Scenes
def _seven(n: int, factor: int = 4) -> tuple[Any, PinholeCamera]:
    """The first n 7-Scenes frames (a lazy generator), downscaled by an integer factor."""
    if not SEVEN.is_dir():
        pytest.skip(f"7-Scenes data not found at {SEVEN} (set LOGOGEO_SHARED_DATA)")
    from logogeo.io import read_sequence

    sys.path.insert(0, str(ROOT))
    from bench.localizers import downscale

    seq = read_sequence(SEVEN)
    cam = seq.camera.resized(seq.camera.width // factor, seq.camera.height // factor)
    return (downscale(seq[i], factor, cam) for i in range(n)), cam


@pytest.mark.data
@pytest.mark.parametrize(("name", "cfg"), [
    pytest.param("kiss-icp", {}, marks=needs_kiss),
    pytest.param("open3d-rgbd", {"method": "intensity"}, marks=needs_o3d),
    pytest.param("open3d-rgbd", {"method": "hybrid"}, marks=needs_o3d),
])
def test_seven_scenes_first_frames(name: str, cfg: dict) -> None:
    frames, cam = _seven(30)
    frames = list(frames)
    loc = localizers.create(name, estimate_mount=False, **cfg)
    loc.reset(cam, None)
    ests = [loc.update(f) for f in frames]
    assert sum(e.status is Status.LOST for e in ests) == 0
    assert ate(frames, ests) < 0.04


@pytest.mark.data
@pytest.mark.slow
@needs_o3d
def test_seven_scenes_bar_300_frames() -> None:
    """The bar: the best classical localizer reaches ATE <= 0.03 m on frames 0-299 at 640x480."""
    frames, cam = _seven(300, factor=1)
    loc = localizers.create("open3d-rgbd", method="hybrid", keyframe_translation=0.0, keyframe_rotation=0.0,
                            estimate_mount=False)
    loc.reset(cam, None)
    from logogeo import metrics
    from logogeo.trajectory import Trajectory

    gt, est = [], []
    for f in frames:  # streamed: 300 full-size frames do not fit comfortably in memory at once
        gt.append(f.T_world_cam)
        est.append(loc.update(f).T_world_cam)
    t = np.arange(len(gt), dtype=float)
    err = metrics.ate(Trajectory(t, SE3.stack(gt)), Trajectory(t, SE3.stack(est))).rmse
    assert err <= 0.03, err
