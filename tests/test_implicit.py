"""The implicit (learned) localizer: preprocessing, targets, model, checkpoints, training, the localizer."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

from localizers.implicit.data import (  # noqa: E402
    DataConfig,
    WindowCache,
    build_cache,
    cache_digest,
    make_batch,
    mount_matrix,
)
from localizers.implicit.model import (  # noqa: E402
    ImplicitGeometryModel,
    ModelConfig,
    inverse_world_point_transform,
    world_point_transform,
)
from localizers.implicit.preprocess import ray_grid, resize_rgbd  # noqa: E402
from logogeo.lie.matrix import xytheta_between as planar_between  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ModelConfig(dim=32, heads=2, pairs=1)
TINY_DATA = DataConfig(scenes=1, val_scenes=1, episodes=1, max_frames=24, loop_max_frames=12)


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("mujoco")
    return build_cache(tmp_path_factory.mktemp("implicit") / "cache", TINY_DATA, progress=False)


# ------------------------------------------------------------------------------ preprocessing
def test_resize_block_mean_ignores_invalid_depth() -> None:
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[:2, :2] = 200
    depth = np.array([[1, 0, 2, 2], [3, 0, 2, 2], [0, 0, 5, 5], [0, 0, 5, 5]], np.float32)
    r, d = resize_rgbd(rgb, depth, 2, 2)
    assert r.shape == (2, 2, 3) and r.dtype == np.uint8 and r[0, 0, 0] == 200 and r[1, 1, 0] == 0
    np.testing.assert_allclose(d, [[2.0, 2.0], [0.0, 5.0]])  # the mean of the valid pixels; none valid -> 0


def test_resize_general_matches_block_path() -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (12, 16, 3)).astype(np.uint8)
    depth = rng.uniform(0.5, 4, (12, 16)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.nan
    r1, d1 = resize_rgbd(rgb, depth, 8, 6)  # block path
    from localizers.implicit import preprocess

    Wy, Wx = preprocess._area_weights(12, 6), preprocess._area_weights(16, 8)
    assert np.allclose(Wy.sum(1), 1) and np.allclose(Wx.sum(1), 1)
    r2, d2 = resize_rgbd(rgb[:, :15], depth[:, :15], 8, 6)  # general path on a non-divisible width
    assert r2.shape == (6, 8, 3) and np.isfinite(d2).all() and (d2 >= 0).all()
    assert np.abs(d1[:, :4] - d2[:, :4]).max() < 0.6


def test_ray_grid_matches_camera_unproject() -> None:
    from logogeo.camera import PinholeCamera

    cam = PinholeCamera.from_fov(8, 6, math.radians(58))
    rays = ray_grid(cam)
    pts, _ = cam.unproject(np.full((6, 8), 2.0, np.float32))
    np.testing.assert_allclose(2.0 * rays, pts[..., :2], atol=1e-5)


# ------------------------------------------------------------------------------ targets
def test_mount_matrix_matches_camera_mount() -> None:
    from logogeo.mount import CameraMount

    for h, p in [(0.25, 0.0), (0.75, 0.26), (1.25, 0.52)]:
        np.testing.assert_allclose(mount_matrix(np.array(h), np.array(p)), CameraMount(h, p).matrix_base_cam,
                                   atol=1e-12)


def test_planar_between_matches_se2() -> None:
    from logogeo.lie import SE2

    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    ref = SE2.from_xytheta(a[:, 0], a[:, 1], a[:, 2]).between(SE2.from_xytheta(b[:, 0], b[:, 1], b[:, 2])).xytheta
    np.testing.assert_allclose(planar_between(a, b), ref, atol=1e-12)


def test_batch_targets_are_consistent(cache_dir: Path) -> None:
    c = WindowCache(cache_dir, 4)
    st = c.windows(0)
    assert len(st) > 0 and len(c.windows(1)) > 0
    b = make_batch(c, st[:6], rng=None)
    np.testing.assert_allclose(b["chassis"][:, -1], 0.0, atol=1e-6)  # the last chassis is the origin
    np.testing.assert_allclose(b["T_L_cam"][:, -1, 2, 3], b["mount"][:, 0], atol=1e-6)  # its camera: the mount
    # world points of a static scene agree across the window: a pixel of frame 0 lands near a point of frame 3
    w0 = b["world_points"][0, 0][b["valid"][0, 0]]
    w3 = b["world_points"][0, 3][b["valid"][0, 3]]
    from scipy.spatial import cKDTree

    d, _ = cKDTree(w3).query(w0[::7])
    assert np.median(d) < 0.05
    # the mirror augmentation flips y and yaw and keeps x
    rng = np.random.default_rng(3)
    bm = make_batch(c, np.repeat(st[:1], 16), rng=rng)
    xs = bm["chassis"][:, 0, 0]
    assert np.allclose(xs, xs[0], atol=1e-6) or np.ptp(xs) < 0.05  # padded windows change x, mirrors do not
    assert bm["rgb"].min() >= 0 and bm["rgb"].max() <= 1


def test_chassis_from_camera_recovers_chassis(cache_dir: Path) -> None:
    from localizers.implicit.train import chassis_from_camera

    c = WindowCache(cache_dir, 4)
    b = make_batch(c, c.windows(0)[:5], rng=None, with_images=False)
    ch = chassis_from_camera(torch.from_numpy(b["T_L_cam"]).double()).numpy()
    np.testing.assert_allclose(ch, b["chassis"], atol=1e-5)


def test_every_scene_has_its_own_sensor_draw_and_clean_targets(cache_dir: Path, tmp_path: Path) -> None:
    from localizers.implicit.data import CACHE_FORMAT, cache_digest, scene_profile
    from logogeo.sim.sensor_random import randomized_ranges

    meta = json.loads((cache_dir / "meta.json").read_text())
    assert meta["format"] == CACHE_FORMAT == 2 and meta["sensor"] == TINY_DATA.sensor_rule()
    assert [(m["split"], m["index"]) for m in meta["scenes"]] == [(0, 0), (1, 0)]
    ranges = randomized_ranges("kinect-v1", 0.5)
    for m in meta["scenes"]:
        prof = scene_profile(TINY_DATA, m["split"], m["index"])
        assert m["sensor"] == prof.to_dict() and prof.name.startswith("kinect-v1~")
        for k, (lo, hi) in ranges.items():
            assert lo - 1e-12 <= abs(m["sensor"][k]) <= hi + 1e-12, k
    assert meta["scenes"][0]["sensor"] != meta["scenes"][1]["sensor"]
    assert sum(m["frames"] for m in meta["scenes"]) == meta["frames"]
    c = WindowCache(cache_dir, 4)
    noisy, clean = np.asarray(c.depth, np.float32), np.asarray(c.target_depth, np.float32)
    assert noisy.shape == clean.shape and (clean > 0).mean() > (noisy > 0).mean()  # holes only in the input
    both = (noisy > 0) & (clean > 0)
    assert 0 < np.median(np.abs(noisy - clean)[both]) < 0.1  # noisy, but the same view
    b = make_batch(c, c.windows(0)[:2], rng=None)
    np.testing.assert_array_equal(b["valid"], b["target_depth"] > 0)
    np.testing.assert_allclose(b["local_points"][..., 2], b["target_depth"])  # targets from the clean depth
    assert c.digest == cache_digest(cache_dir) and len(c.digest) == 16
    assert DataConfig().scenes == 108 and DataConfig().key() != TINY_DATA.key()
    import shutil

    shutil.copytree(cache_dir, tmp_path / "old")
    (tmp_path / "old" / "meta.json").write_text(json.dumps({**meta, "format": 1}))
    with pytest.raises(FileExistsError, match="format"):  # a cache of another format is not reused
        build_cache(tmp_path / "old", TINY_DATA, progress=False)


@pytest.mark.slow
def test_a_stopped_cache_render_goes_on_at_the_next_scene_and_gives_the_same_arrays(
        tmp_path: Path, cache_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from localizers.implicit import data as D

    real, calls = D._render_scene, []

    def stop_at_the_second(cfg, split, i, cam, mount_range, frames):  # type: ignore[no-untyped-def]
        calls.append((split, i))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(cfg, split, i, cam, mount_range, frames)

    monkeypatch.setattr(D, "_render_scene", stop_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        build_cache(tmp_path / "c", TINY_DATA, progress=False)
    assert [p.name for p in (tmp_path / "c.parts").iterdir()] == ["0_0.pkl"] and not (tmp_path / "c").exists()
    calls.clear()
    build_cache(tmp_path / "c", TINY_DATA, progress=False)
    assert calls == [(1, 0)]  # only the scene the stopped build had not finished is rendered
    assert not (tmp_path / "c.parts").exists()  # the parts go once the arrays are written
    for f in sorted(cache_dir.glob("*.npy")):
        np.testing.assert_array_equal(np.load(f), np.load(tmp_path / "c" / f.name), err_msg=f.name)
    assert cache_digest(tmp_path / "c") == cache_digest(cache_dir)


# ------------------------------------------------------------------------------ the model
def _inputs(cfg: ModelConfig, B: int = 2, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    rgb = torch.rand(B, cfg.window, cfg.height, cfg.width, 3, generator=g)
    depth = torch.rand(B, cfg.window, cfg.height, cfg.width, generator=g) * 4
    rays = torch.zeros(cfg.height, cfg.width, 2)
    return rgb, depth, rays


def test_model_outputs_and_shapes() -> None:
    torch.manual_seed(0)
    m = ImplicitGeometryModel(TINY)
    rgb, depth, rays = _inputs(TINY)
    out = m(rgb, depth, rays, torch.zeros(2, 2))
    N, P, C = TINY.window, TINY.patches, TINY.dim
    assert out["T_L_cam"].shape == (2, N, 4, 4) and out["chassis"].shape == (2, N, 3)
    assert out["local_points"].shape == (2, N, TINY.height, TINY.width, 3)
    assert out["world_points"].shape == out["local_points"].shape
    assert out["goal"].shape == (2, 2) and out["goal_features"].shape == (2, C)
    assert out["pose_features"].shape == (2, N, C) and out["point_features"].shape == (2, N, P, C)
    R = out["T_L_cam"][..., :3, :3]
    np.testing.assert_allclose((R.transpose(-1, -2) @ R).detach().numpy(), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-5)
    assert torch.all(out["chassis"][:, -1] == 0)
    z = torch.linspace(-3, 3, 13)
    np.testing.assert_allclose(inverse_world_point_transform(world_point_transform(z)).numpy(), z.numpy(), atol=1e-5)


def test_points_false_leaves_out_the_point_maps_only() -> None:
    """The localizer's forward without the point maps gives every other output bit for bit."""
    torch.manual_seed(0)
    m = ImplicitGeometryModel(TINY).eval()
    rgb, depth, rays = _inputs(TINY)
    with torch.inference_mode():
        full, lean = m(rgb, depth, rays, torch.ones(2, 2)), m(rgb, depth, rays, torch.ones(2, 2), points=False)
    assert set(full) - set(lean) == {"local_points", "world_points", "world_points_raw"}
    for k in lean:
        assert torch.equal(full[k], lean[k]), k


