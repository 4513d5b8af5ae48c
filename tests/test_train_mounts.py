"""The three-mount evaluation's table (``logogeo train mounts``): means per localizer and mount, failed runs
counted, the chassis drift as a ratio of the middle mount's; and the drift engine's planar drift it reads."""

from __future__ import annotations

import pytest

from eval.train import EVAL_MOUNTS, mount_summary


def _row(loc: str, mount: str, drift: float, **kw: object) -> dict:
    return {"localizer": loc, "mount": mount, "drift_pct": drift, "drift_deg_per_m": 1.0, "cam_drift_pct": drift,
            "cam_drift_deg_per_m": 1.0, "ate_m": 0.1, "ms_per_frame": 5.0, **kw}


def test_means_ratios_and_failures() -> None:
    rows = [_row("implicit", "low", 2.0), _row("implicit", "low", 4.0), _row("implicit", "mid", 2.0),
            _row("implicit", "high", 1.0), {"localizer": "implicit", "mount": "high", "error": "RuntimeError()"}]
    s = {r["mount"]: r for r in mount_summary(rows)}
    assert list(s) == list(EVAL_MOUNTS)
    assert s["low"]["drift_pct"] == pytest.approx(3.0) and s["low"]["ratio"] == pytest.approx(1.5)
    assert s["mid"]["ratio"] == pytest.approx(1.0)
    assert s["high"]["sequences"] == 2 and s["high"]["failed"] == 1 and s["high"]["drift_pct"] == 1.0


def test_no_middle_mount_gives_no_ratio() -> None:
    s = mount_summary([_row("open3d-rgbd", "low", 1.0)])
    assert s[0]["ratio"] is None and s[1]["sequences"] == 0 and s[1]["drift_pct"] is None


def test_run_localizer_goes_through_the_drift_engine(tmp_path) -> None:  # noqa: ANN001
    pytest.importorskip("mujoco")
    from eval.train import run_localizer
    from logogeo.sim import generate

    seq = generate(tmp_path / "s", family="home", scenes=1, episodes=1, seed=2, width=32, height=24, max_frames=80,
                   previews=False, progress=False)[0]
    r = run_localizer("dead-reckoning", seq)
    assert r["localizer"] == "dead-reckoning" and r["frames"] == 80 and r["lost"] == 0
    assert r["path_m"] > 1.0 and r["ate_planar_m"] is not None and r["mount_est"] is not None
    assert r["drift_pct"] is not None and r["drift_pct"] >= 0  # the chassis RPE over 1 m segments


def test_val_and_test_splits_have_their_own_sequences(tmp_path) -> None:  # noqa: ANN001
    """The val split's scenes come from another run seed than the reported test split's, and a folder generated
    for one split is refused for the other (never a choice made on the test sequences by accident)."""
    pytest.importorskip("mujoco")
    from eval.train import EVAL_SPLITS, _check_run_seed
    from logogeo.sim import generate

    (test_seed, _), (val_seed, val_scenes) = EVAL_SPLITS["test"], EVAL_SPLITS["val"]
    assert test_seed != val_seed and val_scenes >= EVAL_SPLITS["test"][1]
    seq = generate(tmp_path / "s", family="home", scenes=1, episodes=1, seed=test_seed, width=32, height=24,
                   max_frames=5, previews=False, progress=False)
    _check_run_seed(seq, test_seed)
    with pytest.raises(ValueError, match="another split"):
        _check_run_seed(seq, val_seed)


def test_unknown_split_is_a_usage_error() -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    r = CliRunner().invoke(app, ["train", "mounts", "--split", "dev", "--localizers", "dead-reckoning"])
    assert r.exit_code == 2 and "--split" in r.output
