"""The sensor model (logogeo.sim.sensor) and the wheel-odometry model: each knob has its documented effect."""

from __future__ import annotations

import math

import numpy as np
import pytest

from logogeo.camera import PinholeCamera
from logogeo.config import ConfigError
from logogeo.sim.config import WheelSpec
from logogeo.sim.noise import kinect_sigma, wheel_odometry
from logogeo.sim.sensor import (
    PROFILES,
    SensorModel,
    SensorProfile,
    disparity_step,
    get_profile,
    inter_frame_flow,
    profile_label,
    projector_shadow,
    quantize_depth,
    warp,
    warp_mean,
)

CAM = PinholeCamera.from_fov(160, 120, math.radians(58.0))
CLEAN = get_profile("clean")


def _apply(profile: SensorProfile, depth: np.ndarray, rgb: np.ndarray | None = None, seed: int = 0,
           prev: np.ndarray | None = None, cur: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    rgb = np.full(depth.shape + (3,), 128, np.uint8) if rgb is None else rgb
    m = SensorModel(profile, CAM, 10.0)
    rng = np.random.default_rng(seed)
    if prev is not None:
        m.apply(rgb, depth, prev, rng)
    return m.apply(rgb, depth, np.eye(4) if cur is None else cur, rng)


def _wall(z: float = 3.0) -> np.ndarray:
    return np.full((120, 160), z, np.float32)


def test_profiles_and_overrides() -> None:
    assert set(PROFILES) == {"clean", "kinect-v1"} and get_profile() == PROFILES["kinect-v1"]
    assert CLEAN.is_clean and not PROFILES["kinect-v1"].is_clean and CLEAN.wheel.exact
    p = get_profile("clean", '{"disparity_step_px": 0.125, "wheel": {"slip_per_m": 0.01}}')
    assert p.disparity_step_px == 0.125 and p.wheel.slip_per_m == 0.01 and p.name == "clean+custom"
    assert get_profile(None, {"base": "clean"}) == CLEAN
    assert SensorProfile.from_dict(PROFILES["kinect-v1"].to_dict()) == PROFILES["kinect-v1"]
    assert profile_label(CLEAN) == "clean" and profile_label(p).startswith("clean-custom-")
    for bad in ("nope", '{"nope": 1}', '{"wheel": {"nope": 1}}', "[1"):
        with pytest.raises(ConfigError):
            get_profile("clean", bad) if bad != "nope" else get_profile(bad)


def test_clean_profile_is_the_identity() -> None:
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.3, 8.0, (120, 160)).astype(np.float32)
    depth[:5] = 0
    rgb = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    T = np.eye(4)
    T[0, 3] = 0.05
    out_rgb, out_d = _apply(CLEAN, depth, rgb, prev=np.eye(4), cur=T)
    np.testing.assert_array_equal(out_d, depth)
    np.testing.assert_array_equal(out_rgb, rgb)


def test_quantisation_step_follows_the_kinect_relation() -> None:
    p = get_profile("clean", {"disparity_step_px": 0.125})
    step3 = 3.0**2 * 0.125 / (580.0 * 0.075)
    assert disparity_step(3.0, p) == pytest.approx(step3) and step3 == pytest.approx(0.0259, abs=1e-4)
    z = np.linspace(2.9, 3.1, 20001)
    levels = np.unique(quantize_depth(z, p))
    assert np.median(np.diff(levels)) == pytest.approx(step3, rel=0.01)
    levels5 = np.unique(quantize_depth(np.linspace(4.9, 5.1, 20001), p))
    assert np.median(np.diff(levels5)) == pytest.approx(disparity_step(5.0, p), rel=0.01)  # ~7 cm at 5 m
    assert (np.abs(quantize_depth(z, p) - z) <= disparity_step(z, p) / 2 * 1.05).all()