def test_every_frame_sees_the_reference() -> None:
    """Full attention in the window: the first frame's pose depends on the last (reference) frame."""
    torch.manual_seed(0)
    m = ImplicitGeometryModel(TINY)
    rgb, depth, rays = _inputs(TINY, B=1)
    rgb.requires_grad_(True)
    out = m(rgb, depth, rays)
    out["chassis_norm"][0, 0].sum().backward()
    assert rgb.grad[0, -1].abs().sum() > 0
    with pytest.raises(ValueError):
        m(rgb[:, :2], depth[:, :2], rays)


def test_checkpoint_roundtrip_is_safetensors(tmp_path: Path) -> None:
    from localizers.implicit.checkpoint import load_model, read_metadata, save_weights

    torch.manual_seed(0)
    m = ImplicitGeometryModel(TINY)
    m.chassis_std.fill_(0.5)
    p = save_weights(m, tmp_path / "w.safetensors", {"note": {"a": 1}})
    meta = read_metadata(p)
    assert meta["model_config"]["dim"] == 32 and meta["note"] == {"a": 1}
    m2, _ = load_model(p)
    rgb, depth, rays = _inputs(TINY)
    m.eval()
    with torch.no_grad():
        np.testing.assert_allclose(m(rgb, depth, rays)["chassis"].numpy(), m2(rgb, depth, rays)["chassis"].numpy(),
                                   atol=1e-6)
    assert float(m2.chassis_std[0, 0]) == 0.5  # normalisation statistics travel as tensors
    assert p.read_bytes()[:8] != b"\x80\x02\x8a\x0al\xfc\x9cF"  # not a pickle


