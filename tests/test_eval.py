"""The drift study end to end on a small generated sequence: rows, files, resume, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from eval.results import ResultsTable, markdown_table
from logogeo import SE2, SE3, CameraMount, PinholeCamera
from logogeo.io import RGBDFrame, write_sequence


def _straight_sequence(path: Path, n: int = 30) -> Path:
    """A robot driving 0.1 m per frame along a gentle arc with a mounted camera, at 10 Hz."""
    cam = PinholeCamera.from_fov(32, 24, np.deg2rad(58.0))
    mount = CameraMount(height=0.5, pitch=np.deg2rad(10.0))
    rng = np.random.default_rng(0)
    base = SE3.from_planar(SE2.from_xytheta(0.1 * np.arange(n), 0.004 * np.arange(n) ** 2, 0.02 * np.arange(n)))
    T_world_cam = mount.camera_from_base(base)
    frames = [
        RGBDFrame(
            timestamp=0.1 * i,
            rgb=rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
            depth=np.full((24, 32), 2.0, np.float32),
            camera=cam,
            T_world_cam=T_world_cam[i],
            index=i,
        )
        for i in range(n)
    ]
    from logogeo.sim.noise import relative_increments

    # the recorded wheel odometry (exact here): dead reckoning reads it, never the ground truth
    odometry = relative_increments(np.asarray(base.to_planar().xytheta))
    return write_sequence(path, frames, {"name": path.name, "mount": mount, "odometry": odometry})


def test_results_table_resumes_and_replaces(tmp_path: Path) -> None:
    t = ResultsTable(tmp_path, key=("a", "b"))
    t.add({"a": "s1", "b": "x", "v": 1.0})
    t.add({"a": "s1", "b": "y", "v": float("nan")})
    t.add({"a": "s1", "b": "x", "v": 3.0})
    again = ResultsTable(tmp_path, key=("a", "b"))
    assert again.done() == {("s1", "x"), ("s1", "y")}
    rows = {r["b"]: r for r in again.rows}
    assert rows["x"]["v"] == 3.0 and rows["y"]["v"] is None
    assert (tmp_path / "results.csv").read_text().splitlines()[0] == "a,b,v"
    assert not list(tmp_path.glob(".*tmp"))


def test_results_table_rejects_corrupt_file(tmp_path: Path) -> None:
    (tmp_path / "results.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        ResultsTable(tmp_path, key=("a",))


def test_markdown_table_formats_missing_values() -> None:
    text = markdown_table([{"x": 1.23456, "y": None}], [("x", "X", ".2f"), ("y", "Y", ".1f")])
    assert text.splitlines() == ["| X | Y |", "|---|---|", "| 1.23 | – |"]


def test_drift_study_oracle_end_to_end_and_resume(tmp_path: Path) -> None:
    from eval.drift import run_study, summarize

    seq = _straight_sequence(tmp_path / "straight")
    out = tmp_path / "out"
    rows = run_study([seq], ["oracle"], out, progress=False)
    assert len(rows) == 1
    row = rows[0]
    assert row["sequence"] == "straight" and row["localizer"] == "oracle"
    assert row["frames"] == 30 and row["lost_frames"] == 0
    assert row["ate_rmse_m"] < 1e-3 and row["ate_planar_m"] < 1e-3
    assert abs(row["rpe_trans_pct"]) < 0.1 and row["final_drift_m"] < 1e-3
    assert row["realtime_factor"] > 1.0
    saved = json.loads((out / "results.json").read_text())
    assert saved[0]["ate_rmse_m"] == pytest.approx(row["ate_rmse_m"])
    assert (out / "trajectories" / "straight" / "oracle.txt").exists()
    assert (out / "plots" / "straight.png").exists()
    # a rerun finds the job done and runs nothing: the row is the same object on disk
    before = (out / "results.json").read_text()
    rows2 = run_study([seq], ["oracle"], out, progress=False, plots=False)
    assert rows2 == saved and (out / "results.json").read_text() == before
    assert "oracle" in summarize(rows2)


def test_drift_study_reruns_when_the_weights_change(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A learned localizer's checkpoint digest is part of the resume key: new weights, new job."""
    import localizers
    from eval.drift import run_study
    from logogeo.checkpoint import file_digest

    assert localizers.weights_digest("oracle") is None
    ck = tmp_path / "w.safetensors"
    ck.write_bytes(b"one")
    assert localizers.weights_digest("implicit", {"checkpoint": str(ck), "pose_head": "regression"}) == file_digest(ck)
    assert localizers.weights_digest("implicit", {"solver_weights": str(ck)}) == file_digest(ck)  # the default head
    seq = _straight_sequence(tmp_path / "straight")
    out = tmp_path / "out"
    digest = {"value": "aaaa"}
    monkeypatch.setattr(localizers, "weights_digest", lambda name, config=None: digest["value"])
    first = run_study([seq], ["oracle"], out, progress=False, plots=False)
    assert [r["weights"] for r in first] == ["aaaa"]
    before = (out / "results.json").read_text()
    run_study([seq], ["oracle"], out, progress=False, plots=False)
    assert (out / "results.json").read_text() == before  # same weights: resumed
    digest["value"] = "bbbb"
    second = run_study([seq], ["oracle"], out, progress=False, plots=False)
    assert [r["weights"] for r in second] == ["bbbb"]  # only this study's rows are returned
    assert sorted(r["weights"] for r in json.loads((out / "results.json").read_text())) == ["aaaa", "bbbb"]
    assert (out / "trajectories" / "straight" / "oracle-wbbbb.txt").exists()


