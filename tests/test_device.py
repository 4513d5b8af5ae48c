"""The inference ``device`` option of the implicit localizer and the learned planners (issue 14).

On the CPU: ``device="cpu"`` gives the same estimates and plans as the default, ``"auto"`` is the
CPU, ``"cuda"`` without CUDA is a ConfigError naming the option and what is available. With CUDA
(skipped here): the same runs on the GPU agree with the CPU within float tolerance, and a model
trained on CUDA loads on the CPU.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")
torch.set_num_threads(1)

import localizers  # noqa: E402
import planners  # noqa: E402
from logogeo.config import ConfigError  # noqa: E402
from logogeo.device import check_device, resolve_device  # noqa: E402

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="no CUDA device: the GPU comparison runs where torch sees one")
no_cuda = pytest.mark.skipif(CUDA, reason="this machine has CUDA")


def _camera():
    from logogeo.camera import PinholeCamera

    return PinholeCamera.from_fov(160, 120, math.radians(58.0))


def _mount():
    from logogeo.mount import CameraMount

    return CameraMount(height=0.6, pitch=math.radians(10.0))


def _frames(n: int = 5):
    """Frames of a robot driving towards a textured wall: floor + wall depth, seeded RGB, wheel odometry."""
    from logogeo.io import RGBDFrame

    cam, mount = _camera(), _mount()
    R = mount.R_base_cam
    rays = cam.rays.astype(np.float64) @ R.T
    t = np.array([mount.forward, 0.0, mount.height])
    out = []
    for k in range(n):
        wall = 3.0 - 0.05 * k
        with np.errstate(divide="ignore", invalid="ignore"):
            s_floor = np.where(rays[..., 2] < 0, -t[2] / rays[..., 2], np.inf)
            s_wall = np.where(rays[..., 0] > 0, (wall - t[0]) / rays[..., 0], np.inf)
        s = np.minimum(s_floor, s_wall)
        depth = np.where(np.isfinite(s) & (s < 20), s, 0.0).astype(np.float32)
        rgb = np.random.default_rng(k).integers(0, 255, depth.shape + (3,), dtype=np.uint8)
        out.append(RGBDFrame(timestamp=0.1 * k, rgb=rgb, depth=depth, camera=cam, index=k,
                             odometry=np.array([0.05 * k, 0.0, 0.0])))
    return cam, mount, out


def _localize(**cfg):
    loc = localizers.create("implicit", pose_head="regression", **cfg)
    cam, mount, frames = _frames()
    loc.reset(cam, mount)
    loc.set_goal([3.0, 1.0])
    return loc, [loc.update(f) for f in frames]


def _plans(name: str, **cfg):
    p = planners.create(name, **cfg)
    cam, mount, frames = _frames()
    p.reset(cam, mount, np.array([4.0, 0.5]))
    from localizers.base import Estimate, Status
    from logogeo.lie import SE2, SE3

    plans = []
    for k, f in enumerate(frames):
        T_world_base = SE3.from_planar(SE2.from_xytheta(0.05 * k, 0.0, 0.0))
        e = Estimate(T_world_cam=mount.camera_from_base(T_world_base), status=Status.TRACKING, seconds=0.0,
                     T_world_base=T_world_base, planar=T_world_base.to_planar(), mount=mount, index=k)
        plans.append(p.plan(f, e))
    return p, plans


# ------------------------------------------------------------------------------ the option
def test_device_names_are_checked_without_torch_state() -> None:
    for ok in ("auto", "cpu", "cuda", "cuda:0", "cuda:3"):
        assert check_device(ok) == ok
    for bad in ("gpu", "cuda:", "CUDA", "", "cuda:x", 0):
        with pytest.raises(ConfigError, match="device"):
            check_device(bad)
    with pytest.raises(ConfigError, match="device"):
        localizers.create("implicit", device="gpu")
    with pytest.raises(ConfigError, match="device"):
        planners.create("diffusion", device="tpu")


@no_cuda
def test_auto_is_the_cpu_here() -> None:
    assert resolve_device("auto").type == "cpu"
    loc = localizers.create("implicit", pose_head="regression")
    assert loc.device.type == "cpu" and next(loc.model.parameters()).device.type == "cpu"
    for name in ("diffusion", "logoplanner"):
        assert planners.create(name).device.type == "cpu"


def test_auto_honours_logogeo_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LOGOGEO_CPU", "1")
    assert resolve_device("auto").type == "cpu"


@no_cuda
@pytest.mark.parametrize("value", ["cuda", "cuda:1"])
def test_cuda_without_cuda_is_a_clear_config_error(value: str) -> None:
    with pytest.raises(ConfigError, match=r"implicit: device='cuda.*available: cpu"):
        localizers.create("implicit", pose_head="regression", device=value)
    for name in ("diffusion", "logoplanner"):
        with pytest.raises(ConfigError, match=rf"{name}: device='cuda.*torch sees no CUDA device.*available: cpu"):
            planners.create(name, device=value)


def test_cpu_estimates_equal_the_default() -> None:
    _, a = _localize()
    _, b = _localize(device="cpu")
    for x, y in zip(a, b):
        assert x.status == y.status
        np.testing.assert_array_equal(x.planar.xytheta, y.planar.xytheta)
        np.testing.assert_array_equal(x.info["pose_features"], y.info["pose_features"])
        if "goal_current" in x.info:
            np.testing.assert_array_equal(x.info["goal_current"], y.info["goal_current"])
        assert isinstance(y.info["point_features"], np.ndarray)


@pytest.mark.parametrize("name", ["diffusion", "logoplanner"])
def test_cpu_plans_equal_the_default(name: str) -> None:
    _, a = _plans(name)
    _, b = _plans(name, device="cpu")
    for x, y in zip(a, b):
        assert x.status == y.status
        np.testing.assert_array_equal(x.waypoints, y.waypoints)
        np.testing.assert_array_equal(x.candidates, y.candidates)
        np.testing.assert_array_equal(x.scores, y.scores)


def test_a_single_frame_backbone_cannot_localize(tmp_path) -> None:
    from localizers.implicit.checkpoint import save_weights
    from localizers.implicit.model import ImplicitGeometryModel, ModelConfig

    path = save_weights(ImplicitGeometryModel(ModelConfig(window=1, dim=32, heads=2, pairs=1)), tmp_path / "one.st")
    with pytest.raises(ConfigError, match="single-frame"):
        localizers.create("implicit", checkpoint=str(path), pose_head="regression")


# ------------------------------------------------------------------------------ on CUDA
@needs_cuda
def test_cuda_estimates_match_the_cpu() -> None:
    _, a = _localize(device="cpu")
    loc, b = _localize(device="cuda")
    assert next(loc.model.parameters()).device.type == "cuda"
    for x, y in zip(a, b):
        assert x.status == y.status
        assert isinstance(y.info["pose_features"], np.ndarray)
        np.testing.assert_allclose(x.planar.xytheta, y.planar.xytheta, atol=2e-3)
        np.testing.assert_allclose(x.info["T_L_cam"], y.info["T_L_cam"], atol=2e-3)


@needs_cuda
@pytest.mark.parametrize("name", ["diffusion", "logoplanner"])
def test_cuda_plans_match_the_cpu(name: str) -> None:
    _, a = _plans(name, device="cpu")
    p, b = _plans(name, device="cuda")
    assert next(p.model.parameters()).device.type == "cuda"
    for x, y in zip(a, b):
        assert isinstance(y.candidates, np.ndarray)
        np.testing.assert_allclose(x.candidates, y.candidates, atol=5e-3)  # same noise, float rounding
        np.testing.assert_allclose(x.scores, y.scores, atol=5e-3)


@needs_cuda
def test_cuda_batched_plans_match_one_episode_plans() -> None:
    from planners._learned import LearnedPlanner

    cam, mount, frames = _frames(2)
    ps = [planners.create("logoplanner", device="cuda", seed=s) for s in (0, 1)]
    for p in ps:
        p.reset(cam, mount, np.array([4.0, 0.5]))
    out = LearnedPlanner.plan_batch(ps, [frames[0]] * 2, [None] * 2)
    ref = planners.create("logoplanner", device="cpu", seed=1)
    ref.reset(cam, mount, np.array([4.0, 0.5]))
    one = ref.plan(frames[0], None)
    np.testing.assert_allclose(out[1].candidates, one.candidates, atol=5e-3)


@needs_cuda
def test_a_model_trained_on_cuda_loads_on_the_cpu(tmp_path) -> None:
    pytest.importorskip("mujoco")
    from localizers.implicit.checkpoint import load_model
    from localizers.implicit.data import DataConfig
    from localizers.implicit.train import TrainConfig, train

    data = DataConfig(scenes=1, val_scenes=1, episodes=1, max_frames=24, loop_max_frames=12)
    cfg = TrainConfig(steps=2, batch=4, eval_every=1000, eval_windows=8, warmup=1, device="cuda",
                      model={"dim": 32, "heads": 2, "pairs": 1}, data=data)
    res = train(cfg, tmp_path / "run", tmp_path / "cache", progress=False)
    assert res["device"].startswith("cuda")
    model, _ = load_model(tmp_path / "run" / "model.safetensors")  # safetensors of CPU tensors
    assert next(model.parameters()).device.type == "cpu"
    st = torch.load(tmp_path / "run" / "last.pt", map_location="cpu", weights_only=True)
    assert st["step"] == 2
    loc = localizers.create("implicit", checkpoint=str(tmp_path / "run" / "model.safetensors"), pose_head="regression",
                             device="cpu")
    assert loc.device.type == "cpu"