def test_axial_noise_matches_nguyen() -> None:
    _, d = _apply(get_profile("clean", {"axial_noise": True}), _wall(3.0))
    assert np.std(d - 3.0) == pytest.approx(kinect_sigma(3.0), rel=0.05)


def test_lateral_noise_size() -> None:
    from math import erf, sqrt

    step = np.where(np.arange(160) < 80, 2.0, 4.0)[None].repeat(120, 0).astype(np.float32)
    for native in (0.8, 4.0):  # Nguyen's 0.8 native px is 0.15 render px at 160x120; 4 px: 0.75 render px
        _, d = _apply(get_profile("clean", {"lateral_noise_px": native}), step)
        s = native * CAM.fx / 580.0
        # a pixel k columns from the edge changes when its (rounded) sample crosses the edge
        tail = sum(0.5 * (1 - erf((k - 0.5) / (s * sqrt(2)))) for k in range(1, 20))
        expected = 2 * tail / 160
        assert (d != step).mean() == pytest.approx(expected, rel=0.3, abs=2e-4)


def test_projector_shadow_width() -> None:
    d = _wall(3.0)
    d[:, 100:] = 1.0  # a near box on the right half
    sh = projector_shadow(d, CAM.fx, 0.075)
    width = CAM.fx * 0.075 * (1 / 1.0 - 1 / 3.0)
    cols = np.where(sh[60])[0]
    assert cols.max() == 99 and len(cols) == pytest.approx(width, abs=1.0)
    _, out = _apply(get_profile("clean", {"projector_shadow": True}), d)
    assert (out[:, 100 - int(width):100] == 0).all() and (out[:, :90] > 0).all()


def test_edge_dropouts_and_flying_pixels() -> None:
    d = _wall(3.0)
    d[:, 80:] = 1.5
    _, out = _apply(get_profile("clean", {"edge_dropout": 0.5}), d)
    edge_cols = out[:, 79:81]
    assert 0.35 < (edge_cols == 0).mean() < 0.65 and (out[:, :78] == 3.0).all()
    _, fly = _apply(get_profile("clean", {"flying_pixels": 1.0}), d)
    mixed = fly[:, 79:81]
    assert ((mixed >= 1.5) & (mixed <= 3.0)).all() and ((mixed > 1.5) & (mixed < 3.0)).mean() > 0.9


def test_dark_and_grazing_holes() -> None:
    rgb = np.full((120, 160, 3), 200, np.uint8)
    rgb[:, :40] = 0  # black material
    _, d = _apply(get_profile("clean", {"dark_threshold": 0.15, "dark_dropout": 0.8}), _wall(), rgb)
    assert (d[:, :40] == 0).mean() == pytest.approx(0.8, abs=0.05) and (d[:, 40:] > 0).all()
    # a surface seen at a grazing angle: depth grows along the rows by a (= 10 %) per pixel, a slope of a f
    # against the pixel's lateral size: incidence atan(a f) = 84.7 degrees
    v = np.arange(120, dtype=np.float64)[:, None]
    slanted = np.repeat(np.exp(0.1 * v), 160, 1).astype(np.float32)
    _, g = _apply(get_profile("clean", {"grazing_deg": 75.0, "grazing_dropout": 0.8}), slanted)
    p = 0.8 * (math.degrees(math.atan(0.1 * CAM.fx)) - 75.0) / 15.0
    assert (g[2:-2] == 0).mean() == pytest.approx(p, abs=0.03)
    _, facing = _apply(get_profile("clean", {"grazing_deg": 75.0, "grazing_dropout": 0.8}), _wall())
    assert (facing > 0).all()


def test_range_and_depth_scale() -> None:
    d = np.repeat(np.linspace(0.2, 6.0, 160, dtype=np.float32)[None], 120, 0)
    _, out = _apply(get_profile("clean", {"depth_min": 0.5, "depth_max": 4.5}), d)
    assert (out[d < 0.49] == 0).all() and (out[d > 4.51] == 0).all() and (out[(d > 0.6) & (d < 4.4)] > 0).all()
    _, s = _apply(get_profile("clean", {"depth_scale_error": 0.01}), _wall(3.0))
    np.testing.assert_allclose(s, 3.03, rtol=1e-6)