def test_drift_study_unknown_localizer(tmp_path: Path) -> None:
    from eval.drift import run_study
    from logogeo.config import ConfigError

    with pytest.raises(ConfigError, match="unknown localizer"):
        run_study([tmp_path], ["no-such-localizer"], tmp_path / "out", progress=False)
    with pytest.raises(ConfigError, match="'local' or 'ray'"):
        run_study([tmp_path], ["oracle"], tmp_path / "out", engine="spark", progress=False)


def test_drift_cli_help() -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    result = CliRunner().invoke(app, ["drift", "--help"])
    assert result.exit_code == 0 and "--localizers" in result.output


def test_drift_study_process_pool_matches_in_process(tmp_path: Path) -> None:
    from eval.drift import run_study

    seq = _straight_sequence(tmp_path / "straight", n=12)
    one = run_study([seq], ["oracle", "dead-reckoning"], tmp_path / "a", progress=False, plots=False)
    two = run_study([seq], ["oracle", "dead-reckoning"], tmp_path / "b", workers=2,
                    progress=False, plots=False)
    key = lambda r: r["localizer"]  # noqa: E731
    for r1, r2 in zip(sorted(one, key=key), sorted(two, key=key), strict=True):
        assert r1["ate_rmse_m"] == pytest.approx(r2["ate_rmse_m"], abs=1e-12)


def test_drift_ray_engine_without_ray_says_how_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    from eval.drift import run_study
    from logogeo.config import ConfigError

    real = builtins.__import__

    def no_ray(name, *a, **k):  # type: ignore[no-untyped-def]
        if name == "ray":
            raise ImportError("no ray")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    seq = _straight_sequence(tmp_path / "straight", n=5)
    with pytest.raises(ConfigError, match="pip install ray"):
        run_study([seq], ["oracle"], tmp_path / "out", engine="ray", progress=False)


def test_drift_command_reports_library_errors_as_usage_errors(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    seq = _straight_sequence(tmp_path / "straight", n=5)
    res = CliRunner().invoke(app, ["drift", "-d", str(seq), "-l", "no-such-localizer", "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and "unknown localizer" in res.output


def test_localizers_and_planners_commands_list_names_options_and_availability() -> None:
    import dataclasses

    from typer.testing import CliRunner

    import localizers
    import planners
    from eval.catalog import catalog
    from eval.cli import app

    entries = {e.name: e for e in catalog("localizers")}
    assert sorted(entries) == localizers.registered()
    assert {n for n, e in entries.items() if e.available} == set(localizers.available())
    oracle = entries["oracle"]
    assert oracle.description.startswith("Ground truth")
    assert dict(oracle.options) == {f.name: f.default for f in dataclasses.fields(localizers.config_class("oracle"))}
    assert {e.name for e in catalog("planners")} == set(planners.registered())
    runner = CliRunner()
    loc = runner.invoke(app, ["localizers"])
    assert loc.exit_code == 0, loc.output
    for name in localizers.registered():
        assert f"{name}  [" in loc.output
    assert "estimate_mount=" in loc.output and "--config" in loc.output
    pl = runner.invoke(app, ["planners"])
    assert pl.exit_code == 0 and "astar  [available]" in pl.output and "history=40" in pl.output
    assert "logogeo localizers" in runner.invoke(app, ["drift", "--help"]).output
    nav_help = " ".join(runner.invoke(app, ["navigate", "--help"]).output.split())
    assert "logogeo planners" in nav_help and "logogeo localizers" in nav_help


def test_catalog_says_what_an_unavailable_entry_needs(monkeypatch: pytest.MonkeyPatch) -> None:
    import localizers
    from eval import catalog as cat

    entries = localizers.REGISTRY.entries
    monkeypatch.setitem(entries, "needs-nothing-here", ("localizers.oracle:OracleLocalizer", ("no_such_module_xyz",)))
    entry = next(e for e in cat.catalog("localizers") if e.name == "needs-nothing-here")
    assert not entry.available and "no_such_module_xyz" in entry.description and "pip install" in entry.description
    assert "needs-nothing-here  [not available]" in cat.format_catalog([entry])


def test_cli_lists_every_command_and_forwards_train_planner_help() -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    runner = CliRunner()
    top = runner.invoke(app, ["--help"])
    assert top.exit_code == 0
    for name in ("demo", "drift", "generate", "navigate", "train", "walkthrough", "localizers", "planners"):
        assert name in top.output
    sub = runner.invoke(app, ["train", "planner", "--help"])
    assert sub.exit_code == 0 and "--variant" in sub.output


def test_demo_runs_drift_with_every_option_at_its_default(monkeypatch, tmp_path) -> None:
    """`logogeo demo` calls the drift command from Python: every parameter it does not set must reach
    drift at its command-line default, never as a typer OptionInfo (a new drift option once broke demo)."""
    import functools

    import typer

    import eval.drift
    from eval.walkthrough import demo

    real = eval.drift.drift_command
    seen: dict = {}

    def fake(**kwargs):
        seen.update(kwargs)

    functools.update_wrapper(fake, real)
    monkeypatch.setattr(eval.drift, "drift_command", fake)
    demo(out=tmp_path / "o")
    assert seen["out"] == tmp_path / "o" and seen["dataset"] == []
    assert not [k for k, v in seen.items() if isinstance(v, (typer.models.OptionInfo, typer.models.ArgumentInfo))]
    assert seen["mount"] == "given" and seen["sensor"] == "kinect-v1"
