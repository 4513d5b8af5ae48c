"""Every localizer repeats run to run: the same job in two processes gives the same bytes.

Open3D's tensor RGB-D odometry built its image pyramid with IPP, whose Gaussian pyramid rounds with
the alignment of its buffers: the same job gave one of a few trajectories by process
(:mod:`localizers.rgbd_pyramid`). The pyramid is now built in numpy; these tests run ``logogeo
drift`` in fresh processes (serial, alone and beside other localizers, and in a worker process) and
compare the trajectory files byte for byte and the ATE to the last digit. They read 20 frames of
../shared/data/7scenes_500 (skipped without it); the pyramid's agreement with Open3D's own steps is
checked on generated images.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests._shared import ROOT, require

pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = require("7scenes_500")
    dst = tmp_path_factory.mktemp("clip") / "7scenes_20"
    dst.mkdir()
    (dst / "camera-intrinsics.txt").write_bytes((src / "camera-intrinsics.txt").read_bytes())
    for i in range(20):
        for ext in ("color.jpg", "depth.png", "pose.txt"):
            (dst / f"frame-{i:06d}.{ext}").symlink_to(src / f"frame-{i:06d}.{ext}")
    return dst


def _drift(clip: Path, out: Path, names: str, workers: int = 1) -> dict[str, dict]:
    """``logogeo drift`` in a fresh process: {localizer: (row, trajectory bytes)}."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "eval.cli", "drift", "-d", str(clip), "-l", names, "-o", str(out), "--no-plots",
           "--workers", str(workers)]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = json.loads((out / "results.json").read_text())
    return {row["localizer"]: {"ate": row["ate_rmse_m"], "lost": row["lost_frames"],
                               "bytes": (out / "trajectories" / row["sequence"] / row["trajectory_file"]).read_bytes()}
            for row in rows}


@pytest.mark.slow
@pytest.mark.data
def test_the_same_drift_job_gives_the_same_bytes_in_other_processes_and_company(clip: Path, tmp_path: Path) -> None:
    alone = _drift(clip, tmp_path / "a", "open3d-rgbd")
    again = _drift(clip, tmp_path / "b", "open3d-rgbd")
    grid = _drift(clip, tmp_path / "c", "kiss-icp,open3d-rgbd,pose-graph", workers=2)  # in worker processes
    serial = _drift(clip, tmp_path / "d", "pose-graph,kiss-icp")
    assert alone["open3d-rgbd"] == again["open3d-rgbd"] == grid["open3d-rgbd"]
    for name in ("pose-graph", "kiss-icp"):
        assert grid[name] == serial[name], name
    assert all(v["lost"] == 0 for v in grid.values())


def test_the_numpy_pyramid_matches_open3d_steps_to_float32_rounding() -> None:
    """Intensity, Gaussian pyramid and Sobel agree with Open3D's own (IPP) to a few float32 ulps."""
    import open3d as o3d

    from localizers.rgbd_pyramid import build_pyramid, gray, pyr_down, sobel

    rng = np.random.default_rng(3)
    color = rng.random((96, 128, 3), dtype=np.float32)
    img = o3d.t.geometry.Image(color).rgb_to_gray()
    g = gray(color)
    np.testing.assert_allclose(g, img.as_tensor().numpy()[..., 0], atol=1e-6)
    np.testing.assert_allclose(pyr_down(g), img.pyrdown().as_tensor().numpy()[..., 0], atol=1e-6)
    dx, dy = img.filter_sobel()
    mdx, mdy = sobel(g)
    np.testing.assert_allclose(mdx, dx.as_tensor().numpy()[..., 0], atol=1e-5)
    np.testing.assert_allclose(mdy, dy.as_tensor().numpy()[..., 0], atol=1e-5)
    depth = (1.0 + rng.random((96, 128), dtype=np.float32)).astype(np.float32)
    depth[10:20, 30:40] = 0.0
    K = np.array([[100.0, 0, 64], [0, 100.0, 48], [0, 0, 1]])
    levels = build_pyramid(color, depth, K, 3, 3.0, 0.07)
    assert [lv.depth.shape[:2] for lv in levels] == [(24, 32), (48, 64), (96, 128)]  # coarsest first
    assert np.isnan(levels[-1].depth[15, 35, 0]) and np.isnan(levels[-1].vertex[15, 35]).all()
    np.testing.assert_allclose(levels[0].K[0, 0], 25.0)


def test_the_pyramid_repeats_bit_for_bit_whatever_the_buffer_alignment() -> None:
    from localizers.rgbd_pyramid import build_pyramid

    rng = np.random.default_rng(4)
    color = rng.random((60, 80, 3), dtype=np.float32)
    depth = (0.5 + 2 * rng.random((60, 80), dtype=np.float32)).astype(np.float32)
    K = np.array([[70.0, 0, 40], [0, 70.0, 30], [0, 0, 1]])

    def shifted(a: np.ndarray, offset: int) -> np.ndarray:  # the same values at another address alignment
        buf = np.empty(a.nbytes + 128, np.uint8)
        start = (-buf.ctypes.data) % 64 + offset
        out = buf[start:start + a.nbytes].view(a.dtype).reshape(a.shape)
        out[...] = a
        return out

    ref = build_pyramid(color, depth, K, 3, 3.0, 0.07)
    for off in (4, 8, 20):
        got = build_pyramid(shifted(color, off), shifted(depth, off), K, 3, 3.0, 0.07)
        for a, b in zip(ref, got, strict=True):
            for f in ("depth", "intensity", "vertex", "depth_dx", "intensity_dy"):
                assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), (off, f)