def test_flow_warp_motion_blur_rolling_shutter_and_offset() -> None:
    # the camera moved 0.1 m to the right (+x) since the previous frame: points were 0.1 m further right then
    T_prev = np.eye(4)
    T_prev[0, 3] = -0.1
    flow = inter_frame_flow(_wall(2.0), CAM.K, T_prev)
    np.testing.assert_allclose(flow[..., 0], CAM.fx * 0.1 / 2.0, rtol=1e-9)
    np.testing.assert_allclose(flow[..., 1], 0.0, atol=1e-9)
    img = np.repeat(np.arange(160, dtype=np.float64)[None], 120, 0)
    np.testing.assert_allclose(warp(img, flow, -0.5)[:, 60:100], img[:, 60:100] - 0.5 * flow[0, 0, 0], atol=1e-9)
    rs = warp(img, flow, np.linspace(-0.5, 0.5, 120))
    assert rs[0, 80] < rs[119, 80]  # rows read at different times: a shear
    rgb = np.zeros((120, 160, 3), np.uint8)
    rgb[:, ::8] = 255  # stripes
    p_blur = get_profile("clean", {"exposure_s": 0.05})
    cur = np.linalg.inv(T_prev)  # the current camera pose when the previous one is the identity
    out, _ = _apply(p_blur, _wall(2.0), rgb, prev=np.eye(4), cur=cur)
    assert out[:, 40:120].std() < rgb[:, 40:120].std() * 0.8  # blurred
    d = _wall(2.0)
    d[:, 80:] = 1.0
    _, shifted = _apply(get_profile("clean", {"rgb_depth_offset_s": 0.05}), d, prev=np.eye(4), cur=cur)
    edge_now = np.argmax(d[60] == 1.0)
    edge_then = np.argmax(shifted[60] == 1.0)
    assert edge_then != edge_now  # depth is from an earlier instant


