"""Tests for logogeo.io: frames, sequences, the four readers and the project's writer."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from logogeo.camera import PinholeCamera, depth_to_uint16
from logogeo.io import (
    InMemorySequence,
    RGBDFrame,
    RGBDSequence,
    SequenceError,
    detect_layout,
    read_interndata,
    read_sequence,
    read_seven_scenes,
    read_tum_rgbd,
    write_sequence,
)
from logogeo.io._images import write_depth_png, write_rgb_png
from logogeo.io._util import associate_timestamps
from logogeo.lie import SE2, SE3
from logogeo.mount import CameraMount
from logogeo.trajectory import Trajectory, write_tum

from _shared import require

ROOT = Path(__file__).resolve().parents[1]




CAM = PinholeCamera(40.0, 41.0, 15.5, 11.5, 32, 24)


def make_frames(n: int = 6, seed: int = 0, with_pose=lambda i: True) -> list[RGBDFrame]:
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
        depth = rng.uniform(0.2, 12.0, (24, 32)).astype(np.float32)
        depth[0, :5] = 0.0  # invalid pixels stay invalid
        pose = SE3.exp(rng.normal(scale=0.7, size=6)) if with_pose(i) else None
        frames.append(RGBDFrame(1.5 + i / 30.0, rgb, depth, CAM, pose, i))
    return frames


# ---------------------------------------------------------------------------------------------
# RGBDFrame
# ---------------------------------------------------------------------------------------------


class TestRGBDFrame:
    def test_valid_frame_is_read_only_and_converts_float64(self):
        rgb = np.zeros((24, 32, 3), np.uint8)
        depth = np.ones((24, 32), np.float64)
        f = RGBDFrame(np.float32(2.5), rgb, depth, CAM, SE3.identity(), np.int64(3))
        assert f.depth.dtype == np.float32 and f.index == 3 and isinstance(f.index, int)
        assert isinstance(f.timestamp, float) and f.width == 32 and f.height == 24
        with pytest.raises(ValueError):
            f.rgb[0, 0, 0] = 1
        rgb[0, 0, 0] = 7  # the caller's array stays writable
        assert "RGBDFrame(index=3" in repr(f)
        with pytest.raises(AttributeError):
            f.index = 4  # type: ignore[misc]

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(rgb=np.zeros((24, 32), np.uint8)), r"rgb must have shape \(H, W, 3\)"),
            (dict(rgb=np.zeros((24, 32, 3), np.float32)), "rgb must have dtype uint8"),
            (dict(depth=np.zeros((24, 31), np.float32)), "depth must have shape"),
            (dict(depth=np.zeros((24, 32), np.uint16)), "depth_to_metres"),
            (dict(depth=np.full((24, 32), np.nan, np.float32)), "finite and >= 0"),
            (dict(depth=np.full((24, 32), -1.0, np.float32)), "finite and >= 0"),
            (dict(camera=PinholeCamera(40.0, 40.0, 16.0, 12.0, 64, 48)), "camera is 64x48"),
            (dict(timestamp=float("inf")), "finite"),
        ],
    )
    def test_bad_values(self, kwargs, match):
        base = dict(
            timestamp=0.0, rgb=np.zeros((24, 32, 3), np.uint8), depth=np.zeros((24, 32), np.float32), camera=CAM
        )
        base.update(kwargs)
        with pytest.raises(ValueError, match=match):
            RGBDFrame(**base)

    def test_bad_types(self):
        rgb, depth = np.zeros((24, 32, 3), np.uint8), np.zeros((24, 32), np.float32)
        with pytest.raises(TypeError, match="T_world_cam must be an SE3"):
            RGBDFrame(0.0, rgb, depth, CAM, np.eye(4))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="single pose"):
            RGBDFrame(0.0, rgb, depth, CAM, SE3.identity(shape=(2,)))
        with pytest.raises(TypeError, match="rgb must be a numpy array"):
            RGBDFrame(0.0, [[1]], depth, CAM)  # type: ignore[arg-type]
        with pytest.raises(TypeError, match="index must be an integer"):
            RGBDFrame(0.0, rgb, depth, CAM, None, 1.5)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# the project's own layout: write_sequence + read_sequence
# ---------------------------------------------------------------------------------------------


def full_meta(n: int) -> dict:
    return {
        "name": "episode_7",
        "mount": CameraMount(0.45, 0.3, 0.1),
        "scene_family": "apartment",
        "seed": 7,
        "goal": np.array([3.0, -1.0]),
        "expert_path": np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.2], [3.0, -1.0, 0.0]]),
        "chassis_poses": SE2.from_xytheta(np.linspace(0, 1, n), np.zeros(n), np.linspace(0, 0.5, n)),
        "success": True,
        "stats": {"collisions": np.int64(0), "spl": np.float32(0.5), "hist": np.arange(3)},
    }


@pytest.mark.parametrize("backend", ["cv2", "pil"])
def test_project_roundtrip(tmp_path, monkeypatch, backend):
    monkeypatch.setenv("LOGOGEO_IMAGE_BACKEND", backend)
    frames = make_frames(6, with_pose=lambda i: i != 2)
    meta = full_meta(6)
    out = write_sequence(tmp_path / "ep", frames, meta)
    assert out == tmp_path / "ep"
    assert sorted(os.listdir(out)) == ["depth", "depth.txt", "groundtruth.txt", "logogeo.json", "rgb", "rgb.txt"]
    assert not list(tmp_path.glob("*.tmp-*"))
    assert detect_layout(out) == "logogeo"

    other = "pil" if backend == "cv2" else "cv2"
    monkeypatch.setenv("LOGOGEO_IMAGE_BACKEND", other)  # files readable by the other library
    seq = read_sequence(out)
    assert isinstance(seq, RGBDSequence) and len(seq) == 6
    assert seq.name == "episode_7" and seq.path == out
    assert seq.camera == CAM
    assert seq.mount == CameraMount(0.45, 0.3, 0.1)
    assert seq.meta["layout"] == "logogeo" and seq.meta["depth_scale"] == 5000.0
    assert seq.meta["scene_family"] == "apartment" and seq.meta["seed"] == 7
    np.testing.assert_array_equal(seq.meta["goal"], [3.0, -1.0])
    np.testing.assert_array_equal(seq.meta["expert_path"], meta["expert_path"])
    np.testing.assert_allclose(seq.meta["chassis_poses"], meta["chassis_poses"].xytheta, atol=1e-12)
    assert seq.meta["success"] is True
    assert seq.meta["stats"] == {"collisions": 0, "spl": 0.5, "hist": [0, 1, 2]}
    np.testing.assert_allclose(seq.timestamps, [f.timestamp for f in frames], atol=1e-6)

    for orig, got in zip(frames, seq):
        assert got.index == orig.index
        assert abs(got.timestamp - orig.timestamp) <= 1e-6
        np.testing.assert_array_equal(got.rgb, orig.rgb)
        assert got.depth.dtype == np.float32
        assert np.abs(got.depth - orig.depth).max() <= 0.5 / 5000 + 1e-6
        assert np.array_equal(got.depth == 0, orig.depth == 0)
        if orig.T_world_cam is None:
            assert got.T_world_cam is None
        else:
            np.testing.assert_allclose(got.T_world_cam.as_matrix(), orig.T_world_cam.as_matrix(), atol=1e-9)
    gt = seq.groundtruth
    assert isinstance(gt, Trajectory) and len(gt) == 5
    np.testing.assert_allclose(gt.timestamps, [f.timestamp for f in frames if f.T_world_cam is not None], atol=1e-6)

    # indexing and lazy slices
    assert seq[-1].index == 5
    sub = seq[1:5:2]
    assert isinstance(sub, RGBDSequence) and len(sub) == 2 and [f.index for f in sub] == [1, 3]
    assert sub.camera == CAM and sub.mount == seq.mount and len(sub.groundtruth) == 2
    assert seq[2:3].groundtruth is None
    assert seq.pose(2) is None and seq.pose(3) is not None
    with pytest.raises(IndexError):
        seq[6]
    with pytest.raises(TypeError):
        seq["a"]  # type: ignore[index]
    assert "frames=6" in repr(seq)


def test_project_without_poses_or_meta(tmp_path):
    frames = make_frames(3, with_pose=lambda i: False)
    write_sequence(tmp_path / "s", iter(frames))  # any iterable, meta optional
    assert not (tmp_path / "s" / "groundtruth.txt").exists()
    seq = read_sequence(tmp_path / "s")
    assert seq.groundtruth is None and seq.mount is None and seq.name == "s"
    assert seq.meta["goal"] is None and seq.meta["seed"] is None
    seq2 = read_sequence(tmp_path / "s", camera=CAM.scaled(1.0), name="other")
    assert seq2.name == "other"


def test_project_tum_files_are_standard(tmp_path):
    """Other TUM tools can read the written folder; logogeo reads it as TUM without the sidecar."""
    frames = make_frames(4)
    write_sequence(tmp_path / "s", frames, {}, depth_scale=5000.0)
    shutil.copytree(tmp_path / "s", tmp_path / "rgbd_dataset_freiburg3_copy")
    (tmp_path / "rgbd_dataset_freiburg3_copy" / "logogeo.json").unlink()
    seq = read_sequence(tmp_path / "rgbd_dataset_freiburg3_copy", camera=CAM)
    assert seq.meta["layout"] == "tum" and len(seq) == 4
    np.testing.assert_array_equal(seq[1].rgb, frames[1].rgb)
    np.testing.assert_allclose(seq[1].T_world_cam.as_matrix(), frames[1].T_world_cam.as_matrix(), atol=1e-9)


class TestWriteErrors:
    def test_interrupted_write_leaves_nothing(self, tmp_path):
        frames = make_frames(4)

        def gen():
            yield frames[0]
            yield frames[1]
            raise RuntimeError("simulated crash")

        with pytest.raises(RuntimeError, match="simulated crash"):
            write_sequence(tmp_path / "ep", gen(), {})
        assert list(tmp_path.iterdir()) == []

    def test_killed_write_is_refused(self, tmp_path):
        write_sequence(tmp_path / "ep", make_frames(2), {})
        # what a killed process leaves: the temporary folder, even with its list files
        os.rename(tmp_path / "ep", tmp_path / "ep.tmp-4242")
        with pytest.raises(SequenceError, match="temporary folder"):
            read_sequence(tmp_path / "ep.tmp-4242")

    def test_existing_path(self, tmp_path):
        write_sequence(tmp_path / "ep", make_frames(2), {"seed": 1})
        with pytest.raises(FileExistsError, match="overwrite=True"):
            write_sequence(tmp_path / "ep", make_frames(3), {})
        write_sequence(tmp_path / "ep", make_frames(3), {"seed": 2}, overwrite=True)
        seq = read_sequence(tmp_path / "ep")
        assert len(seq) == 3 and seq.meta["seed"] == 2
        assert sorted(p.name for p in tmp_path.iterdir()) == ["ep"]

    def test_bad_frames(self, tmp_path):
        f = make_frames(3)
        with pytest.raises(ValueError, match="no frames"):
            write_sequence(tmp_path / "a", [], {})
        with pytest.raises(ValueError, match="is not after"):
            write_sequence(tmp_path / "b", [f[1], f[0]], {})
        other = RGBDFrame(9.0, f[0].rgb, f[0].depth, PinholeCamera(1.0, 1.0, 16.0, 12.0, 32, 24))
        with pytest.raises(ValueError, match="camera"):
            write_sequence(tmp_path / "c", [f[0], other], {})
        with pytest.raises(TypeError, match="RGBDFrame"):
            write_sequence(tmp_path / "d", [object()], {})  # type: ignore[list-item]
        with pytest.raises(ValueError, match="chassis_poses"):
            write_sequence(tmp_path / "e", f, {"chassis_poses": np.zeros((2, 3))})
        with pytest.raises(TypeError, match="cannot be stored in JSON"):
            write_sequence(tmp_path / "f", f, {"thing": object()})
        with pytest.raises(ValueError, match="non-finite"):
            write_sequence(tmp_path / "g", f, {"x": float("nan")})
        with pytest.raises(ValueError, match="goal"):
            write_sequence(tmp_path / "h", f, {"goal": [1.0]})
        assert list(tmp_path.iterdir()) == []

    def test_depth_overflow(self, tmp_path):
        f = make_frames(1)[0]
        far = np.array(f.depth)
        far[5, 5] = 20.0  # beyond 65535 / 5000 = 13.1 m
        frame = RGBDFrame(0.0, f.rgb, far, CAM)
        with pytest.raises(ValueError, match="overflow"):
            write_sequence(tmp_path / "a", [frame], {})
        write_sequence(tmp_path / "b", [frame], {}, depth_overflow="invalid")
        assert read_sequence(tmp_path / "b")[0].depth[5, 5] == 0.0
        write_sequence(tmp_path / "c", [frame], {}, depth_scale=1000.0)  # mm: 65 m range
        d = read_sequence(tmp_path / "c")[0].depth
        assert d[5, 5] == pytest.approx(20.0) and np.abs(d - far).max() <= 0.5e-3 + 1e-6


class TestProjectReadErrors:
    @pytest.fixture
    def seq_dir(self, tmp_path) -> Path:
        return write_sequence(tmp_path / "ep", make_frames(3), {})

    def test_bad_json(self, seq_dir):
        (seq_dir / "logogeo.json").write_text('{"format": "logogeo-sequence", ')
        with pytest.raises(SequenceError, match=r"invalid JSON at line 1"):
            read_sequence(seq_dir)

    def test_wrong_format_and_version(self, seq_dir):
        side = json.loads((seq_dir / "logogeo.json").read_text())
        (seq_dir / "logogeo.json").write_text(json.dumps({**side, "version": 99}))
        with pytest.raises(SequenceError, match="unsupported sidecar version"):
            read_sequence(seq_dir)
        (seq_dir / "logogeo.json").write_text(json.dumps({**side, "format": "x"}))
        with pytest.raises(SequenceError, match="'format'"):
            read_sequence(seq_dir)
        (seq_dir / "logogeo.json").write_text(json.dumps({**side, "num_frames": 5}))
        with pytest.raises(SequenceError, match="says 5 frames"):
            read_sequence(seq_dir)

    def test_missing_list_and_frame_files(self, seq_dir):
        victim = sorted((seq_dir / "depth").iterdir())[1]
        victim.unlink()
        with pytest.raises(FileNotFoundError, match=f"depth/{victim.name}"):
            read_sequence(seq_dir)
        (seq_dir / "depth.txt").unlink()
        with pytest.raises(SequenceError, match="depth.txt is missing"):
            read_sequence(seq_dir)


# ---------------------------------------------------------------------------------------------
# TUM RGB-D
# ---------------------------------------------------------------------------------------------


def make_tum_folder(folder: Path, rng: np.random.Generator, n: int = 40, size=(64, 48)) -> dict:
    """A TUM folder with jittered 30 Hz colour, offset depth (some dropped, an extra one), and
    100 Hz ground truth that starts late. Frame k's colour is value k and its depth (k+1) cm."""
    w, h = size
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    t0 = 1305031102.0
    rgb_ts = t0 + np.arange(n) / 30.0 + rng.uniform(-0.003, 0.003, n)
    depth_ts = rgb_ts + rng.uniform(-0.012, 0.012, n)
    dropped = {5, 17}
    rgb_lines, depth_lines = ["# color images\n# timestamp filename\n"], ["# depth maps\n"]
    # write rgb.txt out of order to check sorting
    for k in list(range(n))[::-1]:
        name = f"rgb/{rgb_ts[k]:.6f}.png"
        write_rgb_png(folder / name, np.full((h, w, 3), k, np.uint8))
        rgb_lines.append(f"{rgb_ts[k]:.6f} {name}\n")
    for k in range(n):
        if k in dropped:
            continue
        name = f"depth/{depth_ts[k]:.6f}.png"
        write_depth_png(folder / name, depth_to_uint16(np.full((h, w), (k + 1) * 0.01, np.float32), 5000.0))
        depth_lines.append(f"{depth_ts[k]:.6f} {name}\n")
    extra = depth_ts[-1] + 0.5  # a depth image with no colour partner
    write_depth_png(folder / f"depth/{extra:.6f}.png", np.zeros((h, w), np.uint16))
    depth_lines.append(f"{extra:.6f} depth/{extra:.6f}.png\n")
    (folder / "rgb.txt").write_text("".join(rgb_lines))
    (folder / "depth.txt").write_text("".join(depth_lines))

    gt_ts = np.arange(rgb_ts[min(10, n // 2)] - 0.004, rgb_ts[-1] + 0.1, 0.01)
    gt_ts = gt_ts + rng.uniform(-0.001, 0.001, gt_ts.size)
    gt = Trajectory(gt_ts, SE3.exp(rng.normal(size=(gt_ts.size, 6))))
    write_tum(folder / "groundtruth.txt", gt)
    return {"rgb_ts": rgb_ts, "depth_ts": depth_ts, "dropped": dropped, "gt": gt}


def test_tum_association(tmp_path):
    rng = np.random.default_rng(3)
    folder = tmp_path / "rgbd_dataset_freiburg2_xyz"
    info = make_tum_folder(folder, rng)
    assert detect_layout(folder) == "tum"
    seq = read_sequence(folder)
    n = 40
    kept = [k for k in range(n) if k not in info["dropped"]]
    assert len(seq) == len(kept) and seq.meta["unmatched_rgb"] == 2 and seq.meta["layout"] == "tum"
    # Freiburg 2 calibration, resized from 640x480 to the 64x48 images
    assert seq.meta["sensor"] == 2 and seq.meta["camera_source"] == "freiburg"
    assert (seq.camera.width, seq.camera.height) == (64, 48)
    assert seq.camera.fx == pytest.approx(520.9 / 10) and seq.camera.fy == pytest.approx(521.0 / 10)
    np.testing.assert_allclose(seq.timestamps, info["rgb_ts"][kept])
    gt = info["gt"]
    for pos in (0, 9, 10, 25, len(seq) - 1):
        f = seq[pos]
        k = kept[pos]
        assert int(f.rgb[0, 0, 0]) == k
        assert f.depth[3, 3] == pytest.approx((k + 1) * 0.01, abs=1e-4)  # the right depth image
        j = int(np.argmin(np.abs(gt.timestamps - f.timestamp)))
        if abs(gt.timestamps[j] - f.timestamp) < 0.02:
            np.testing.assert_allclose(f.T_world_cam.as_matrix(), gt.matrices[j], atol=1e-9)
        else:
            assert f.T_world_cam is None
    assert seq[0].T_world_cam is None  # ground truth starts at rgb frame 10
    assert len(seq.groundtruth) == sum(1 for k in kept if k >= 10)

    override = PinholeCamera(50.0, 50.0, 32.0, 24.0, 64, 48)
    seq2 = read_tum_rgbd(folder, camera=override, max_diff=0.001)
    assert seq2.camera == override and seq2.meta["camera_source"] == "option"
    assert len(seq2) < len(seq)  # a tight tolerance drops pairs


def test_tum_errors(tmp_path):
    rng = np.random.default_rng(4)
    folder = tmp_path / "fr1_desk"
    make_tum_folder(folder, rng, n=8)
    seq = read_sequence(folder)
    assert seq.meta["sensor"] == 1 and seq.camera.cx == pytest.approx((318.6 + 0.5) / 10 - 0.5)
    victim = folder / seq.meta["rgb_files"][3]
    victim.unlink()
    with pytest.raises(FileNotFoundError, match=victim.name):
        read_sequence(folder)
    (folder / "rgb.txt").write_text("1.0 rgb/a.png\nnot-a-number rgb/b.png\n")
    with pytest.raises(SequenceError, match=r"rgb.txt:2: bad timestamp"):
        read_sequence(folder)
    with pytest.raises(TypeError, match="fps"):
        read_sequence(folder, fps=30)


def test_associate_timestamps_is_one_to_one():
    a = np.array([0.0, 0.01, 0.1, 0.2])
    b = np.array([0.004, 0.105, 0.5])
    ia, ib = associate_timestamps(a, b, 0.02)
    assert ia.tolist() == [0, 2] and ib.tolist() == [0, 1]  # 0.004 goes to its nearest, once
    ia, ib = associate_timestamps(a, np.array([]), 0.02)
    assert ia.size == ib.size == 0


# ---------------------------------------------------------------------------------------------
# 7-Scenes
# ---------------------------------------------------------------------------------------------


@pytest.mark.data
def test_seven_scenes_shared_data():
    folder = require("7scenes_500")
    seq = read_sequence(folder)
    assert seq.meta["layout"] == "7scenes" and len(seq) == 500
    assert seq.camera == PinholeCamera(585.0, 585.0, 320.0, 240.0, 640, 480)
    assert seq.mount is None and len(seq.groundtruth) == 500
    np.testing.assert_allclose(seq.timestamps[:3], [0.0, 1 / 30, 2 / 30])
    f = seq[123]
    assert f.index == 123 and f.rgb.shape == (480, 640, 3) and f.depth.shape == (480, 640)
    assert f.depth.dtype == np.float32
    valid = f.depth[f.depth > 0]
    assert valid.size > 0.5 * f.depth.size and 0.3 < np.median(valid) < 5.0  # metres, not mm
    M = np.loadtxt(folder / "frame-000123.pose.txt")
    # KinectFusion rotations are orthonormal to ~2e-4 only; the reader projects them onto SO(3)
    np.testing.assert_allclose(f.T_world_cam.as_matrix(), M, atol=3e-4)
    np.testing.assert_allclose(f.T_world_cam.translation, M[:3, 3], atol=1e-12)
    assert f.rgb.std() > 10  # a real image


def test_seven_scenes_synthetic(tmp_path):
    numbers = [7, 8, 12, 100]
    rng = np.random.default_rng(5)
    poses = SE3.exp(rng.normal(size=(4, 6))).as_matrix()
    for k, n in enumerate(numbers):
        write_rgb_png(tmp_path / f"frame-{n:06d}.color.png", np.full((12, 16, 3), k, np.uint8))
        raw = np.full((12, 16), 1000 + k, np.uint16)
        raw[0, 0] = 65535
        write_depth_png(tmp_path / f"frame-{n:06d}.depth.png", raw)
        np.savetxt(tmp_path / f"frame-{n:06d}.pose.txt", poses[k])
    seq = read_seven_scenes(tmp_path, fps=10.0)
    assert seq.meta["frame_numbers"] == numbers and seq.meta["camera_source"] == "default"
    assert seq.camera.fx == pytest.approx(585.0 * 16 / 640)
    np.testing.assert_allclose(seq.timestamps, np.array(numbers) / 10.0)
    f = seq[3]
    assert int(f.rgb[1, 1, 0]) == 3 and f.depth[0, 0] == 0.0 and f.depth[1, 1] == pytest.approx(1.003)
    np.testing.assert_allclose(f.T_world_cam.as_matrix(), poses[3], atol=1e-9)

    (tmp_path / "frame-000012.pose.txt").write_text("inf inf inf inf\n" * 4)  # a lost track
    seq = read_sequence(tmp_path)
    assert seq[2].T_world_cam is None and len(seq.groundtruth) == 3
    (tmp_path / "frame-000012.pose.txt").write_text("1 2 3\n")
    with pytest.raises(SequenceError, match="frame-000012.pose.txt"):
        read_sequence(tmp_path)
    (tmp_path / "frame-000012.pose.txt").write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(SequenceError, match="not a rigid transform"):
        read_sequence(tmp_path)
    (tmp_path / "frame-000008.depth.png").unlink()
    with pytest.raises(FileNotFoundError, match="frame-000008.depth.png"):
        read_sequence(tmp_path)


# ---------------------------------------------------------------------------------------------
# InternData-N1
# ---------------------------------------------------------------------------------------------


def make_interndata(
    folder: Path, rng: np.random.Generator, n: int = 5, *, quat: bool, extrinsic, intrinsic, stamps=None
):
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    poses = SE3.exp(rng.normal(size=(n, 6)))
    for k in range(n):
        write_rgb_png(folder / "rgb" / f"{k}.png", np.full((12, 16, 3), 10 * k, np.uint8))
        write_depth_png(folder / "depth" / f"{k}.png", np.full((12, 16), 10000 * (k + 1), np.uint16))
    traj = (
        np.concatenate([poses.translation, poses.quat_xyzw], axis=1).tolist()
        if quat
        else poses.as_matrix().tolist()
    )
    data = {"camera_trajectory": traj, "camera_intrinsic": intrinsic, "task": "pointgoal"}
    if extrinsic is not None:
        data["camera_extrinsic"] = np.asarray(extrinsic).tolist()
    if stamps is not None:
        data["timestamps"] = list(stamps)
    (folder / "data.json").write_text(json.dumps(data))
    return poses


@pytest.mark.parametrize("quat", [True, False])
def test_interndata(tmp_path, quat):
    rng = np.random.default_rng(6)
    mount = CameraMount(0.6, 0.25, 0.15)
    K = [[20.0, 0, 8.0], [0, 21.0, 6.0], [0, 0, 1]]
    poses = make_interndata(tmp_path / "traj", rng, quat=quat, extrinsic=mount.matrix_cam_base, intrinsic=K)
    assert detect_layout(tmp_path / "traj") == "interndata"
    seq = read_sequence(tmp_path / "traj")
    assert seq.meta["layout"] == "interndata" and len(seq) == 5
    assert seq.camera == PinholeCamera(20.0, 21.0, 8.0, 6.0, 16, 12)
    assert seq.meta["extrinsic_convention"] == "T_cam_base"
    assert seq.mount is not None
    assert seq.mount.height == pytest.approx(0.6) and seq.mount.pitch == pytest.approx(0.25)
    assert seq.mount.forward == pytest.approx(0.15)
    np.testing.assert_allclose(seq.timestamps, np.arange(5) / 10.0)
    f = seq[2]
    assert int(f.rgb[0, 0, 0]) == 20 and f.depth[0, 0] == pytest.approx(3.0)
    np.testing.assert_allclose(f.T_world_cam.as_matrix(), poses.as_matrix()[2], atol=1e-9)
    assert seq.meta["data_json"] == {"task": "pointgoal"}


def test_interndata_extrinsic_variants(tmp_path):
    rng = np.random.default_rng(7)
    mount = CameraMount(0.5, 0.1)
    intr = {"fx": 20.0, "fy": 20.0, "cx": 8.0, "cy": 6.0}
    # given the other way round (T_base_cam): auto-detected
    stamps = [0.0, 0.2, 0.3, 0.5, 0.9]
    make_interndata(tmp_path / "a", rng, quat=True, extrinsic=mount.matrix_base_cam, intrinsic=intr, stamps=stamps)
    seq = read_sequence(tmp_path / "a")
    assert seq.meta["extrinsic_convention"] == "T_base_cam"
    assert seq.mount.height == pytest.approx(0.5) and seq.mount.pitch == pytest.approx(0.1)
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.2, 0.3, 0.5, 0.9])
    np.testing.assert_allclose(seq.meta["T_cam_base"], mount.matrix_cam_base, atol=1e-12)
    # a yawed camera is no yaw-free mount: keep the matrix
    yaw = SE3.from_rotation_translation(
        __import__("logogeo.lie", fromlist=["SO3"]).SO3.from_z_radians(0.3), np.zeros(3)
    ).as_matrix()
    extrinsic = mount.matrix_cam_base @ np.linalg.inv(yaw)
    make_interndata(tmp_path / "b", rng, quat=False, extrinsic=extrinsic, intrinsic=intr)
    seq = read_sequence(tmp_path / "b")
    assert seq.mount is None and np.asarray(seq.meta["T_cam_base"]).shape == (4, 4)
    # no extrinsic at all
    make_interndata(tmp_path / "c", rng, quat=True, extrinsic=None, intrinsic=intr)
    seq = read_interndata(tmp_path / "c", fps=5.0)
    assert seq.mount is None and "T_cam_base" not in seq.meta and seq.timestamps[1] == pytest.approx(0.2)


def test_interndata_errors(tmp_path):
    rng = np.random.default_rng(8)
    folder = tmp_path / "t"
    make_interndata(folder, rng, quat=True, extrinsic=None, intrinsic=[[20, 0, 8], [0, 20, 6], [0, 0, 1]])
    (folder / "depth" / "3.png").unlink()
    with pytest.raises(FileNotFoundError, match=r"depth/3.png"):
        read_sequence(folder)
    data = json.loads((folder / "data.json").read_text())
    write_depth_png(folder / "depth" / "3.png", np.zeros((12, 16), np.uint16))
    (folder / "data.json").write_text(json.dumps({**data, "camera_trajectory": data["camera_trajectory"][:3]}))
    with pytest.raises(SequenceError, match="has 3 poses"):
        read_sequence(folder)
    (folder / "data.json").write_text(json.dumps({k: v for k, v in data.items() if k != "camera_intrinsic"}))
    with pytest.raises(SequenceError, match="camera_intrinsic"):
        read_sequence(folder)
    (folder / "data.json").write_text(json.dumps({**data, "camera_trajectory": [[1, 2, 3]] * 5}))
    with pytest.raises(SequenceError, match=r"\[x, y, z, qx, qy, qz, qw\]"):
        read_sequence(folder)
    (folder / "data.json").write_text("{not json")
    with pytest.raises(SequenceError, match="invalid JSON"):
        read_sequence(folder)


# ---------------------------------------------------------------------------------------------
# detection, options, imports
# ---------------------------------------------------------------------------------------------


def test_read_sequence_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        read_sequence(tmp_path / "nope")
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(NotADirectoryError):
        read_sequence(tmp_path / "file.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SequenceError, match="logogeo.json.*rgb.txt.*frame-XXXXXX.*data.json"):
        read_sequence(tmp_path / "empty")
    (tmp_path / "empty" / "notes.md").write_text("x")
    with pytest.raises(SequenceError, match="found notes.md"):
        read_sequence(tmp_path / "empty")
    with pytest.raises(ValueError, match="unknown layout"):
        read_sequence(tmp_path / "empty", layout="kitti")
    write_sequence(tmp_path / "ep", make_frames(2), {})
    with pytest.raises(TypeError, match="max_diff"):
        read_sequence(tmp_path / "ep", max_diff=0.1)
    seq = read_sequence(tmp_path / "ep", layout="tum", camera=CAM)  # forced layout
    assert seq.meta["layout"] == "tum"


# (that `import logogeo.io` loads numpy only is checked in tests/test_architecture.py)


def test_image_backend_missing_names_what_to_install(monkeypatch):
    import logogeo.io._images as images

    monkeypatch.delenv("LOGOGEO_IMAGE_BACKEND", raising=False)
    monkeypatch.setitem(sys.modules, "cv2", None)  # None in sys.modules: the import fails
    monkeypatch.setitem(sys.modules, "PIL", None)
    images._load_backend.cache_clear()
    try:
        with pytest.raises(ImportError, match=r"pip install pillow.*logogeo\[opencv\]"):
            images.backend()
    finally:
        images._load_backend.cache_clear()


def test_sequence_is_renamed_rgbd_sequence():
    import logogeo
    import logogeo.io

    with pytest.raises(AttributeError, match="RGBDSequence"):
        logogeo.io.Sequence  # noqa: B018
    with pytest.raises(AttributeError):
        logogeo.Sequence  # noqa: B018
    assert logogeo.RGBDSequence is RGBDSequence and "Sequence" not in logogeo.io.__all__


def test_in_memory_sequence_and_copy(tmp_path):
    frames = make_frames(4, with_pose=lambda i: i % 2 == 0)
    mem = InMemorySequence(frames, name="mem", mount=CameraMount(0.4, 0.2), meta={"seed": 3})
    assert len(mem) == 4 and mem.meta["layout"] == "memory" and mem[1].T_world_cam is None
    assert len(mem.groundtruth) == 2 and mem[1:][0].index == 1
    np.testing.assert_array_equal(mem[2].depth, frames[2].depth)
    # an RGBDSequence is an iterable of frames: copy it with its metadata and mount
    write_sequence(tmp_path / "copy", mem, {**mem.meta, "mount": mem.mount})
    back = read_sequence(tmp_path / "copy")
    assert back.mount == mem.mount and back.meta["seed"] == 3 and back.name == "copy"
    assert len(back.groundtruth) == 2
    with pytest.raises(ValueError, match="at least one frame"):
        InMemorySequence([])


def test_frames_are_read_on_access(tmp_path, monkeypatch):
    import logogeo
    import logogeo.io._images as images

    write_sequence(tmp_path / "ep", make_frames(5), {})
    calls = []
    real = images.read_rgb
    monkeypatch.setattr(images, "read_rgb", lambda p: calls.append(Path(p).name) or real(p))
    seq = logogeo.read_sequence(tmp_path / "ep")
    assert calls == [] and len(seq.groundtruth) == 5  # opening and ground truth read no image
    seq[3]
    assert len(calls) == 1
    assert sum(1 for _ in seq[::2]) == 3 and len(calls) == 4
