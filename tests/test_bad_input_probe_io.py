"""A probe of bad input through the CLI and the API: sensor configs, 7-Scenes intrinsics, output folders.

Each test is one case and asserts behaviour: a usage error exits 2 with one line naming the cause (no
traceback), before anything is written; the library raises a named error. The 7-Scenes folders are
synthetic (three 64x48 frames in the layout), so no shared data is needed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _cli import run_cli, usage_error

from logogeo.config import ConfigError

GOOD_K = [[58.5, 0.0, 31.5], [0.0, 58.5, 23.5], [0.0, 0.0, 1.0]]


def _seven_scenes(folder: Path, K: list[list[float]] | None = None, n: int = 3) -> Path:
    """A tiny 7-Scenes folder: frame-XXXXXX.color.jpg / .depth.png (mm) / .pose.txt, camera-intrinsics.txt."""
    import cv2
    from PIL import Image

    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
        Image.fromarray(rgb).save(folder / f"frame-{i:06d}.color.jpg")
        cv2.imwrite(str(folder / f"frame-{i:06d}.depth.png"), np.full((48, 64), 1500, np.uint16))
        T = np.eye(4)
        T[0, 3] = 0.05 * i
        np.savetxt(folder / f"frame-{i:06d}.pose.txt", T)
    np.savetxt(folder / "camera-intrinsics.txt", np.asarray(K if K is not None else GOOD_K))
    return folder


# ------------------------------------------------------------------------------ 1. generate --sensor-config
def _generate_rejects(capsys: pytest.CaptureFixture[str], tmp_path: Path, config: dict, match: str) -> str:
    out = tmp_path / "g"
    text = usage_error(capsys, "generate", "-o", out, "--scenes", "1", "--episodes", "1", "--max-frames", "2",
                       "--sensor-config", json.dumps(config), match=match)
    assert not out.exists(), "a rejected sensor config must not create --out"
    return text


def test_sensor_config_depth_min_above_depth_max(capsys, tmp_path) -> None:
    text = _generate_rejects(capsys, tmp_path, {"depth_min": 5, "depth_max": 1}, match="depth_max")
    assert "depth_min" in text and "--sensor-config" in text


def test_sensor_config_random_dropout_above_one(capsys, tmp_path) -> None:
    text = _generate_rejects(capsys, tmp_path, {"random_dropout": 1.5}, match="random_dropout = 1.5")
    assert "[0, 1]" in text


def test_sensor_config_negative_depth_min(capsys, tmp_path) -> None:
    text = _generate_rejects(capsys, tmp_path, {"depth_min": -0.5}, match="depth_min = -0.5")
    assert ">= 0" in text


def test_sensor_config_negative_rgb_sigma(capsys, tmp_path) -> None:
    text = _generate_rejects(capsys, tmp_path, {"rgb_sigma": -2}, match="rgb_sigma = -2")
    assert ">= 0" in text


def test_sensor_config_string_depth_min_leaves_no_out(capsys, tmp_path) -> None:
    text = _generate_rejects(capsys, tmp_path, {"depth_min": "a"}, match="depth_min = 'a'")
    assert "real number" in text


def test_sensor_config_rejected_leaves_an_existing_out_untouched(capsys, tmp_path) -> None:
    out = tmp_path / "g"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    usage_error(capsys, "generate", "-o", out, "--sensor-config", '{"depth_min": "a"}', match="depth_min")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"


def test_sensor_config_unknown_key_is_named(capsys, tmp_path) -> None:
    _generate_rejects(capsys, tmp_path, {"depth_mni": 0.5}, match="depth_mni")


@pytest.mark.parametrize(("field", "value"), [
    ("depth_max", float("nan")), ("edge_dropout", -0.1), ("flying_pixels", 2), ("dark_threshold", 1.5),
    ("dark_dropout", True), ("grazing_deg", 120), ("grazing_dropout", 1.01), ("disparity_step_px", -1),
    ("native_focal_px", 0), ("baseline_m", 0), ("lateral_noise_px", -1), ("edge_threshold", 0),
    ("exposure_s", -0.01), ("readout_s", float("inf")), ("rgb_depth_offset_s", -0.015), ("focal_error", -1),
    ("depth_scale_error", -2), ("shake_deg", 90), ("shake_hz", -3), ("axial_noise", 1), ("projector_shadow", "yes"),
])
def test_sensor_profile_checks_every_field(field, value) -> None:
    from logogeo.sim.sensor import get_profile

    with pytest.raises(ConfigError, match=f"SensorProfile.{field} = "):
        get_profile("kinect-v1", {field: value})


@pytest.mark.parametrize(("field", "value"), [("track_width", 0), ("diameter_ratio_error", -1),
                                              ("track_width_error", -1.5), ("scale_error", "x"),
                                              ("slip_per_m", -0.1), ("slip_per_rad", float("nan"))])
def test_sensor_profile_checks_the_wheel(field, value) -> None:
    from logogeo.sim.sensor import get_profile

    with pytest.raises(ConfigError, match=f"SensorProfile.wheel.{field} = "):
        get_profile("kinect-v1", {"wheel": {field: value}})


def test_sensor_profile_keeps_valid_values() -> None:
    from logogeo.sim.sensor import PROFILES, SensorProfile, get_profile

    p = get_profile("clean", {"depth_min": 0, "depth_max": None, "random_dropout": 1, "shake_hz": 3})
    assert p.depth_min == 0.0 and p.depth_max == float("inf") and p.random_dropout == 1.0 and p.shake_hz == 3.0
    assert SensorProfile.from_dict(PROFILES["kinect-v1"].to_dict()) == PROFILES["kinect-v1"]
    with pytest.raises(ConfigError, match="SensorProfile.wheel = "):
        SensorProfile(wheel={"slip_per_m": 0.1})  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ 2. 7-Scenes intrinsics
def test_seven_scenes_good_intrinsics_are_read(tmp_path) -> None:
    from logogeo.io.seven_scenes import read_seven_scenes

    seq = read_seven_scenes(_seven_scenes(tmp_path / "seq-01"))
    assert (seq.camera.fx, seq.camera.cx, seq.camera.width) == (58.5, 31.5, 64)
    assert seq.meta["camera_source"] == "file"


@pytest.mark.parametrize(("case", "entry", "value"), [("k22", (2, 2), 2.0), ("skew", (0, 1), 5.0)])
def test_seven_scenes_bad_intrinsics_are_rejected(tmp_path, case, entry, value) -> None:
    from logogeo.io import SequenceError
    from logogeo.io.seven_scenes import read_seven_scenes

    K = [row[:] for row in GOOD_K]
    K[entry[0]][entry[1]] = value
    folder = _seven_scenes(tmp_path / "seq-01", K)
    with pytest.raises(SequenceError, match=r"camera-intrinsics\.txt: invalid intrinsics: K must be"):
        read_seven_scenes(folder)


def test_drift_with_k22_of_2_is_a_usage_error(capsys, tmp_path) -> None:
    K = [row[:] for row in GOOD_K]
    K[2][2] = 2.0
    folder = _seven_scenes(tmp_path / "seq-01", K)
    out = tmp_path / "o"
    text = usage_error(capsys, "drift", "-d", folder, "-l", "oracle", "--no-plots", "-o", out,
                       match="camera-intrinsics.txt")
    assert "[0, 0, 1]" in text and not (out / "results.json").exists()


def test_drift_with_a_skew_of_5_is_a_usage_error(capsys, tmp_path) -> None:
    K = [row[:] for row in GOOD_K]
    K[0][1] = 5.0
    folder = _seven_scenes(tmp_path / "seq-01", K)
    out = tmp_path / "o"
    text = usage_error(capsys, "drift", "-d", folder, "-l", "oracle", "--no-plots", "-o", out,
                       match="camera-intrinsics.txt")
    assert "skew" in text and not (out / "results.json").exists()


def test_seven_scenes_non_finite_intrinsics_are_rejected(tmp_path) -> None:
    from logogeo.io import SequenceError
    from logogeo.io.seven_scenes import read_seven_scenes

    K = [row[:] for row in GOOD_K]
    K[2][2] = float("nan")
    with pytest.raises(SequenceError, match="camera-intrinsics.txt: invalid intrinsics: .*non-finite"):
        read_seven_scenes(_seven_scenes(tmp_path / "seq-01", K))


# ------------------------------------------------------------------------------ 3. entries in the way in --out
def test_drift_file_named_plots_in_out(capsys, tmp_path) -> None:
    folder = _seven_scenes(tmp_path / "seq-01")
    out = tmp_path / "o"
    out.mkdir()
    (out / "plots").write_text("not a folder")
    usage_error(capsys, "drift", "-d", folder, "-l", "oracle", "-o", out, match=str(out / "plots"))
    assert not (out / "results.json").exists(), "checked before any job runs"
    assert (out / "plots").read_text() == "not a folder"


def test_drift_file_named_trajectories_in_out(capsys, tmp_path) -> None:
    folder = _seven_scenes(tmp_path / "seq-01")
    out = tmp_path / "o"
    out.mkdir()
    (out / "trajectories").write_text("x")
    usage_error(capsys, "drift", "-d", folder, "-l", "oracle", "--no-plots", "-o", out,
                match=str(out / "trajectories"))
    assert not (out / "results.json").exists()


def test_drift_results_json_that_is_a_folder(capsys, tmp_path) -> None:
    folder = _seven_scenes(tmp_path / "seq-01")
    out = tmp_path / "o"
    (out / "results.json").mkdir(parents=True)
    text = usage_error(capsys, "drift", "-d", folder, "-l", "oracle", "--no-plots", "-o", out,
                       match=str(out / "results.json"))
    assert "is a folder" in text


def test_drift_with_plots_runs_when_nothing_is_in_the_way(capsys, tmp_path) -> None:
    folder = _seven_scenes(tmp_path / "seq-01")
    out = tmp_path / "o"
    code, text, err = run_cli(capsys, "drift", "-d", folder, "-l", "oracle", "-o", out)
    assert code == 0, text + err
    assert (out / "plots" / "seq-01.png").is_file() and (out / "results.json").is_file()


def test_navigate_file_named_paths_in_out(capsys, tmp_path) -> None:
    out = tmp_path / "n"
    out.mkdir()
    (out / "paths").write_text("x")
    usage_error(capsys, "navigate", "-p", "astar", "-l", "oracle", "--families", "home", "--episodes", "1",
                "-o", out, match=str(out / "paths"))
    assert sorted(p.name for p in out.iterdir()) == ["paths"], "checked before anything is written"
