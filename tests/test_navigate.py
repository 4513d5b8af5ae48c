"""The navigation benchmark (eval.navigate and its parts: eval.episodes, eval.closed_loop, eval.nav_metrics):
metrics, resume, outputs, CLI wiring; one short real episode; the Ray engine."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from eval import (
    nav_metrics,  # noqa: E402
    nav_plan,  # noqa: E402
)
from eval import navigate as nav  # noqa: E402
from logogeo.config import ConfigError  # noqa: E402


def _row(planner="astar", localizer="oracle", family="home", scene=0, pair=0, success=True, spl=0.9, steps=10):
    return {"planner": planner, "localizer": localizer, "family": family, "scene": scene, "pair": pair,
            "success": success, "spl": spl if success else 0.0, "ne_m": 0.5, "pe_m": 0.1, "collisions": 0,
            "ms_per_step": 20.0, "loc_ms_per_step": 1.0, "steps": steps, "outcome": "success" if success else "stuck",
            "drift_pct": None}


def test_parse_localizer():
    assert nav.parse_localizer("kiss-icp") == ("kiss-icp", {}, None)
    assert nav.parse_localizer("drifted@5") == ("drifted", {"strength_pct": 5.0}, 5.0)
    with pytest.raises(ValueError):
        nav.parse_localizer("oracle@3")
    with pytest.raises(ValueError):
        nav.parse_localizer("drifted@x")


def test_bootstrap_and_summary():
    lo, hi = nav.bootstrap_ci([1.0] * 10)
    assert lo == hi == 1.0
    lo, hi = nav.bootstrap_ci([0.0, 1.0] * 10)  # scipy.stats.bootstrap (BCa)
    assert 0.2 < lo < 0.5 < hi < 0.8
    assert all(math.isnan(x) for x in nav.bootstrap_ci([]))
    rows = [_row(pair=0), _row(pair=1, success=False), _row(family="commercial"), _row(localizer="kiss-icp")]
    summ = nav.summarize(rows)
    keys = {(r["planner"], r["localizer"], r["family"]) for r in summ}
    assert keys == {("astar", "oracle", "home"), ("astar", "oracle", "commercial"), ("astar", "kiss-icp", "home")}
    home = next(r for r in summ if r["family"] == "home" and r["localizer"] == "oracle")
    assert home["episodes"] == 2 and home["sr"] == 0.5 and home["spl"] == pytest.approx(0.45)
    assert (home["sr_lo"], home["sr_hi"]) == pytest.approx((0.0126, 0.9874), abs=1e-4)  # exact, not bootstrap
    for k in ("planner", "localizer", "family", "episodes", "sr", "spl", "ne_m", "pe_m", "collisions", "ms_per_step"):
        assert k in home
    table = nav.table_one(summ)
    assert "Home SR" in table and "Commercial SPL" in table and "✓" in table and "×" in table


def test_stuck_rule():
    s = nav.NavSettings()
    still = [np.array([0.0, 0.0, 0.0])] * 40
    assert nav_metrics.stuck(still, s)
    turning = [np.array([0.0, 0.0, 0.05 * k]) for k in range(40)]
    assert not nav_metrics.stuck(turning, s)  # turning on the spot towards a new heading is not stuck ...
    spinning = [np.array([0.0, 0.0, 0.05 * k]) for k in range(130)]
    assert nav_metrics.stuck(spinning, s)  # ... spinning for 12 s is
    assert nav_metrics.stuck(turning, nav.NavSettings(stuck_turn=0.0))  # the plain rule
    moving = [np.array([0.01 * k, 0.0, 0.0]) for k in range(40)]
    assert not nav_metrics.stuck(moving, s)


def test_episode_spec_is_deterministic_and_held_out():
    a = nav.make_episode(nav.EpisodeSpec("home", 0, 1, 0))
    b = nav.make_episode(nav.EpisodeSpec("home", 0, 1, 0))
    np.testing.assert_array_equal(a[1].start, b[1].start)
    assert a[2] == b[2]
    from logogeo.sim import scene_seed

    assert a[0].seed == nav.split_scene_seed("test", 0, 0) != scene_seed(0, 0)
    c = nav.make_episode(nav.EpisodeSpec("home", 0, 2, 0))
    assert not np.array_equal(a[1].start, c[1].start)


def test_unknown_names_give_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="available"):
        nav.run_navigation(["nope"], ["oracle"], tmp_path)
    with pytest.raises(ConfigError, match="available"):
        nav.run_navigation(["astar"], ["nope"], tmp_path)
    with pytest.raises(ConfigError, match="family"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path, families=["moon"])
    with pytest.raises(ConfigError, match="--engine"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path, engine="spark")


def test_command_turns_library_errors_into_usage_errors(tmp_path):
    """Library code raises ConfigError; the typer command reports it as a usage error (exit 2), no traceback."""
    from typer.testing import CliRunner

    from eval.cli import app

    res = CliRunner().invoke(app, ["navigate", "--planners", "nope", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "unknown or unavailable planner" in res.output
    assert "logogeo planners" in res.output


def test_ray_engine_error_names_the_install(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "ray":
            raise ImportError("no ray")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ConfigError, match="pip install ray"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path, engine="ray")


def test_one_episode_end_to_end_and_resume(tmp_path):
    """A real closed-loop run (one short home episode, two localizers), then a resume that runs nothing."""
    settings = nav.NavSettings(max_seconds=3.0)
    rows, summ = nav.run_navigation(["astar"], ["oracle", "drifted@5"], tmp_path, families=["home"], scenes=1,
                                    pairs=1, settings=settings, progress=False)
    assert len(rows) == 2 and len(summ) == 2
    for r in rows:
        assert r["outcome"] in ("success", "timeout", "stuck", "collision", "stopped")
        assert r["success_rule"] == "stop" and r["success"] == (r["outcome"] == "success")
        assert not r["success"] or (r["stopped"] and r["stop_reason"] in ("reached", "standstill"))
        for k in ("stopped", "stop_reason", "stop_x", "stop_y", "stop_step", "success_05", "plan_horizon_m"):
            assert k in r
        assert r["steps"] >= 1 and r["ms_per_step"] > 0
        assert r["geodesic_m"] >= 4.0 - 1e-6
        # any-angle into the 1 m success region: at most the 8-connected grid path (inflated 0.30 m, not the
        # collision check's 0.25 m), at least the straight line minus the radius
        assert r["euclidean_m"] - 1.0 - 1e-6 <= r["shortest_m"] <= r["geodesic_m"]
        assert r["pose_source"] == f"localizer:{r['localizer']}"
    drifted = next(r for r in rows if r["localizer"] == "drifted@5")
    assert drifted["drift_pct"] == 5.0
    out = json.loads((tmp_path / "results.json").read_text())
    assert {r["localizer"] for r in out} == {"oracle", "drifted@5"}
    assert (tmp_path / "results.csv").exists() and (tmp_path / "table.md").exists()
    assert (tmp_path / "episode.gif").exists()
    assert len(list((tmp_path / "paths").glob("*.png"))) == 2
    assert (tmp_path / "drift_sweep.png").exists()
    table = (tmp_path / "table.md").read_text()
    assert table.count("success rule `stop`") >= 4 and "oracle-stop" not in table  # the caption and each table
    assert "SR@0.5m" in table and "plan horizon" in table
    assert {"sr_05", "sr_05_lo", "sr_05_hi", "plan_horizon_m", "success_rule"} <= set(out[0])
    mtime = (tmp_path / "episodes" / "results.json").stat().st_mtime_ns
    rows2, _ = nav.run_navigation(["astar"], ["oracle", "drifted@5"], tmp_path, families=["home"], scenes=1,
                                  pairs=1, settings=settings, progress=False)
    assert (tmp_path / "episodes" / "results.json").stat().st_mtime_ns == mtime  # nothing re-run
    assert [r["steps"] for r in rows2] == [r["steps"] for r in rows]
    with pytest.raises(ConfigError, match="other settings"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path, families=["home"], scenes=1, pairs=1,
                           settings=nav.NavSettings(max_seconds=5.0), progress=False)


def test_success_rule_option_tables_and_key(tmp_path):
    """--success oracle-stop (the old rule) is a settings field: in the rows, every table, the settings stamp and
    the resume key, so rows of the two rules never mix in one --out; a bad rule is a usage error."""
    from typer.testing import CliRunner

    from eval.cli import app

    base = ["navigate", "-p", "astar", "-l", "oracle", "--families", "home", "--scenes", "1", "--pairs", "1",
            "--max-seconds", "0.5", "--no-gif"]
    res = CliRunner().invoke(app, [*base, "--success", "oracle-stop", "-o", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    assert res.output.count("success rule `oracle-stop`") == 3 and "success rule `stop`" not in res.output  # printed
    table = (tmp_path / "a" / "table.md").read_text()
    assert "success rule `oracle-stop`" in table.split("##")[0] and table.count("success rule `oracle-stop`") == 4
    [row] = json.loads((tmp_path / "a" / "episodes" / "results.json").read_text())
    assert row["success_rule"] == "oracle-stop"
    assert json.loads((tmp_path / "a" / "settings.json").read_text())["settings"]["success_rule"] == "oracle-stop"
    res = CliRunner().invoke(app, [*base, "-o", str(tmp_path / "a")])  # the default rule into the same folder
    assert res.exit_code == 2 and "success_rule" in _plain(res.output), res.output
    res = CliRunner().invoke(app, [*base, "--success", "first-touch", "-o", str(tmp_path / "b")])
    assert res.exit_code == 2 and "--success" in _plain(res.output) and "oracle-stop" in _plain(res.output)
    res = CliRunner().invoke(app, ["navigate", "--manifest", str(tmp_path / "a" / "manifest.json"), "--success", "stop",
                                   "-o", str(tmp_path / "c")])
    assert res.exit_code == 2 and "success_rule" in _plain(res.output)  # the manifest fixes the rule
    from eval.episodes import EpisodeSpec, NavJob

    keys = {NavJob("astar", "oracle", EpisodeSpec("home", 0, 0), settings=nav_plan._digest(
        {"settings": nav.NavSettings(success_rule=r).to_dict(), "heldout_seed_offset": nav.HELDOUT_SEED_OFFSET})).key
        for r in ("stop", "oracle-stop")}
    assert len(keys) == 2


def test_episodes_takes_the_first_n_pairs_of_scenes_in_order(tmp_path):
    """``episodes=N``: the first N (scene, pair) of scenes 0, 1, ... with ``pairs`` per scene, per family."""
    settings = nav.NavSettings(max_seconds=0.2)
    rows, _ = nav.run_navigation(["astar"], ["oracle"], tmp_path, families=["home"], episodes=3, pairs=2,
                                 settings=settings, gif=False, progress=False)
    assert sorted((r["scene"], r["pair"]) for r in rows) == [(0, 0), (0, 1), (1, 0)]
    listed = json.loads((tmp_path / "manifest.json").read_text())["episodes"]
    assert sorted((e["scene"], e["pair"]) for e in listed) == [(0, 0), (0, 1), (1, 0)]
    with pytest.raises(ConfigError, match="give one"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "b", families=["home"], episodes=3, scenes=2,
                           settings=settings, progress=False)
    with pytest.raises(ConfigError, match="--episodes must be >= 1"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "c", families=["home"], episodes=0,
                           settings=settings, progress=False)
    with pytest.raises(ConfigError, match="manifest fixes the episodes"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "d", episodes=3, manifest=tmp_path / "manifest.json",
                           progress=False)
    assert nav.DEFAULT_EPISODES == 40


def test_navigate_command_is_a_typer_command(tmp_path):
    import typer
    from typer.testing import CliRunner

    app = typer.Typer()
    app.command("navigate")(nav.navigate_command)
    app.command("other")(lambda: None)
    res = CliRunner().invoke(app, ["navigate", "--help"])
    assert res.exit_code == 0
    for opt in ("--planners", "--localizers", "--scenes", "--pairs", "--seed", "--out", "--engine", "--drift-sweep",
                "--allow-contacts", "--success"):
        assert opt in res.output
    res = CliRunner().invoke(app, ["navigate", "--planners", "astar", "--localizers", "oracle", "--families", "home",
                                   "--scenes", "1", "--pairs", "1", "--max-seconds", "1", "--no-gif",
                                   "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "Home SR" in res.output


@pytest.mark.slow
def test_astar_oracle_reaches_home_goals():
    """The world is navigable: astar with oracle poses succeeds on a few home episodes (the full bar is measured
    by ``logogeo navigate``)."""
    runner = nav.EpisodeRunner(["astar"])
    try:
        rows = [runner.run(nav.NavJob("astar", "oracle", nav.EpisodeSpec("home", i, 0, 0))) for i in range(2)]
    finally:
        runner.close()
    assert sum(r["success"] for r in rows) >= 1
    for r in rows:
        if r["success"]:  # SPL's shortest path is a lower bound: no robot path is shorter (2.5 cm tolerance)
            assert 0.5 < r["spl"] < 1.0 and r["ne_m"] <= 1.0
            assert r["path_length_m"] >= r["shortest_m"] - 0.025


def test_end_to_end_planner_runs_once_beside_no_localizer(tmp_path):
    """logoplanner reads no estimate: one row per episode labelled 'none', flat in the drift-sweep plot."""
    pytest.importorskip("torch")
    import planners

    assert planners.uses_localizer("astar") and planners.uses_localizer("diffusion")
    assert not planners.uses_localizer("logoplanner")
    assert nav.parse_localizer(nav.NO_LOCALIZER) == ("oracle", {}, None)
    with pytest.raises(ConfigError, match="not a localizer"):
        nav.run_navigation(["astar"], [nav.NO_LOCALIZER], tmp_path)
    settings = nav.NavSettings(max_seconds=0.5)
    rows, summ = nav.run_navigation(["astar", "logoplanner"], ["drifted@0", "drifted@5"], tmp_path,
                                    families=["home"], scenes=1, pairs=1, settings=settings, gif=False,
                                    progress=False)
    assert sorted((r["planner"], r["localizer"]) for r in rows) == [
        ("astar", "drifted@0"), ("astar", "drifted@5"), ("logoplanner", nav.NO_LOCALIZER)]
    assert "none (end to end)" in nav.table_one(summ)
    logo = next(r for r in rows if r["planner"] == "logoplanner")
    assert logo["pose_source"] == "planner" and logo["final_pose_error_m"] is not None  # its own odometry
    assert logo["weights"] == f"logoplanner:{planners.weights_digest('logoplanner')}"  # part of the resume key
    assert next(r for r in rows if r["planner"] == "astar")["weights"] is None
    assert nav_plan._weights_of("diffusion", "implicit", {}).startswith("diffusion:") and "|implicit:" in \
        nav_plan._weights_of("diffusion", "implicit", {})
    assert (tmp_path / "drift_sweep.png").exists()


_TIMINGS = ("wall_s", "ms_per_step", "loc_ms_per_step", "loop_ms_per_step")


def _plain(output: str) -> str:
    """A usage error's text without rich's box and line wrapping."""
    import re

    return re.sub(r"[\s│╭╮╰╯─]+", " ", output).replace("- ", "-")


def _episode_rows(out):
    rows = json.loads((out / "episodes" / "results.json").read_text())
    return [{k: v for k, v in r.items() if k not in _TIMINGS} for r in rows]


def test_navigate_manifest_rerun_gives_identical_rows(tmp_path):
    """A tiny run writes manifest.json; --manifest reruns exactly its episodes and settings into a fresh
    folder with identical rows (timings aside); options that conflict with it are usage errors."""
    from typer.testing import CliRunner

    from eval.cli import app
    from eval.results import RESULTS_SCHEMA

    a, b = tmp_path / "a", tmp_path / "b"
    res = CliRunner().invoke(app, ["navigate", "-p", "astar", "-l", "oracle", "--families", "home", "--scenes", "1",
                                   "--pairs", "1", "--max-seconds", "2", "--no-gif", "-o", str(a)])
    assert res.exit_code == 0, res.output
    man = json.loads((a / "manifest.json").read_text())
    assert man["schema"] == RESULTS_SCHEMA and man["split"] == "test" and man["settings"]["max_seconds"] == 2.0
    assert man["sensor"]["name"] == "kinect-v1" and man["sensor"]["profile"]
    assert man["planners"] == ["astar"] and man["localizers"] == ["oracle"]
    (ep,) = man["episodes"]
    assert (ep["family"], ep["scene"], ep["pair"], ep["seed"]) == ("home", 0, 0, 0)
    assert ep["scene_seed"] == nav.split_scene_seed("test", 0, 0)
    scene, episode, mount = nav.make_episode(nav.EpisodeSpec("home", 0, 0, 0))
    assert ep["start"] == pytest.approx(list(episode.start)) and ep["goal"] == pytest.approx(list(episode.goal))
    assert ep["goal_start"] == pytest.approx(list(episode.to_start_frame(episode.goal)))
    assert (ep["mount"]["height"], ep["mount"]["pitch"]) == pytest.approx((mount.height, mount.pitch))
    res = CliRunner().invoke(app, ["navigate", "--manifest", str(a / "manifest.json"), "--no-gif", "-o", str(b)])
    assert res.exit_code == 0, res.output
    assert _episode_rows(b) == _episode_rows(a)
    assert json.loads((b / "manifest.json").read_text()) == man
    # equal values beside the manifest are fine (and resume); conflicting ones are usage errors
    res = CliRunner().invoke(app, ["navigate", "--manifest", str(a / "manifest.json"), "--max-seconds", "2",
                                   "--split", "test", "--no-gif", "-o", str(b)])
    assert res.exit_code == 0, res.output
    for opts, what in ((["--scenes", "2"], "--scenes"), (["--max-seconds", "5"], "max_seconds"),
                       (["--split", "val"], "--split"), (["--sensor", "clean"], "sensor")):
        res = CliRunner().invoke(app, ["navigate", "--manifest", str(a / "manifest.json"), *opts, "-o",
                                       str(tmp_path / "c")])
        assert res.exit_code == 2 and what in _plain(res.output) and "manifest" in res.output, (opts, res.output)
    # library: the same rerun, and a manifest whose episodes this code does not generate
    rows, _ = nav.run_navigation(["astar"], ["oracle"], tmp_path / "d", manifest=a / "manifest.json", gif=False,
                                 progress=False)
    assert [{k: v for k, v in r.items() if k not in _TIMINGS} for r in rows] == _episode_rows(a)
    with pytest.raises(ConfigError, match="conflict"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "e", manifest=a / "manifest.json", seed=1)
    bad = dict(man, episodes=[dict(ep, start=[0.0, 0.0, 0.0])])
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ConfigError, match="start"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "e", manifest=tmp_path / "bad.json", progress=False)


def test_navigate_manifest_of_another_schema_is_a_usage_error(tmp_path):
    from typer.testing import CliRunner

    from eval.cli import app
    from eval.results import RESULTS_SCHEMA

    m = {"format": "logogeo-navigate-manifest", "schema": RESULTS_SCHEMA + 7, "split": "test", "seed": 0,
         "settings": nav.NavSettings().to_dict(), "episodes": []}
    (tmp_path / "m.json").write_text(json.dumps(m))
    res = CliRunner().invoke(app, ["navigate", "--manifest", str(tmp_path / "m.json"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    text = _plain(res.output)
    assert f"has schema {RESULTS_SCHEMA + 7}," in text and f"this code has schema {RESULTS_SCHEMA}:" in text, text
    (tmp_path / "x.json").write_text("[1]")
    res = CliRunner().invoke(app, ["navigate", "--manifest", str(tmp_path / "x.json"), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and "not a navigate manifest" in _plain(res.output)


def test_navigate_val_split_rows_key_and_table(tmp_path):
    """--split val runs other scenes; the split is in the rows, the key (both splits live in one folder),
    the summary and table.md; rows written before splits existed resume as test rows."""
    from typer.testing import CliRunner

    from eval.cli import app

    base = ["navigate", "-p", "astar", "-l", "oracle", "--families", "home", "--scenes", "1", "--pairs", "1",
            "--max-seconds", "1", "--no-gif", "-o", str(tmp_path)]
    assert CliRunner().invoke(app, base).exit_code == 0
    res = CliRunner().invoke(app, [*base, "--split", "val"])
    assert res.exit_code == 0, res.output
    rows = json.loads((tmp_path / "episodes" / "results.json").read_text())
    assert sorted(r["split"] for r in rows) == ["test", "val"]
    val = next(r for r in rows if r["split"] == "val")
    assert val["scene_seed"] == nav.split_scene_seed("val", 0, 0) != nav.split_scene_seed("test", 0, 0)
    assert "val split" in (tmp_path / "table.md").read_text()
    assert {r["split"] for r in json.loads((tmp_path / "results.json").read_text())} == {"val"}
    assert json.loads((tmp_path / "manifest.json").read_text())["split"] == "val"
    for r in rows:  # an old folder: no split field
        del r["split"]
    (tmp_path / "episodes" / "results.json").write_text(json.dumps([r for r in rows if not r["scene_seed"] & 2**31]))
    mtime = (tmp_path / "episodes" / "results.json").stat().st_mtime_ns
    assert CliRunner().invoke(app, base).exit_code == 0
    assert (tmp_path / "episodes" / "results.json").stat().st_mtime_ns == mtime  # resumed, nothing re-run
    res = CliRunner().invoke(app, [*base, "--split", "former-test"])
    assert res.exit_code == 2 and "unknown split 'former-test'" in _plain(res.output)


def test_batch_option_rows_equal_one_at_a_time(tmp_path):
    """--batch 2 (lockstep) gives the rows of --batch 1 (timings aside); --batch 0 is a ConfigError."""
    pytest.importorskip("mujoco")
    timing = {"wall_s", "ms_per_step", "loc_ms_per_step", "loop_ms_per_step"}
    kw = dict(families=["home"], scenes=1, pairs=2, settings=nav.NavSettings(max_seconds=1.0, width=64, height=48),
              gif=False, progress=False)
    with pytest.raises(ConfigError, match="--batch"):
        nav.run_navigation(["astar"], ["oracle"], tmp_path / "x", batch=0, **kw)
    one, _ = nav.run_navigation(["astar"], ["oracle"], tmp_path / "a", batch=1, **kw)
    two, _ = nav.run_navigation(["astar"], ["oracle"], tmp_path / "b", batch=2, **kw)
    key = lambda r: (r["scene"], r["pair"])  # noqa: E731
    strip = lambda rows: sorted(({k: v for k, v in r.items() if k not in timing} for r in rows), key=key)  # noqa: E731
    assert strip(one) == strip(two) and len(one) == 2