def test_shipped_checkpoint_exists_and_is_small() -> None:
    from localizers.implicit.checkpoint import DEFAULT_CHECKPOINT, read_metadata

    assert DEFAULT_CHECKPOINT.exists(), "the default checkpoint must ship inside the package"
    assert DEFAULT_CHECKPOINT.stat().st_size <= 10 * 2**20
    meta = read_metadata(DEFAULT_CHECKPOINT)
    assert meta["format"] == "logogeo-implicit/1" and "train_config" in meta


# ------------------------------------------------------------------------------ training
def _tiny_train(out: Path, cache: Path, steps: int, stop_at: int = 0, **kw: object) -> dict:
    from localizers.implicit.train import TrainConfig, train

    opts = {"minutes": 5, "batch": 4, "eval_every": 1000, "eval_windows": 8, "model": TINY, "data": TINY_DATA,
            "warmup": 2, **kw}
    return train(TrainConfig(steps=steps, **opts), out, cache, progress=False, stop_at=stop_at)


def test_training_is_deterministic_and_resumable(tmp_path: Path, cache_dir: Path) -> None:
    import shutil

    a = _tiny_train(tmp_path / "a", cache_dir, 6)
    b = _tiny_train(tmp_path / "b", cache_dir, 6)
    assert a["digest"] == b["digest"]
    c = _tiny_train(tmp_path / "c", cache_dir, 6, stop_at=3)  # 3 of the run's 6 steps, then the process ends
    assert c["step"] == 3 and c["total_steps"] == 6
    st = torch.load(tmp_path / "c" / "last.pt", weights_only=True)  # no pickle of anything but tensors/numbers
    assert st["step"] == 3 and st["total_steps"] == 6 and st["data_digest"] == a["data_digest"]
    assert {"model", "optimizer", "scheduler", "seed", "signature", "torch_rng"} <= set(st)
    # "another machine": the out folder and the cache copied to other paths; the run goes on to 6 steps
    shutil.copytree(tmp_path / "c", tmp_path / "moved" / "run")
    shutil.copytree(cache_dir, tmp_path / "moved" / "cache")
    d = _tiny_train(tmp_path / "moved" / "run", tmp_path / "moved" / "cache", 6)
    assert d["step"] == 6 and d["digest"] == a["digest"]  # the same final weights as the straight run
    for f in ("model.safetensors", "last.pt", "metrics.jsonl", "curves.png"):
        assert (tmp_path / "a" / f).exists(), f
    v = json.loads((tmp_path / "a" / "metrics.jsonl").read_text().splitlines()[-1])
    assert {"inc_trans_mm", "inc_yaw_deg", "world_points_median_m", "mount_height_cm"} <= set(v)
    from localizers.implicit.checkpoint import read_metadata

    meta = read_metadata(tmp_path / "moved" / "run" / "model.safetensors")
    assert meta["sensor"] == {"base": "kinect-v1", "spread": 0.5, "per": "scene"}
    assert meta["data_digest"] == a["data_digest"] and meta["data_format"] == 2
    assert meta["commit"] == "unknown" or len(meta["commit"]) == 40
    assert meta["run"]["total_steps"] == 6 and not meta["run"]["steps_from_minutes"]


