"""The compiled sensor kernels (logogeo.sim.sensor_kernels) give the numpy form's numbers, bit for bit.

Each kernel is checked against the numpy function it replaces, on random images with holes, edges and
border cases, and the whole :meth:`SensorModel.apply` on rendered episodes of both families: every frame's
colour and depth equal, so turning the kernels on or off never changes a figure.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from logogeo.sim import sensor_kernels as K  # noqa: E402
from logogeo.sim.image_motion import warp, warp_mean  # noqa: E402
from logogeo.sim.sensor import PROFILES, SensorModel, _grazing_cos, edge_mask, projector_shadow  # noqa: E402


def _depth(rng: np.random.Generator, H: int = 37, W: int = 53) -> np.ndarray:
    """Blocky depth (planes at several depths, so edges and shadows occur) with holes."""
    z = np.repeat(np.repeat(rng.uniform(0.3, 5.0, (H // 4 + 1, W // 4 + 1)), 4, 0), 4, 1)[:H, :W]
    z = z + rng.normal(0, 0.01, (H, W))
    z[rng.random((H, W)) < 0.1] = 0.0
    return z


@pytest.mark.parametrize("seed", range(4))
def test_each_kernel_equals_its_numpy_form(seed: int) -> None:
    rng = np.random.default_rng(seed)
    z = _depth(rng)
    H, W = z.shape
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    flow = rng.normal(0, 4, (H, W, 2))  # large enough to clamp at the borders
    offs = [np.linspace(-0.6, 0.6, H) + o for o in np.linspace(-0.3, 0.3, 5)]
    assert np.array_equal(K.warp_mean(img, flow, np.stack(offs)), warp_mean(img, flow, offs))
    assert np.array_equal(K.warp_nearest(z, flow, offs[1]), warp(z, flow, offs[1], nearest=True))
    e1, o1 = K.edge_mask(z, 0.05)
    e2, o2 = edge_mask(z, 0.05)
    assert e1.any() and np.array_equal(e1, e2) and np.array_equal(o1, o2)
    fx = 140.0
    s1, s2 = K.projector_shadow(z, fx * 0.075), projector_shadow(z, fx, 0.075)
    assert s2.any() and np.array_equal(s1, s2)
    assert np.array_equal(K.grazing_cos(z, fx), _grazing_cos(z, fx))
    valid = z > 0
    nu, nv, s = rng.standard_normal(z.shape), rng.standard_normal(z.shape), 3.0
    v, u = np.mgrid[0:H, 0:W]
    uu = np.clip(np.rint(u + nu * s), 0, W - 1).astype(int)
    vv = np.clip(np.rint(v + nv * s), 0, H - 1).astype(int)
    zk, vk = K.lateral_gather(z, valid, nu, nv, s)
    assert np.array_equal(zk, z[vv, uu]) and np.array_equal(vk, valid[vv, uu])
    col = rng.uniform(-20, 275, (H, W, 3))  # beyond both ends of the range, so the clamp is exercised
    noise = rng.standard_normal(col.shape)
    ref = np.clip(np.rint(col + noise * 2.0), 0, 255).astype(np.uint8)
    assert np.array_equal(K.rgb_out(col, noise, 2.0), ref)


def test_sensor_model_images_are_the_same_with_and_without_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("mujoco")
    from logogeo.camera import PinholeCamera
    from logogeo.sim import World, make_scene, navigation_grid, sample_episode
    from logogeo.sim.config import FOV_Y_DEG

    cam = PinholeCamera.from_fov(80, 60, math.radians(FOV_Y_DEG))
    for family in ("home", "commercial"):
        scene = make_scene(family, 1)
        world = World(scene, camera=cam)
        poses = sample_episode(navigation_grid(scene), np.random.default_rng(1)).poses[:25]
        frames = []
        for p in poses:
            world.set_pose(p)
            rgb, depth = world.render()
            frames.append((rgb, depth, world.T_world_cam_mujoco()))
        world.close()
        out = {}
        for on in (False, True):
            monkeypatch.setattr(K, "ENABLED", on)
            model, rng = SensorModel(PROFILES["kinect-v1"], cam, 10.0), np.random.default_rng(7)
            out[on] = [model.apply(r, d, T, rng) for r, d, T in frames]
        for (r0, d0), (r1, d1) in zip(out[False], out[True]):
            assert np.array_equal(r0, r1) and np.array_equal(d0, d1)
        assert any((d > 0).mean() < 1 for _, d in out[True])  # the model did drop pixels