def _textbook_warp(img: np.ndarray, flow: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Bilinear sampling at ``q + s f(q)`` written out per pixel corner (the reference form)."""
    H, W = img.shape[:2]
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    sr = np.asarray(s, dtype=np.float64).reshape(-1, 1)
    us, vs = np.clip(u + sr * flow[..., 0], 0, W - 1), np.clip(v + sr * flow[..., 1], 0, H - 1)
    u0, v0 = np.floor(us).astype(int), np.floor(vs).astype(int)
    u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
    a, b = (us - u0)[..., None], (vs - v0)[..., None]
    f = img.astype(np.float64).reshape(H, W, -1)
    out = f[v0, u0] * (1 - a) * (1 - b)
    out += f[v0, u1] * a * (1 - b)
    out += f[v1, u0] * (1 - a) * b
    out += f[v1, u1] * a * b
    return out.reshape(img.shape)


@pytest.mark.parametrize("dtype", [np.uint8, np.float64])
def test_warp_mean_is_the_mean_of_per_offset_warps_number_for_number(dtype: type) -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (30, 40, 3)).astype(dtype)
    flow = rng.normal(0.0, 3.0, (30, 40, 2))
    rows = np.linspace(-0.15, 0.15, 30)
    offs = [rows + o for o in np.linspace(-0.075, 0.075, 5)]
    ref = sum(_textbook_warp(img, flow, s) for s in offs) / len(offs)
    assert np.array_equal(warp_mean(img, flow, offs), ref)  # the same products in the same order
    assert np.array_equal(warp(img, flow, rows), _textbook_warp(img, flow, rows))
    gray = img[..., 0]
    assert np.array_equal(warp_mean(gray, flow, offs[:2]), sum(_textbook_warp(gray, flow, s) for s in offs[:2]) / 2)
    with pytest.raises(ValueError, match="at least one time offset"):
        warp_mean(img, flow, [])


def test_calibration_error_changes_rendered_not_nominal_intrinsics() -> None:
    m = SensorModel(get_profile("clean", {"focal_error": 0.01}), CAM, 10.0)
    assert m.camera is CAM and m.camera.fx == CAM.fx
    assert m.render_camera.fx == pytest.approx(CAM.fx * 1.01) and m.render_camera.cx == CAM.cx


def test_shake_amplitude_and_determinism() -> None:
    p = get_profile("clean", {"shake_deg": 0.3, "shake_hz": 3.0})
    m = SensorModel(p, CAM, 10.0)
    rng = np.random.default_rng(0)
    angles = []
    for _ in range(50):
        R = m.shake(rng)
        angles.append(math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
        m.apply(np.zeros((120, 160, 3), np.uint8), _wall(), np.eye(4), rng)
    assert 0.2 < max(angles) <= 0.3 * math.sqrt(2) + 1e-9
    assert SensorModel(CLEAN, CAM, 10.0).shake(rng) is None


def test_kinect_profile_is_deterministic_per_seed() -> None:
    rng = np.random.default_rng(5)
    d = rng.uniform(0.6, 4.0, (120, 160)).astype(np.float32)
    rgb = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    k = PROFILES["kinect-v1"]
    a = _apply(k, d, rgb, seed=3)
    b = _apply(k, d, rgb, seed=3)
    c = _apply(k, d, rgb, seed=4)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[1], c[1])


def test_wheel_odometry_curvature_bias_on_a_straight_line() -> None:
    inc = np.tile([0.05, 0.0, 0.0], (200, 1))  # 10 m straight
    Ed = 1.002
    spec = WheelSpec(diameter_ratio_error=Ed - 1)
    odo = wheel_odometry(inc, np.random.default_rng(0), spec)
    kappa = ((Ed + 1) / 2) * (1 / Ed - 1) / spec.track_width
    assert odo[:, 2].sum() / 10.0 == pytest.approx(kappa, rel=1e-9)
    assert kappa == pytest.approx(-0.005, rel=0.01)  # 0.29 deg per metre
    # Eb: turning on the spot by 1 rad reads Eb rad; Es: 1 m reads 1/Es m
    turn = wheel_odometry(np.array([[0.0, 0.0, 1.0]]), np.random.default_rng(0), WheelSpec(track_width_error=0.01))
    assert turn[0, 2] == pytest.approx(1.01)
    fwd = wheel_odometry(np.array([[1.0, 0.0, 0.0]]), np.random.default_rng(0), WheelSpec(scale_error=-0.005))
    assert fwd[0, 0] == pytest.approx(1 / 0.995)
    # exact spec: exact readings; slip: random, sized per sqrt(m), the same per seed
    np.testing.assert_array_equal(wheel_odometry(inc, np.random.default_rng(0), WheelSpec()), inc)
    slip = WheelSpec(slip_per_m=0.005)
    runs = np.array([wheel_odometry(inc, np.random.default_rng(s), slip)[:, 0].sum() for s in range(300)])
    assert np.std(runs) == pytest.approx(0.005 * math.sqrt(10) / math.sqrt(2), rel=0.2)
    np.testing.assert_array_equal(wheel_odometry(inc, np.random.default_rng(1), slip),
                                  wheel_odometry(inc, np.random.default_rng(1), slip))


def test_world_renders_with_true_intrinsics_and_hands_out_nominal() -> None:
    pytest.importorskip("mujoco")
    from logogeo.sim import World, make_scene

    cam = PinholeCamera.from_fov(64, 48, math.radians(58.0))
    scene = make_scene("home", 0)
    with World(scene, camera=cam, sensor=get_profile("clean", {"focal_error": 0.01}), render=False) as w:
        assert w.camera is cam
        assert w.render_camera.fy == pytest.approx(cam.fy * 1.01)
        assert w.model.cam_fovy[0] == pytest.approx(2 * math.degrees(math.atan(24 / (cam.fy * 1.01))))
    frames = []
    for _ in range(2):
        with World(scene, camera=cam, sensor="kinect-v1", seed=3) as w:
            w.reset(np.array([0.0, 0.0, 0.0]))
            frames.append([w.render() for _ in range(2)])
            w.set_pose(np.array([0.05, 0.0, 0.02]))
            frames[-1].append(w.render())
    for a, b in zip(frames[0], frames[1], strict=True):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


def test_randomized_profile_draws_each_field_in_its_stated_range() -> None:
    from logogeo.sim.sensor_random import RANDOMIZED_FIELDS, SIGNED_FIELDS, randomized_profile, randomized_ranges

    base = PROFILES["kinect-v1"]
    ranges = randomized_ranges("kinect-v1", 0.5)
    assert set(ranges) == set(RANDOMIZED_FIELDS)
    # the docstring's table: +-50 % of kinect-v1, probabilities clipped to 1
    assert ranges["lateral_noise_px"] == pytest.approx((0.4, 1.2)) and ranges["dark_dropout"] == (0.4, 1.0)
    assert ranges["focal_error"] == pytest.approx((0.005, 0.015)) and ranges["shake_deg"] == pytest.approx((0.15, 0.45))
    draws = [randomized_profile("kinect-v1", np.random.default_rng(s), 0.5) for s in range(200)]
    for p in draws:
        assert p.name.startswith("kinect-v1~") and len(p.name) == len("kinect-v1~") + 8
        for k, (lo, hi) in ranges.items():
            assert lo - 1e-12 <= abs(getattr(p, k)) <= hi + 1e-12, (k, getattr(p, k))
        SensorProfile.from_dict(p.to_dict())  # passes the profile's own validation
        # structural fields stay
        for k in ("depth_min", "depth_max", "native_focal_px", "baseline_m", "axial_noise", "projector_shadow",
                  "edge_threshold", "dark_threshold", "grazing_deg", "rgb_sigma", "exposure_s", "shake_hz", "wheel"):
            assert getattr(p, k) == getattr(base, k), k
    for k in SIGNED_FIELDS:  # both signs of the calibration errors occur
        assert {np.sign(getattr(p, k)) for p in draws} == {-1.0, 1.0}, k
    for k in ("lateral_noise_px", "readout_s", "axial_scale"):  # the draws fill the range
        v = [getattr(p, k) for p in draws]
        lo, hi = ranges[k]
        assert min(v) < lo + 0.1 * (hi - lo) and max(v) > hi - 0.1 * (hi - lo), k
    # reproducible from the seed (a generator or an int), different across seeds
    assert randomized_profile("kinect-v1", np.random.default_rng(7)) == randomized_profile("kinect-v1", 7)
    assert randomized_profile("kinect-v1", 7) != randomized_profile("kinect-v1", 8)
    # spread 0: the base profile itself
    assert randomized_profile("kinect-v1", 3, 0.0) == base and randomized_profile(base, 3, 0.0) is base
    assert randomized_profile("clean", 3, 0.5).is_clean  # nothing to scale in the clean profile
    for bad in (-0.1, 1.5, "0.5", True):
        with pytest.raises(ConfigError, match="spread"):
            randomized_profile("kinect-v1", 0, bad)


def test_axial_scale_scales_the_axial_noise() -> None:
    _, d = _apply(get_profile("clean", {"axial_noise": True, "axial_scale": 2.0}), _wall(3.0))
    assert np.std(d - 3.0) == pytest.approx(2 * kinect_sigma(3.0), rel=0.05)
    with pytest.raises(ConfigError, match="axial_scale"):
        get_profile("clean", {"axial_scale": -1.0})