def test_a_resume_refuses_other_data_or_config(tmp_path: Path, cache_dir: Path) -> None:
    from logogeo.config import ConfigError

    _tiny_train(tmp_path / "r", cache_dir, 4, stop_at=2)
    with pytest.raises(ConfigError, match=r"another config \(lr: 0.0015 -> 0.001\)"):
        _tiny_train(tmp_path / "r", cache_dir, 4, lr=1e-3)
    other = tmp_path / "other"
    import shutil

    shutil.copytree(cache_dir, other)
    meta = json.loads((other / "meta.json").read_text())
    meta["scenes"][0]["sensor"]["focal_error"] = 0.0  # a cache of another sensor draw
    (other / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="other data"):
        _tiny_train(tmp_path / "r", other, 4)
    assert _tiny_train(tmp_path / "r", cache_dir, 4, eval_every=500)["step"] == 4  # a run-only change is fine


def test_validate_checkpoint_gives_the_runs_own_validation_and_the_command_prints_it(tmp_path: Path,
                                                                                    cache_dir: Path) -> None:
    from typer.testing import CliRunner

    from eval.cli import app
    from localizers.implicit.train import validate_checkpoint

    r = _tiny_train(tmp_path / "v", cache_dir, 4, eval_every=4)  # validated at its last step, then exported
    ckpt = tmp_path / "v" / "model.safetensors"
    v = validate_checkpoint(ckpt, cache_dir, eval_windows=8)
    own = {k: r["validation"][k] for k in v}  # the run's line also holds its step and seconds
    assert v == pytest.approx(own, rel=1e-6, abs=1e-9)  # the same windows, weights and loss weights
    res = CliRunner().invoke(app, ["train", "validate", "-c", f"{ckpt},{ckpt}", "--data", str(cache_dir),
                                   "--windows", "8"])
    assert res.exit_code == 0, res.output
    assert res.output.count(f"| {ckpt} | {v['val_loss']:.4f} |") == 2
    bad = CliRunner().invoke(app, ["train", "validate", "-c", str(tmp_path / "none.safetensors"), "--data",
                                   str(cache_dir)])
    assert bad.exit_code != 0 and "no checkpoint file" in bad.output


