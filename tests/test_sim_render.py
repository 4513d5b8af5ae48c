"""Rendering tests of the embedded world: intrinsics against geometry, determinism, sequences on disk."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from logogeo.camera import PinholeCamera  # noqa: E402
from logogeo.mount import CameraMount  # noqa: E402
from logogeo.sim import NoiseSpec, World, generate, make_scene, navigation_grid  # noqa: E402
from logogeo.sim.scene import Primitive, Scene  # noqa: E402

W, H = 64, 48


def _wall_scene(distance: float = 2.0) -> Scene:
    """A floor, a ceiling and one big wall whose face is the plane x = distance."""
    base = make_scene("home", 0)
    wall = Primitive("box", (distance + 0.1, 0.0, 1.5), (0.1, 4.0, 1.5), 0.0, 0, "wall")
    return Scene("home", 0, base.options, "test", (-1.0, -4.0, distance + 0.2, 4.0), 3.0, [wall], base.textures,
                 [base.materials[0], base.materials[-2], base.materials[-1]], base.lights)


def _world_points(world: World, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pts, valid = world.camera.unproject(depth)
    T = world.T_world_cam.as_matrix()
    return pts @ T[:3, :3].T + T[:3, 3], valid


def test_intrinsics_are_exact() -> None:
    cam = PinholeCamera.from_fov(W, H, math.radians(50.0))
    with World(_wall_scene(), camera=cam) as w:
        m = w.model
        assert abs(m.cam_fovy[0] - 50.0) < 1e-9
        assert cam.fy == pytest.approx((H / 2) / math.tan(math.radians(25.0)))
        assert cam.cx == (W - 1) / 2 and cam.cy == (H - 1) / 2


@pytest.mark.parametrize("pitch_deg", [0.0, 25.0])
def test_depth_unprojects_onto_wall_and_floor_to_1mm(pitch_deg: float) -> None:
    d = 2.0
    mount = CameraMount(height=0.7, pitch=math.radians(pitch_deg))
    with World(_wall_scene(d), mount=mount, width=W, height=H) as w:
        w.set_pose(np.array([0.0, 0.0, 0.0]))
        rgb, depth = w.render()
        assert rgb.shape == (H, W, 3) and depth.dtype == np.float32
        assert (depth > 0).all()  # everything is hit: wall, floor
        P, valid = _world_points(w, depth)
        on_wall = P[..., 2] > 0.02
        on_floor = P[..., 0] < d - 0.02
        assert on_wall.sum() > 100 and on_floor.sum() > 100
        # every pixel lies on the wall plane or on the floor plane, to 1 mm
        err = np.minimum(np.abs(P[..., 0] - d), np.abs(P[..., 2]))
        assert err.max() < 1e-3, err.max()
        # the camera sits where the mount says, and MuJoCo agrees with the SE3 composition
        np.testing.assert_allclose(w.T_world_cam.as_matrix(), w.T_world_cam_mujoco(), atol=1e-9)
        np.testing.assert_allclose(w.T_world_cam.translation, [0.0, 0.0, 0.7], atol=1e-12)


def test_near_plane_does_not_clip_close_objects() -> None:
    with World(_wall_scene(0.35), mount=CameraMount(0.7, 0.0), width=W, height=H) as w:
        w.set_pose(np.array([0.0, 0.0, 0.0]))
        _, depth = w.render()
        centre = depth[H // 2 - 2:H // 2 + 2, W // 2 - 2:W // 2 + 2]
        np.testing.assert_allclose(centre, 0.35, atol=1e-3)


def test_depth_matches_ray_casting_in_generated_scene() -> None:
    scene = make_scene("home", 3)
    grid = navigation_grid(scene)
    rng = np.random.default_rng(1)
    free = np.argwhere(grid.free)
    with World(scene, mount=CameraMount(0.9, math.radians(15.0)), width=40, height=30) as w:
        body = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        geomid = np.zeros(1, dtype=np.int32)
        for _ in range(2):
            iy, ix = free[rng.integers(len(free))]
            xy = grid.cell_to_world(np.array([ix, iy]))
            w.set_pose(np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)]))
            _, depth = w.render()
            T = w.T_world_cam.as_matrix()
            cam = w.camera
            ray = np.zeros((cam.height, cam.width))
            for v in range(cam.height):
                for u in range(cam.width):
                    dirc = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
                    # vec has unit z in the camera frame, so the ray distance is the depth
                    ray[v, u] = mujoco.mj_ray(w.model, w.data, T[:3, 3], T[:3, :3] @ dirc, None, 1, body, geomid)
            hit = ray > 0
            assert ((depth > 0) == hit).mean() > 0.99
            err = np.abs(depth - ray)[hit]
            assert np.mean(err < 1e-3) > 0.95 and np.median(err) < 1e-4
            # away from depth edges (where a pixel centre may fall on either side) it agrees to 1 mm everywhere:
            # "smooth" = locally planar: the inverse ray-cast depth (affine in u, v on a plane) has small second
            # differences both ways
            r = np.where(hit, 1.0 / np.where(hit, ray, 1.0), np.nan)
            smooth = np.zeros_like(hit)
            d2x = np.abs(r[1:-1, 2:] + r[1:-1, :-2] - 2 * r[1:-1, 1:-1])
            d2y = np.abs(r[2:, 1:-1] + r[:-2, 1:-1] - 2 * r[1:-1, 1:-1])
            smooth[1:-1, 1:-1] = (d2x < 2e-3) & (d2y < 2e-3)
            assert smooth.mean() > 0.5
            assert np.abs(depth[smooth] - ray[smooth]).max() < 1e-3


def test_rendering_is_deterministic() -> None:
    scene = make_scene("commercial", 2)
    assert scene.mjcf == make_scene("commercial", 2).mjcf
    ep_pose = None
    grid = navigation_grid(scene)
    iy, ix = np.argwhere(grid.free)[1000]
    ep_pose = np.array([*grid.cell_to_world(np.array([ix, iy])), 0.7])
    out = []
    for _ in range(2):
        with World(make_scene("commercial", 2), width=W, height=H) as w:
            w.set_pose(ep_pose)
            out.append(w.render())
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    assert out[0][0].std() > 5  # textured, not a flat colour


def test_noise_changes_images_reproducibly() -> None:
    scene = _wall_scene()
    imgs = []
    for seed in (0, 0, 1):
        with World(scene, width=W, height=H, noise=NoiseSpec(depth_dropout=0.05), seed=seed) as w:
            imgs.append(w.render())
    with World(scene, width=W, height=H) as w:
        clean = w.render()
    np.testing.assert_array_equal(imgs[0][1], imgs[1][1])
    assert not np.array_equal(imgs[0][1], imgs[2][1])
    assert (imgs[0][1] == 0).mean() > 0.02
    ok = imgs[0][1] > 0
    assert 0 < np.abs(imgs[0][1][ok] - clean[1][ok]).mean() < 0.02
    assert not np.array_equal(imgs[0][0], clean[0])


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("seq")
    a = generate(out / "a", family="home", scenes=1, episodes=1, seed=3, width=W, height=H, max_frames=8,
                 progress=False, sensor="clean")
    b = generate(out / "b", family="home", scenes=1, episodes=1, seed=3, width=W, height=H, max_frames=8,
                 progress=False, sensor="clean")
    c = generate(out / "c", family="commercial", scenes=1, episodes=1, seed=4, width=W, height=H, max_frames=6,
                 progress=False, loop=True, noise=True)
    return [a[0], b[0], c[0]]


def test_generated_sequences_are_byte_identical(generated: list[Path]) -> None:
    a, b, _ = generated
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.suffix in (".png", ".txt", ".json")
                   and p.name not in ("contact_sheet.png", "map.png"))
    assert len(files) >= 2 * 8 + 4
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_generated_sequence_reads_back(generated: list[Path]) -> None:
    from logogeo.io import read_sequence

    for path in (generated[0], generated[2]):
        seq = read_sequence(path)
        meta = seq.meta
        assert (path / "contact_sheet.png").stat().st_size > 1000 and (path / "map.png").stat().st_size > 1000
        assert seq.camera.width == W and seq.camera.height == H
        assert seq.camera.fy == pytest.approx((H / 2) / math.tan(math.radians(58.0) / 2))
        assert seq.mount is not None and 0.25 <= seq.mount.height <= 1.25
        assert 0.0 <= seq.mount.pitch <= math.radians(30.0)
        n = len(seq)
        assert n in (6, 8)
        poses = np.asarray(meta["chassis_poses"])
        assert poses.shape == (n, 3)
        assert np.asarray(meta["odometry"]).shape == (n - 1, 3)
        assert np.asarray(meta["actions"]).shape == (n - 1, 3)
        # ground truth camera poses = chassis poses composed with the mount
        from logogeo.lie import SE2

        gt = seq.groundtruth
        assert gt is not None and len(gt) == n
        T = seq.mount.camera_from_base(SE2.from_xytheta(poses[:, 0], poses[:, 1], poses[:, 2]))
        np.testing.assert_allclose(gt.poses.as_matrix(), T.as_matrix(), atol=1e-5)
        # the sidecar holds what is needed to rebuild the world
        sc = meta["scene"]
        rebuilt = make_scene(sc["family"], sc["seed"], **sc["options"])
        assert rebuilt.mjcf == sc["mjcf"]
        assert meta["scene_family"] == sc["family"] and meta["seed"] == sc["seed"]
        # the first frame's depth agrees with a fresh render (to the 0.2 mm PNG quantisation)
        f0 = seq[0]
        assert f0.depth.shape == (H, W) and f0.rgb.dtype == np.uint8
        if meta["noise"] is None and meta["sensor"]["name"] == "clean":
            with World(rebuilt, mount=seq.mount, camera=seq.camera) as w:
                w.set_pose(poses[0])
                rgb, depth = w.render()
            np.testing.assert_array_equal(f0.rgb, rgb)
            np.testing.assert_allclose(f0.depth, depth, atol=1.01 / 5000)
    side = json.loads((generated[2] / "logogeo.json").read_text())
    assert side["extras"]["episode"]["kind"] == "loop"
