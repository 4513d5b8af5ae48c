"""Tests for logogeo.camera: PinholeCamera, unproject/project, resizing, depth conversions."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from logogeo.camera import PinholeCamera, depth_to_metres, depth_to_uint16

FAST = settings(max_examples=40, deadline=None)


@st.composite
def cameras(draw, max_size: int = 48) -> PinholeCamera:
    w = draw(st.integers(2, max_size))
    h = draw(st.integers(2, max_size))
    fx = draw(st.floats(5.0, 500.0))
    fy = draw(st.floats(5.0, 500.0))
    cx = draw(st.floats(-0.5, w - 0.5))
    cy = draw(st.floats(-0.5, h - 0.5))
    return PinholeCamera(fx, fy, cx, cy, w, h)


def _tum() -> PinholeCamera:
    return PinholeCamera(525.0, 525.0, 319.5, 239.5, 640, 480)


# ----------------------------------------------------------------------------- construction


def test_construction_and_K() -> None:
    cam = PinholeCamera(500, 510.0, 320.25, 240.75, 640, 480)
    assert isinstance(cam.fx, float) and isinstance(cam.width, int)
    np.testing.assert_array_equal(cam.K, [[500, 0, 320.25], [0, 510, 240.75], [0, 0, 1]])
    assert cam.shape == (480, 640)
    assert PinholeCamera.from_K(cam.K, 640, 480) == cam
    assert hash(cam) == hash(PinholeCamera(500.0, 510.0, 320.25, 240.75, np.int64(640), 480))
    with pytest.raises(AttributeError):
        cam.fx = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "args, exc, match",
    [
        ((-1.0, 1.0, 0.0, 0.0, 4, 4), ValueError, "fx must be positive"),
        ((1.0, 0.0, 0.0, 0.0, 4, 4), ValueError, "fy must be positive"),
        ((1.0, 1.0, float("nan"), 0.0, 4, 4), ValueError, "cx must be finite"),
        ((1.0, 1.0, 0.0, float("inf"), 4, 4), ValueError, "cy must be finite"),
        ((1.0, 1.0, 0.0, 0.0, 4.0, 4), TypeError, "width must be an int"),
        ((1.0, 1.0, 0.0, 0.0, 4, True), TypeError, "height must be an int"),
        ((1.0, 1.0, 0.0, 0.0, 0, 4), ValueError, "width must be a positive"),
        (("1", 1.0, 0.0, 0.0, 4, 4), TypeError, "fx must be a real number"),
    ],
)
def test_construction_errors(args, exc, match) -> None:
    with pytest.raises(exc, match=match):
        PinholeCamera(*args)


def test_from_K_rejects_skew() -> None:
    K = _tum().K
    K[0, 1] = 1.0
    with pytest.raises(ValueError, match="no skew"):
        PinholeCamera.from_K(K, 640, 480)


def test_from_fov() -> None:
    cam = PinholeCamera.from_fov(640, 480, math.radians(60.0))
    assert cam.fy == pytest.approx(240.0 / math.tan(math.radians(30.0)))
    assert cam.fx == cam.fy
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    assert cam.fovy == pytest.approx(math.radians(60.0))
    cam2 = PinholeCamera.from_fov(640, 480, math.radians(60.0), fovx=math.radians(90.0))
    assert cam2.fx == pytest.approx(320.0)
    assert cam2.fovx == pytest.approx(math.radians(90.0))
    with pytest.raises(ValueError, match="fovy"):
        PinholeCamera.from_fov(640, 480, math.pi)
    with pytest.raises(ValueError, match="fovx"):
        PinholeCamera.from_fov(640, 480, 1.0, fovx=-1.0)


# ----------------------------------------------------------------------------- resizing


@FAST
@given(cam=cameras(), w=st.integers(1, 200), h=st.integers(1, 200), u=st.floats(0, 1), v=st.floats(0, 1))
def test_resized_keeps_rays(cam: PinholeCamera, w: int, h: int, u: float, v: float) -> None:
    """A point at fraction (u, v) of the image extent sees the same ray before and after."""
    new = cam.resized(w, h)
    assert (new.width, new.height) == (w, h)
    # image edges are at -0.5 and W - 0.5
    u0, v0 = u * cam.width - 0.5, v * cam.height - 0.5
    u1, v1 = u * w - 0.5, v * h - 0.5
    assert (u1 - new.cx) / new.fx == pytest.approx((u0 - cam.cx) / cam.fx, rel=1e-9, abs=1e-9)
    assert (v1 - new.cy) / new.fy == pytest.approx((v0 - cam.cy) / cam.fy, rel=1e-9, abs=1e-9)
    assert new.fovx == pytest.approx(cam.fovx) and new.fovy == pytest.approx(cam.fovy)


@FAST
@given(cam=cameras(), k=st.sampled_from([2, 3, 4]))
def test_scaled_consistent_with_resized(cam: PinholeCamera, k: int) -> None:
    up = cam.scaled(k)
    assert up == cam.resized(cam.width * k, cam.height * k)
    assert up.cx == pytest.approx((cam.cx + 0.5) * k - 0.5)
    back = up.scaled(1.0 / k)
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(back, name) == pytest.approx(getattr(cam, name), rel=1e-12, abs=1e-9)
    assert (back.width, back.height) == (cam.width, cam.height)


def test_scaled_examples_and_errors() -> None:
    half = _tum().scaled(0.5)
    assert (half.width, half.height, half.fx, half.cx, half.cy) == (320, 240, 262.5, 159.5, 119.5)
    with pytest.raises(ValueError, match="non-integer size"):
        _tum().scaled(0.33)
    with pytest.raises(ValueError, match="s must be positive"):
        _tum().scaled(0.0)


# ----------------------------------------------------------------------------- rays


def test_rays_cached_and_fast() -> None:
    cam = PinholeCamera(300.0, 301.0, 159.5, 119.5, 320, 240)
    r = cam.rays
    assert r.shape == (240, 320, 3) and r.dtype == np.float32
    np.testing.assert_array_equal(r[..., 2], 1.0)
    assert r[0, 0, 0] == pytest.approx(-159.5 / 300.0)
    assert r[10, 0, 1] == pytest.approx((10 - 119.5) / 301.0)
    assert not r.flags.writeable
    assert cam.rays is r
    assert PinholeCamera(300.0, 301.0, 159.5, 119.5, 320, 240).rays is r  # keyed by intrinsics
    assert cam.rays_as(np.float64).dtype == np.float64
    t0 = time.perf_counter()
    for _ in range(1000):
        cam.rays  # noqa: B018  (deliberate: times the cached property access)
    per_access = (time.perf_counter() - t0) / 1000
    assert per_access < 1e-4  # a cache hit, not a recomputation (~1 ms for this size)


# ----------------------------------------------------------------------------- unproject / project


def test_unproject_validity() -> None:
    cam = PinholeCamera(2.0, 2.0, 1.0, 0.5, 3, 2)
    depth = np.array([[0.0, np.nan, np.inf], [-1.0, 2.0, 6.0]], dtype=np.float32)
    pts, valid = cam.unproject(depth)
    np.testing.assert_array_equal(valid, [[False, False, False], [False, True, True]])
    np.testing.assert_array_equal(pts[~valid], 0.0)
    np.testing.assert_allclose(pts[1, 1], [0.0, 0.5, 2.0])
    np.testing.assert_allclose(pts[1, 2], [3.0, 1.5, 6.0])
    assert pts.dtype == np.float32 and pts.shape == (2, 3, 3)
    _, valid = cam.unproject(depth, min_depth=2.5, max_depth=10.0)
    np.testing.assert_array_equal(valid, [[False] * 3, [False, False, True]])
    _, valid = cam.unproject(depth, max_depth=5.0)
    np.testing.assert_array_equal(valid, [[False] * 3, [False, True, False]])
    _, valid = cam.unproject(depth, min_depth=2.0, max_depth=2.0)  # inclusive bounds
    np.testing.assert_array_equal(valid, [[False] * 3, [False, True, False]])
    pts64, _ = cam.unproject(depth.astype(np.float64))
    assert pts64.dtype == np.float64


def test_unproject_batched_and_out() -> None:
    cam = PinholeCamera(10.0, 12.0, 3.5, 2.5, 8, 6)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (4, 6, 8)).astype(np.float32)
    pts, valid = cam.unproject(depth)
    assert pts.shape == (4, 6, 8, 3) and valid.all()
    for i in range(4):
        np.testing.assert_array_equal(pts[i], cam.unproject(depth[i])[0])
    np.testing.assert_allclose(pts, depth[..., None] * cam.rays, rtol=1e-6)
    buf = np.empty((4, 6, 8, 3), np.float32)
    pts2, _ = cam.unproject(depth, out=buf)
    assert pts2 is buf
    np.testing.assert_array_equal(pts2, pts)
    with pytest.raises(ValueError, match="out must be"):
        cam.unproject(depth, out=np.empty((4, 6, 8, 3), np.float64))


def test_unproject_errors() -> None:
    cam = _tum()
    with pytest.raises(ValueError, match=r"\(\.\.\., 480, 640\).*got \(640, 480\)"):
        cam.unproject(np.zeros((640, 480), np.float32))
    with pytest.raises(TypeError, match="got dtype uint16.*depth_to_metres"):
        cam.unproject(np.zeros((480, 640), np.uint16))
    with pytest.raises(TypeError, match="float32"):
        cam.unproject(np.zeros((480, 640), np.float16))
    with pytest.raises(TypeError, match="numpy array"):
        cam.unproject([[1.0]])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="min_depth <= max_depth"):
        cam.unproject(np.zeros((480, 640), np.float32), min_depth=2.0, max_depth=1.0)


@FAST
@given(cam=cameras(), seed=st.integers(0, 2**32 - 1), dtype=st.sampled_from([np.float32, np.float64]))
def test_unproject_project_round_trip(cam: PinholeCamera, seed: int, dtype) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.05, 20.0, cam.shape).astype(dtype)
    depth[rng.random(cam.shape) < 0.2] = 0.0
    pts, valid = cam.unproject(depth)
    np.testing.assert_array_equal(valid, depth > 0)
    np.testing.assert_array_equal(pts[..., 2], depth)
    uv, ok = cam.project(pts[valid], within_image=True)
    assert ok.all()
    vv, uu = np.nonzero(valid)
    tol = 2e-3 if dtype == np.float32 else 1e-8
    np.testing.assert_allclose(uv[:, 0], uu, atol=tol)
    np.testing.assert_allclose(uv[:, 1], vv, atol=tol)
    # project -> rays * depth reproduces the points
    uv_all, _ = cam.project(pts[valid].astype(np.float64))
    x = (uv_all[:, 0] - cam.cx) / cam.fx * depth[valid]
    np.testing.assert_allclose(x, pts[valid][:, 0], rtol=1e-5, atol=1e-5)


def test_project_masks() -> None:
    cam = PinholeCamera(100.0, 100.0, 49.5, 39.5, 100, 80)
    pts = np.array(
        [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, -2.0], [10.0, 0.0, 1.0], [-0.4945, -0.3945, 1.0]]
    )
    uv, valid = cam.project(pts)
    np.testing.assert_array_equal(valid, [True, False, False, True, True])
    np.testing.assert_allclose(uv[0], [49.5, 39.5])
    assert np.isnan(uv[1]).all() and np.isnan(uv[2]).all()
    np.testing.assert_allclose(uv[3], [1049.5, 39.5])
    _, inside = cam.project(pts, within_image=True)
    np.testing.assert_array_equal(inside, [True, False, False, False, True])
    uv32, _ = cam.project(pts.astype(np.float32))
    assert uv32.dtype == np.float32
    uvb, vb = cam.project(np.ones((2, 3, 3)))
    assert uvb.shape == (2, 3, 2) and vb.shape == (2, 3)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        cam.project(np.ones((4, 2)))


# ----------------------------------------------------------------------------- Open3D


def test_unproject_matches_open3d() -> None:
    o3d = pytest.importorskip("open3d")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    cam = PinholeCamera(517.3, 516.5, 318.6, 255.3, 640, 480)  # TUM freiburg1
    intr = o3d.camera.PinholeCameraIntrinsic(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy)
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.3, 6.0, cam.shape).astype(np.float32)
    depth[rng.random(cam.shape) < 0.15] = 0.0
    depth[::37, ::41] = np.nan
    pc = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(depth), intr, depth_scale=1.0, depth_trunc=5.0
    )
    ref = np.asarray(pc.points)
    pts, valid = cam.unproject(depth.astype(np.float64), max_depth=5.0)
    assert ref.shape == (int(valid.sum()), 3)
    np.testing.assert_allclose(pts[valid], ref, atol=1e-6, rtol=0)  # float64 path
    pts32, valid32 = cam.unproject(depth, max_depth=5.0)
    np.testing.assert_array_equal(valid32, valid)
    np.testing.assert_allclose(pts32[valid], ref, atol=1e-6, rtol=2e-7)  # float32 rounding

    # uint16 millimetre depth through depth_to_metres vs Open3D's own depth_scale
    raw = depth_to_uint16(np.nan_to_num(depth), 1000.0)
    pc16 = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(raw), intr, depth_scale=1000.0, depth_trunc=1e4
    )
    pts16, valid16 = cam.unproject(depth_to_metres(raw, 1000.0).astype(np.float64))
    np.testing.assert_allclose(pts16[valid16], np.asarray(pc16.points), atol=1e-6, rtol=0)


# ----------------------------------------------------------------------------- depth conversions


def test_depth_conversions() -> None:
    raw = np.array([[0, 1, 5000], [12345, 65535, 2]], np.uint16)
    m = depth_to_metres(raw, 5000)
    assert m.dtype == np.float32
    np.testing.assert_allclose(m, raw / 5000.0, rtol=1e-7)
    assert m[0, 0] == 0.0
    np.testing.assert_array_equal(depth_to_uint16(m, 5000), raw)
    d = np.array([0.0, np.nan, np.inf, -0.5, 1.2344, 1.2346, 0.0004], np.float32)
    np.testing.assert_array_equal(depth_to_uint16(d, 1000), [0, 0, 0, 0, 1234, 1235, 0])
    with pytest.raises(ValueError, match=r"overflow uint16 at scale 5000.*13.107 m"):
        depth_to_uint16(np.array([1.0, 14.0]), 5000)
    np.testing.assert_array_equal(depth_to_uint16(np.array([1.0, 14.0]), 5000, overflow="clip"), [5000, 65535])
    assert depth_to_uint16(np.array([13.107]), 5000)[0] == 65535
    with pytest.raises(TypeError, match="integer array"):
        depth_to_metres(m, 5000)
    with pytest.raises(TypeError, match="float array"):
        depth_to_uint16(raw, 5000)
    with pytest.raises(ValueError, match="scale must be positive"):
        depth_to_metres(raw, 0)


@FAST
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1000.0, 5000.0]))
def test_uint16_round_trip(seed: int, scale: float) -> None:
    raw = np.random.default_rng(seed).integers(0, 65536, size=(7, 9)).astype(np.uint16)
    np.testing.assert_array_equal(depth_to_uint16(depth_to_metres(raw, scale), scale), raw)


def test_bench_rows_structure() -> None:
    """bench/unproject_rows.py is imported by bench/geometry.py: keep its row format stable."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "bench" / "unproject_rows.py"
    spec = importlib.util.spec_from_file_location("_unproject_rows_under_test", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    table = module.rows(repeats=1)
    assert table and all(r["op"] == "unproject 480x640" for r in table)
    assert {"op", "impl", "median_ms", "min_ms", "ratio_vs_open3d"} <= set(table[0])
    assert all(r["median_ms"] > 0 for r in table)
    assert "| unproject 480x640 |" in module._markdown(table)
