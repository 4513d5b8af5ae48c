"""Platform defaults: the readers say what carried the camera, the localizers' defaults follow from it,
``--config`` overrides them, and a localizer trained for a ground robot warns on hand-held data."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from localizers.open3d_rgbd import Open3DRGBDConfig
from logogeo.io import PLATFORMS, read_sequence
from tests.test_eval import _straight_sequence

HAND_HELD_O3D = {"planar": False, "estimate_mount": False, "planar_with_estimated_mount": False,
                 "keyframe_translation": 0.0, "keyframe_rotation": 0.0}


def _tum(tmp_path: Path, name: str) -> Path:
    """A tiny TUM RGB-D folder (the project's layout without its sidecar): hand-held unless named pioneer."""
    src = _straight_sequence(tmp_path / f"src-{name}", n=6)
    dst = tmp_path / name
    shutil.copytree(src, dst)
    (dst / "logogeo.json").unlink()
    return dst


def test_readers_say_the_platform(tmp_path: Path) -> None:
    project = _straight_sequence(tmp_path / "robot", n=4)
    assert read_sequence(project).meta["platform"] == "ground-robot"
    assert read_sequence(_tum(tmp_path, "rgbd_dataset_freiburg1_desk")).meta["platform"] == "hand-held"
    assert read_sequence(_tum(tmp_path, "rgbd_dataset_freiburg2_pioneer_360")).meta["platform"] == "ground-robot"
    seven = Path(__file__).resolve().parents[2] / "shared" / "data" / "7scenes_500"
    if seven.is_dir():
        assert read_sequence(seven).meta["platform"] == "hand-held"
    assert set(PLATFORMS) == {"ground-robot", "hand-held"}


def test_platform_defaults_per_config() -> None:
    import localizers

    o3d = localizers.config_class("open3d-rgbd")
    assert o3d.platform_defaults("hand-held") == HAND_HELD_O3D
    assert o3d.platform_defaults("ground-robot") == {} and o3d.platform_defaults(None) == {}
    pg = localizers.config_class("pose-graph").platform_defaults("hand-held")
    assert pg["front_end_config"] == HAND_HELD_O3D and pg["estimate_mount"] is False
    # the implicit, the oracle and dead reckoning keep their class defaults (they need a mount or the truth)
    for name in ("implicit", "oracle", "dead-reckoning"):
        assert localizers.config_class(name).platform_defaults("hand-held") == {}


def test_merge_order_through_the_drift_job(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """class defaults < platform defaults < --config, as the job's localizer is made and as the resume key holds."""
    import localizers
    from eval.drift import run_study

    made: list[tuple[str, Any]] = []
    real = localizers.create

    def spy(name: str, config: Any = None, **kw: Any) -> Any:
        loc = real(name, config, **kw)
        made.append((name, loc.config))
        return loc

    monkeypatch.setattr(localizers, "create", spy)
    seq = _tum(tmp_path, "rgbd_dataset_freiburg1_xyz")
    given = {"open3d-rgbd": {"keyframe_translation": 0.25},
             "pose-graph": {"front_end_config": {"keyframe_rotation": 0.3}}}
    rows = run_study([seq], ["open3d-rgbd", "pose-graph"], tmp_path / "out", max_frames=3, progress=False,
                     plots=False, configs=given)
    out = capsys.readouterr().out
    assert ("open3d-rgbd on hand-held rgbd_dataset_freiburg1_xyz: planar=False, estimate_mount=False, "
            "planar_with_estimated_mount=False, keyframe_rotation=0 (platform defaults: "
            f"{Open3DRGBDConfig.HAND_HELD_WHY}; --config overrides; --config sets keyframe_translation)") in out
    assert out.count("open3d-rgbd on hand-held") == 1 and out.count("pose-graph on hand-held") == 1
    cfg = dict(made)
    o3d = cfg["open3d-rgbd"]
    assert (o3d.keyframe_translation, o3d.keyframe_rotation) == (0.25, 0.0)
    assert (o3d.planar, o3d.estimate_mount) == (False, False)
    assert o3d.min_fitness == localizers.config_class("open3d-rgbd")().min_fitness  # class default kept
    fe = cfg["pose-graph"].front_end_config
    assert fe["keyframe_rotation"] == 0.3 and fe["keyframe_translation"] == 0.0 and fe["planar"] is False
    keys = {r["localizer"]: json.loads(r["config"]) for r in rows}
    assert keys["open3d-rgbd"] == {**HAND_HELD_O3D, "keyframe_translation": 0.25}
    assert keys["pose-graph"]["front_end_config"] == {**HAND_HELD_O3D, "keyframe_rotation": 0.3}


def test_ground_robot_keeps_the_class_defaults(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from eval.drift import run_study

    seq = _straight_sequence(tmp_path / "straight", n=6)
    rows = run_study([seq], ["oracle"], tmp_path / "out", progress=False, plots=False)
    assert json.loads(rows[0]["config"]) == {} and rows[0]["warning"] is None
    assert "oracle on ground-robot straight: class defaults (no platform defaults)" in capsys.readouterr().out


def test_implicit_warns_on_hand_held(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from eval.drift import run_study, summarize
    from eval.drift_job import platform_warning

    assert platform_warning("implicit", "ground-robot", None) is None
    assert platform_warning("implicit", None, object()) is None
    assert platform_warning("open3d-rgbd", "hand-held", None) is None
    hand = _tum(tmp_path, "rgbd_dataset_freiburg1_room")
    robot = _tum(tmp_path, "rgbd_dataset_freiburg2_pioneer_slam")
    rows = run_study([hand, robot], ["implicit"], tmp_path / "out", max_frames=2, progress=False, plots=False)
    by_seq = {r["sequence"]: r for r in rows}
    msg = "trained for a ground robot; this sequence is hand-held"
    assert by_seq["rgbd_dataset_freiburg1_room"]["warning"] == msg  # a result row or a failure row alike
    assert by_seq["rgbd_dataset_freiburg2_pioneer_slam"]["warning"] is None
    err = capsys.readouterr().err
    assert f"warning: implicit on rgbd_dataset_freiburg1_room: {msg}" in err and "pioneer" not in err
    assert msg in summarize(rows)


def test_drift_without_localizers_on_hand_held_data_takes_the_hand_held_set_and_says_why(capsys, tmp_path) -> None:
    """No -l on hand-held data: frame-to-model tracking joins, dead reckoning (no wheels) leaves, and
    the run prints both choices and each localizer's platform defaults with the reason."""
    from eval.drift import HAND_HELD_LOCALIZERS, default_localizers
    from logogeo.io import read_sequence

    seq = read_sequence(_tum(tmp_path, "rgbd_dataset_freiburg1_xyz"))
    names, why = default_localizers([seq])
    assert names == list(HAND_HELD_LOCALIZERS) and "open3d-model" in names and "dead-reckoning" not in names
    assert "hand-held" in why[0] and "open3d-model" in why[0]
    names, why = default_localizers([])  # nothing known about the data: the ground-robot set
    assert "dead-reckoning" in names and "open3d-model" not in names