def test_ablation_switches(tmp_path: Path, cache_dir: Path) -> None:
    from localizers.implicit.checkpoint import read_metadata

    r = _tiny_train(tmp_path / "abl", cache_dir, 2, points=False, goal=False, odometry=False)
    assert r["step"] == 2
    meta = read_metadata(tmp_path / "abl" / "model.safetensors")
    assert meta["heads"] == {"points": False, "goal": False, "odometry": False}


def test_train_command(tmp_path: Path, cache_dir: Path) -> None:
    typer = pytest.importorskip("typer")
    from typer.testing import CliRunner

    from eval.train import train_localizer

    app = typer.Typer()
    app.command()(train_localizer)
    res = CliRunner().invoke(app, ["--steps", "2", "--out", str(tmp_path / "cli"), "--data", str(cache_dir),
                                   "--scenes", "1", "--val-scenes", "1", "--episodes", "1", "--max-frames", "24",
                                   "--loop-max-frames", "12",
                                   "--batch", "2", "--eval-every", "1000", "--no-goal"])
    # the CLI uses the default model size: the cache is shared, the config key differs only in the model
    assert res.exit_code == 0, res.output
    assert (tmp_path / "cli" / "model.safetensors").exists()


@pytest.mark.slow
def test_torchrun_two_cpu_ranks_stay_in_sync(tmp_path: Path, cache_dir: Path) -> None:
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone",
           "-m", "localizers.implicit.train", "--steps", "4", "--out", str(out), "--data", str(cache_dir),
           "--scenes", "1", "--val-scenes", "1", "--episodes", "1", "--max-frames", "24", "--loop-max-frames", "12",
           "--model", '{"dim": 32, "pairs": 1}', "--device", "cpu", "--batch", "4", "--eval-every", "1000", "--quiet"]
    env = {**os.environ, "LOGOGEO_CPU": "1", "OMP_NUM_THREADS": "1"}
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=170)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-4000:]
    r0 = json.loads((out / "rank0.json").read_text())
    r1 = json.loads((out / "rank1.json").read_text())
    assert r0["world_size"] == r1["world_size"] == 2
    assert r0["step"] == r1["step"] == 4
    assert r0["digest"] == r1["digest"]  # every rank holds the same weights after all-reduced steps


