"""open3d-model: depth frame-to-model tracking against Open3D's TSDF voxel-block model."""

from __future__ import annotations

import numpy as np
import pytest

import localizers
from localizers.base import ConfigError
from tests._shared import require

pytest.importorskip("open3d")


def test_options_are_checked() -> None:
    from localizers.open3d_model import MAX_BLOCK_SIZE

    for bad in ({"voxel_size": 0.0}, {"voxel_size": 0.04}, {"depth_min": 3.0}, {"iterations": ()},
                {"min_fitness": 1.5}, {"update_every": 0}, {"trunc_voxels": 0.0}):
        with pytest.raises(ConfigError):
            localizers.create("open3d-model", **bad)
    assert localizers.create("open3d-model", voxel_size=MAX_BLOCK_SIZE / 16).config.block_resolution == 16
    hh = localizers.config_class("open3d-model").platform_defaults("hand-held", {})
    assert hh["planar"] is False  # no floor prior on a hand-held camera


def _still(seq, shift: float) -> list[float]:
    loc = localizers.create("open3d-model", planar=False, estimate_mount=False, grid_shift=shift)
    loc.reset(seq.camera, None)
    M = [localizers.feed(loc, seq[0]).T_world_cam.as_matrix() for _ in range(4)]
    return [float(np.linalg.norm(m[:3, 3] - M[0][:3, 3])) for m in M[1:]]


@pytest.mark.data
def test_a_still_camera_walks_off_by_the_ray_cast_offset_and_grid_shift_cuts_it() -> None:
    from logogeo.io import read_sequence

    seq = read_sequence(require("7scenes_500"))
    plain, shifted = _still(seq, 0.0), _still(seq, 0.5)
    assert plain[0] > 0.008 and plain[-1] > 0.02, plain  # measured 11, 18, 25 mm: Open3D's half-voxel offset
    assert shifted[0] < 0.006 and shifted[-1] < 0.5 * plain[-1], shifted  # measured 4 and 7 mm


@pytest.mark.data
def test_tracks_a_short_real_clip_like_the_rgbd_odometry() -> None:
    require("7scenes_500")
    from tests.test_handheld_real import _ate

    ate, cfg = _ate("open3d-model", {})
    assert cfg["planar"] is False
    assert ate < 0.012, ate  # 0.00906 m on frames 0-59, spread 0.00001 m over 5 runs (bench/spread.py)
