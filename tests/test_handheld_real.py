"""Hand-held tracking on a short real 7-Scenes clip (skips without ../shared/data/7scenes_500).

Frames 0-59 at 640x480 (registered 2x downsampled, the automatic setting), Open3D with one thread,
so each figure repeats bit for bit. Measured: frame to frame (the hand-held default) 0.0086 m,
frame to keyframe (0.1 m / 0.1 rad) 0.0059 m, frame to keyframe from the frame-to-frame result
(``keyframe_refine``, 0.05 m / 0.05 rad) 0.0054 m. Over 250 frames the keyframe variants lose
(docs/handheld.md), which is why the default stays frame to frame; this test pins the short-clip
behaviour and the default's choice.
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
def test_keyframe_tracking_matches_or_beats_frame_to_frame_on_a_short_clip() -> None:
    f2f, cfg = _ate("open3d-rgbd", {})
    assert cfg["keyframe_translation"] == 0 and cfg["keyframe_rotation"] == 0  # the hand-held default
    kf, _ = _ate("open3d-rgbd", {"keyframe_translation": 0.1, "keyframe_rotation": 0.1})
    refine, _ = _ate("open3d-rgbd", {"keyframe_translation": 0.05, "keyframe_rotation": 0.05,
                                     "keyframe_refine": True})
    assert f2f < 0.012, f2f
    assert kf <= 1.05 * f2f, (kf, f2f)
    assert refine <= 1.05 * f2f, (refine, f2f)


@pytest.mark.data
def test_pose_graph_with_keyframe_edges_stays_within_its_front_end_on_a_short_clip() -> None:
    pytest.importorskip("gtsam")
    fe, _ = _ate("open3d-rgbd", {})
    pg, cfg = _ate("pose-graph", {"keyframe_edges": 2, "loop_appearance": True})
    assert cfg["front_end_config"]["keyframe_translation"] == 0
    assert pg <= 1.1 * fe, (pg, fe)