# ------------------------------------------------------------------------------ the localizer
def _frames(cache_dir: Path, n: int = 12) -> list:
    """Frames of the tiny cache's first episode, as RGBDFrames at the model size (a 80x60 camera)."""
    from logogeo.io import RGBDFrame

    c = WindowCache(cache_dir, 4)
    idx = np.nonzero(c.episode == c.episode[0])[0][:n]
    return [RGBDFrame(timestamp=0.1 * k, rgb=np.asarray(c.rgb[i]), depth=np.asarray(c.depth[i], np.float32),
                      camera=c.camera, T_world_cam=None, index=k) for k, i in enumerate(idx)], c.camera


def test_localizer_protocol(cache_dir: Path) -> None:
    import localizers
    from localizers.base import Localizer, Status, register

    register("implicit", "localizers.implicit:ImplicitLocalizer", ("torch", "safetensors"))
    loc = localizers.create("implicit", pose_head="regression")
    assert isinstance(loc, Localizer)
    frames, cam = _frames(cache_dir)
    loc.reset(cam, None)
    loc.set_goal([3.0, 1.0])
    ests = [loc.update(f) for f in frames]
    assert all(e.status is Status.TRACKING for e in ests)
    np.testing.assert_allclose(ests[0].planar.xytheta, 0.0)
    e = ests[-1]
    assert e.mount is not None and e.mount_estimated and 0.0 < e.mount.height < 2.0
    np.testing.assert_allclose(e.T_world_cam.as_matrix(), (e.T_world_base @ e.mount.T_base_cam).as_matrix(), atol=1e-9)
    assert e.info["pose_features"].shape == (4, loc.model.config.dim)
    assert e.info["goal_current"].shape == (2,) and e.info["goal_current_geometric"].shape == (2,)
    # a bad frame is LOST (constant velocity), the next good one RECOVERED
    from logogeo.io import RGBDFrame

    bad = RGBDFrame(timestamp=9.0, rgb=frames[0].rgb, depth=np.zeros_like(frames[0].depth), camera=cam, index=99)
    assert loc.update(bad).status is Status.LOST
    assert loc.update(frames[-1]).status is Status.RECOVERED
    with pytest.raises(localizers.ConfigError):
        localizers.create("implicit", no_such_option=1)


def test_torch_is_not_imported_by_the_light_modules() -> None:
    code = ("import sys, logogeo, localizers, localizers.base, localizers.implicit; "
            "assert 'torch' not in sys.modules, 'torch imported too early'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    # the layering itself (no import of planners or eval) is import-linter's contract:
    # tests/test_architecture.py


def test_solver_val_drift_runs_the_localizer_over_every_val_episode(cache_dir: Path, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from localizers.implicit.solver_val import main, val_drift

    split, episode = np.load(cache_dir / "split.npy"), np.load(cache_dir / "episode.npy")
    r = val_drift(cache_dir, {"keyframe_translation": 0.1}, progress=False)
    assert r["episodes"] == len(np.unique(episode[split == 1])) and r["frames"] == int((split == 1).sum())
    assert r["config"] == {"keyframe_translation": 0.1} and 0 <= r["lost"] <= r["frames"]
    assert r["measured"] == sum(np.isfinite(x["drift_pct"]) for x in r["rows"])
    if r["measured"]:
        assert 0 <= r["drift_pct"] < 100
    mount = np.load(cache_dir / "mount.npy")
    for row in r["rows"]:  # each row carries its episode's true mount, and the bands partition the measured rows
        first = np.nonzero(episode == row["episode"])[0][0]
        assert row["mount_height_m"] == pytest.approx(mount[first, 0])
    assert sum(b["episodes"] for b in r["by_mount"].values()) == r["measured"]
    assert main(["--data", str(cache_dir), "--config", "{}", "--rows"]) == 0
    out = capsys.readouterr().out
    assert "lost" in out and "by mount: low" in out and "mount_height_m" in out
    with pytest.raises(FileNotFoundError, match="no meta.json"):
        val_drift(tmp_path, {}, progress=False)
