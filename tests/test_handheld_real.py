"""Hand-held tracking on a short real 7-Scenes clip (skips without ../shared/data/7scenes_500).

Frames 0-59 at 640x480 (registered 2x downsampled, the automatic setting). On one machine each
figure repeats bit for bit; on another CPU the wrapped libraries may round differently, and the
frame-to-frame chain amplifies that. ``python bench/spread.py`` measures each figure's spread over 5
runs whose depth is moved 0-4 float32 ulps (the emulated rounding of another CPU):

| figure | ATE (m) | min - max over 5 runs | spread |
|---|---:|---:|---:|
| frame to frame | 0.00855 | 0.00695 - 0.01000 | 0.00305 |
| keyframes 0.1 m / 0.1 rad | 0.00586 | 0.00584 - 0.00587 | 0.00003 |
| keyframe refine 0.05 | 0.00543 | 0.00538 - 0.00543 | 0.00005 |
| pose graph, keyframe edges | 0.00964 | 0.00708 - 0.01036 | 0.00328 |

Each bound below is the figure plus at least 3x its spread (and at least 10 % of the figure). No test
orders two methods whose difference lies inside those spreads (frame to frame against keyframes on
these 60 frames does: 0.0070-0.0100 against 0.0058).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from tests._shared import require

pytest.importorskip("open3d")

N = 60


def _ate(name: str, given: dict[str, Any]) -> tuple[float, dict[str, Any]]:
    import localizers
    from logogeo import metrics
    from logogeo.io import read_sequence
    from logogeo.lie import SE3
    from logogeo.trajectory import Trajectory

    seq = read_sequence(require("7scenes_500"))
    assert seq.meta.get("platform") == "hand-held"
    cfg = localizers.config_class(name).platform_defaults("hand-held", given)
    cfg.update(given)
    loc = localizers.create(name, **cfg)
    loc.reset(seq.camera, None)
    est, gt = [], []
    for i in range(N):
        f = seq[i]
        est.append(localizers.feed(loc, f).T_world_cam)
        gt.append(f.T_world_cam)
    t = np.arange(N, dtype=float)
    return float(metrics.ate(Trajectory(t, SE3.stack(gt)), Trajectory(t, SE3.stack(est))).rmse), cfg


@pytest.mark.data
def test_frame_to_frame_and_keyframe_tracking_stay_within_their_measured_bounds_on_a_short_clip() -> None:
    f2f, cfg = _ate("open3d-rgbd", {})
    assert cfg["keyframe_translation"] == 0 and cfg["keyframe_rotation"] == 0  # the hand-held default
    kf, _ = _ate("open3d-rgbd", {"keyframe_translation": 0.1, "keyframe_rotation": 0.1})
    refine, _ = _ate("open3d-rgbd", {"keyframe_translation": 0.05, "keyframe_rotation": 0.05,
                                     "keyframe_refine": True})
    assert f2f < 0.018, f2f  # 0.00855 + 3 x 0.00305
    assert kf < 0.0065, kf  # 0.00586 + 10 %
    assert refine < 0.006, refine  # 0.00543 + 10 %


@pytest.mark.data
def test_pose_graph_with_keyframe_edges_stays_within_its_measured_bound_on_a_short_clip() -> None:
    pytest.importorskip("gtsam")
    pg, cfg = _ate("pose-graph", {"keyframe_edges": 2, "loop_appearance": True})
    assert "keyframe_translation" in cfg["front_end_config"]  # the front end's hand-held defaults reach it
    assert pg < 0.02, pg  # 0.00964 + 3 x 0.00328
