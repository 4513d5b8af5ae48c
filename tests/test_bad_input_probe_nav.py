"""Bad input to the navigation benchmark, found by a probe of the CLI and the API: each case is refused at its edge.

- ``eval.gym_env.NavEnv.step``: a NaN action, or one of the wrong shape or dtype, is a ValueError naming the
  component, the value or the expected shape, and leaves the env as it was (the probe saw a NaN pose, outcome
  "running" and an all-zero depth, or ``cannot convert float NaN to integer`` deep in the world).
- ``logogeo navigate --manifest``: the manifest's settings go through the check of the command-line options
  (:meth:`eval.closed_loop.NavSettings.validate`), and a manifest whose episodes or sensor profile differ from
  what this code generates, in any recorded field, is a usage error (exit 2, one line naming the field and the
  episode) before anything is written (the probe saw exit 0 with SR 0, a "timeout", a traceback, and edits
  silently replaced).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _cli import usage_error

pytest.importorskip("mujoco")


# ------------------------------------------------------------------------------------------ the gym env
@pytest.fixture
def env():  # type: ignore[no-untyped-def]
    pytest.importorskip("gymnasium")
    from eval.gym_env import NavEnv

    e = NavEnv(width=32, height=24, max_seconds=2.0, sensor="clean")  # clean: a frame is a function of the pose
    e.reset(seed=0)
    yield e
    e.close()


def _refused_then_unchanged(env: Any, action: Any, match: str) -> str:
    """``env.step(action)`` raises a ValueError matching ``match``; afterwards the env is as it was: a
    standstill step is its first, at the start pose (same frame as a fresh env's standstill step)."""
    from eval.gym_env import NavEnv

    env.reset(seed=0)
    with pytest.raises(ValueError, match=match) as exc:
        env.step(action)
    obs, reward, term, trunc, info = env.step(np.zeros(3, np.float32))
    assert info["steps"] == 1 and info["outcome"] == "running" and not (term or trunc) and np.isfinite(reward)
    fresh = NavEnv(width=32, height=24, max_seconds=2.0, sensor="clean")
    try:
        fresh.reset(seed=0)
        want, *_ = fresh.step(np.zeros(3, np.float32))
    finally:
        fresh.close()
    np.testing.assert_array_equal(obs["depth"], want["depth"])
    assert (obs["depth"] > 0).any()
    return str(exc.value)


def test_gym_nan_turn_rate_is_refused_naming_the_component(env) -> None:
    text = _refused_then_unchanged(env, np.array([0.1, np.nan, 0.0]), match="component 1")
    assert "turning rate" in text and "nan" in text and "(3,)" in text


def test_gym_nan_speed_is_refused_naming_the_component(env) -> None:
    text = _refused_then_unchanged(env, np.array([np.nan, 0.1, 0.0], np.float32), match="component 0")
    assert "forward speed" in text and "nan" in text


def test_gym_infinite_speed_is_refused(env) -> None:
    text = _refused_then_unchanged(env, [np.inf, 0.0, 0.0], match="component 0")
    assert "inf" in text
    text = _refused_then_unchanged(env, [0.1, 0.0, np.nan], match="component 2")
    assert "stop" in text


def test_gym_wrong_shape_is_refused_naming_the_expected_shape(env) -> None:
    text = _refused_then_unchanged(env, np.zeros(2), match=r"shape \(3,\)")
    assert "(2,)" in text and "stop" in text  # the (v, w) of before: the stop component is missing
    _refused_then_unchanged(env, np.zeros((1, 3)), match=r"got shape \(1, 3\)")


def test_gym_wrong_dtype_kind_is_refused(env) -> None:
    _refused_then_unchanged(env, np.array([True, False, False]), match="dtype bool")
    _refused_then_unchanged(env, [0.1, None, 0.0], match="dtype object")


def test_gym_out_of_range_finite_action_is_clipped_as_documented(env) -> None:
    """Not refused: clipped to the action space (the documented behaviour), so it moves like the limit."""
    from eval.gym_env import NavEnv

    obs, *_, info = env.step(np.array([5.0, -9.0, -3.0]))  # stop clipped to 0: drives on
    fresh = NavEnv(width=32, height=24, max_seconds=2.0, sensor="clean")
    try:
        fresh.reset(seed=0)
        want, *_ = fresh.step(np.array([fresh.action_space.high[0], fresh.action_space.low[1], 0.0]))
    finally:
        fresh.close()
    assert info["steps"] == 1
    np.testing.assert_array_equal(obs["depth"], want["depth"])


# ---------------------------------------------------------------------------------- navigate --manifest
@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The manifest of the probe's run (``navigate -p astar -l oracle --episodes 1 --max-seconds 20 --families
    home``; made once, its rerun is covered by tests/test_navigate.py)."""
    from eval.cli import main

    out = tmp_path_factory.mktemp("nav") / "OUT"
    with pytest.raises(SystemExit) as exc:
        main(["navigate", "-p", "astar", "-l", "oracle", "--episodes", "1", "--max-seconds", "20",
              "--families", "home", "--no-gif", "-o", str(out)])
    assert exc.value.code in (0, None)
    return json.loads((out / "manifest.json").read_text())


def _rerun_is_usage_error(capsys: pytest.CaptureFixture[str], tmp_path: Path, m: dict[str, Any],
                          match: str) -> str:
    """``navigate --manifest`` of ``m``: exit 2, one line naming ``match`` and the manifest; nothing written."""
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(m))
    out = tmp_path / "OUT2"
    text = usage_error(capsys, "navigate", "--manifest", path, "--no-gif", "-o", out, match=match)
    assert "manifest" in text and str(path) in text
    assert not (out / "settings.json").exists() and not (out / "manifest.json").exists()
    return text


def _edit_settings(manifest: dict[str, Any], **kw: Any) -> dict[str, Any]:
    return {**manifest, "settings": {**manifest["settings"], **kw}}


def _edit_episode(manifest: dict[str, Any], **kw: Any) -> dict[str, Any]:
    return {**manifest, "episodes": [{**manifest["episodes"][0], **kw}]}


def test_manifest_negative_success_radius(capsys, tmp_path, manifest) -> None:
    text = _rerun_is_usage_error(capsys, tmp_path, _edit_settings(manifest, success_radius=-1), "success_radius")
    assert "got -1" in text


def test_manifest_negative_max_seconds(capsys, tmp_path, manifest) -> None:
    text = _rerun_is_usage_error(capsys, tmp_path, _edit_settings(manifest, max_seconds=-5), "max_seconds")
    assert "--max-seconds" in text and "got -5" in text  # the same check as the command-line option


def test_manifest_zero_width(capsys, tmp_path, manifest) -> None:
    text = _rerun_is_usage_error(capsys, tmp_path, _edit_settings(manifest, width=0), "width")
    assert "got 0" in text


def test_cli_max_seconds_gets_the_same_check_as_the_manifest(capsys, tmp_path) -> None:
    text = usage_error(capsys, "navigate", "-p", "astar", "-l", "oracle", "--families", "home", "--scenes", "1",
                       "--pairs", "1", "--max-seconds", "-5", "-o", tmp_path / "o", match="max_seconds")
    assert "--max-seconds" in text and "got -5" in text


def test_manifest_edited_layout(capsys, tmp_path, manifest) -> None:
    (ep,) = manifest["episodes"]
    other = "office" if ep["layout"] != "office" else "apartment"
    text = _rerun_is_usage_error(capsys, tmp_path, _edit_episode(manifest, layout=other), "layout")
    assert "episode home s0 p0" in text and repr(other) in text and repr(ep["layout"]) in text


def test_manifest_edited_geodesic(capsys, tmp_path, manifest) -> None:
    (ep,) = manifest["episodes"]
    text = _rerun_is_usage_error(capsys, tmp_path, _edit_episode(manifest, geodesic_m=ep["geodesic_m"] + 0.5),
                                 "geodesic_m")
    assert "episode home s0 p0" in text


def test_manifest_geodesic_within_float_tolerance_is_accepted() -> None:
    """The float tolerance of the comparison: a last-digit difference is not an edit, a millimetre is."""
    from eval.manifest import _difference

    rec = {"geodesic_m": 5.252691193458111, "layout": "apartment", "scene_seed": 7}
    assert _difference({**rec, "geodesic_m": 5.252691193458112}, rec) is None
    assert "geodesic_m" in str(_difference({**rec, "geodesic_m": 5.2537}, rec))
    assert "scene_seed" in str(_difference({**rec, "scene_seed": 8}, rec))


def test_manifest_edited_sensor_profile(capsys, tmp_path, manifest) -> None:
    sensor = manifest["sensor"]
    edited = {**manifest, "sensor": {**sensor, "profile": {**sensor["profile"],
                                                           "depth_max": sensor["profile"]["depth_max"] + 1.0}}}
    text = _rerun_is_usage_error(capsys, tmp_path, edited, "sensor.profile.depth_max")
    assert str(sensor["profile"]["depth_max"]) in text


def test_manifest_edited_sensor_name(capsys, tmp_path, manifest) -> None:
    other = "clean" if manifest["sensor"]["name"] != "clean" else "kinect-v1"
    edited = {**manifest, "sensor": {**manifest["sensor"], "name": other}}
    _rerun_is_usage_error(capsys, tmp_path, edited, "sensor.name")
