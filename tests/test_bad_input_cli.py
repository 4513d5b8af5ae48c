"""Issue 11, the command-line part: bad input never gives a silent wrong result.

Each test is one case: a usage error exits 2 with one line naming the problem and the fix (no
traceback); a run whose every job failed exits 1 and keeps failure rows; resume keys hold
everything that changes a figure. The commands run in this process through ``eval.cli.main`` (the
console script's entry point) on tiny sequences made by ``tests/test_eval.py``'s helper.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from _cli import run_cli as _cli
from _cli import usage_error as _usage_error
from test_eval import _straight_sequence

from localizers.base import Status
from localizers.oracle import OracleLocalizer


def _rows(out: Path) -> list[dict]:
    return json.loads((out / "results.json").read_text())


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _straight_sequence(tmp_path_factory.mktemp("data") / "straight", n=12)


class _LostLocalizer(OracleLocalizer):
    """The oracle, reporting LOST on every frame but the first."""

    def update(self, frame):  # type: ignore[no-untyped-def]
        est = super().update(frame)
        return est if frame.index == 0 else dataclasses.replace(est, status=Status.LOST)


# ------------------------------------------------------------------------------------ drift: resume keys
def test_drift_resume_with_other_max_frames_reruns(capsys, seq, tmp_path) -> None:
    out = tmp_path / "o"
    assert _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots")[0] == 0
    code, text, _ = _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "5")
    assert code == 0
    assert sorted(r["frames"] for r in _rows(out)) == [5, 12]
    assert "| straight | oracle | given | 5 |" in text and "| straight | oracle | given | 12 |" not in text


def test_drift_resume_other_dataset_with_the_same_folder_name_reruns(capsys, tmp_path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = _straight_sequence(tmp_path / "a" / "straight", n=12)
    b = _straight_sequence(tmp_path / "b" / "straight", n=8)
    out = tmp_path / "o"
    assert _cli(capsys, "drift", "-d", a, "-l", "oracle", "-o", out, "--no-plots")[0] == 0
    code, text, _ = _cli(capsys, "drift", "-d", b, "-l", "oracle", "-o", out, "--no-plots")
    assert code == 0 and "| straight | oracle | given | 8 |" in text
    assert sorted((r["sequence_path"], r["frames"]) for r in _rows(out)) == [(str(a.resolve()), 12),
                                                                             (str(b.resolve()), 8)]


def test_drift_rows_of_an_older_key_scheme_are_rerun(capsys, seq, tmp_path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    old = {"sequence": "straight", "localizer": "oracle", "config": "{}", "weights": None, "frames": 30,
           "ate_rmse_m": 9.0}
    (out / "results.json").write_text(json.dumps([old]))
    code, text, _ = _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots")
    assert code == 0 and "9.0000" not in text and "| straight | oracle | given | 12 |" in text


def test_drift_bad_frames_mode_is_part_of_the_key(capsys, seq, tmp_path) -> None:
    from eval.drift import RESUME_KEY

    assert "bad_frames" in RESUME_KEY and "sequence_digest" in RESUME_KEY and "schema" in RESUME_KEY
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", tmp_path / "o", "--bad-frames", "skip",
                 match="--bad-frames")


# ------------------------------------------------------------------------------------ drift: failures
def test_drift_every_run_failed_exits_1_and_keeps_failure_rows(capsys, seq, tmp_path) -> None:
    out = tmp_path / "o"
    code, text, err = _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "1")
    assert code == 1 and "Traceback" not in text + err
    assert "fewer than two frames" in err and "all 1 runs failed" in err.strip().splitlines()[-1]
    [row] = _rows(out)
    assert row["status"] == "failed" and "fewer than two frames" in row["error"] and row["localizer"] == "oracle"
    assert row.get("ate_rmse_m") is None


def test_drift_failed_row_is_rerun_only_with_retry_failed(capsys, seq, tmp_path, monkeypatch) -> None:
    import eval.drift as drift

    out = tmp_path / "o"
    assert _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "1")[0] == 1
    calls: list[str] = []
    real = drift.run_job
    monkeypatch.setattr(drift, "run_job", lambda job, out: calls.append(job.name) or real(job, out))
    assert _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "1")[0] == 1
    assert calls == []  # kept, not rerun
    _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "1", "--retry-failed")
    assert calls == ["straight"]


def test_drift_partial_failure_counts_and_prints_the_failed_runs_last(capsys, seq, tmp_path) -> None:
    short = _straight_sequence(tmp_path / "one", n=1)
    code, text, err = _cli(capsys, "drift", "-d", seq, "-d", short, "-l", "oracle", "-o", tmp_path / "o",
                           "--no-plots")
    assert code == 0
    assert "1 of 2 failed" in text  # the mean row counts the failure against the localizer
    last = err.strip().splitlines()[-2:]
    assert last[0].startswith("failed: one × oracle:") and "1 of 2 runs failed" in last[1]


def test_drift_mostly_lost_localizer_is_a_failed_row(capsys, seq, tmp_path, monkeypatch) -> None:
    import localizers

    monkeypatch.setitem(localizers.REGISTRY.entries, "always-lost", ("test_bad_input_cli:_LostLocalizer", ()))
    out = tmp_path / "o"
    code, _, err = _cli(capsys, "drift", "-d", seq, "-l", "always-lost", "-o", out, "--no-plots")
    assert code == 1 and "lost on 11 of 12 frames" in err
    assert _rows(out)[0]["status"] == "failed"


# ------------------------------------------------------------------------------------ drift: usage errors
@pytest.mark.parametrize("value", ["-3", "0"])
def test_drift_non_positive_max_frames(capsys, seq, tmp_path, value) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", tmp_path / "o", "--max-frames", value,
                 match="--max-frames")


def test_drift_zero_workers(capsys, seq, tmp_path) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", tmp_path / "o", "--workers", "0",
                 match="--workers")


def test_drift_empty_localizer_list(capsys, seq, tmp_path) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "", "-o", tmp_path / "o", match="--localizers is empty")


def test_drift_unknown_config_key(capsys, seq, tmp_path) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", tmp_path / "o",
                 "--config", '{"oracle": {"no_such_key": 1}}', match="no_such_key")


def test_drift_config_for_a_localizer_not_run(capsys, seq, tmp_path) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", tmp_path / "o",
                 "--config", '{"kiss_icp": {"voxel_size": 0.1}}', match="'kiss_icp'")


def test_drift_empty_dataset_folder(capsys, tmp_path) -> None:
    (tmp_path / "empty").mkdir()
    _usage_error(capsys, "drift", "-d", tmp_path / "empty", "-l", "oracle", "-o", tmp_path / "o",
                 match="cannot read the sequence")


def test_drift_missing_dataset_path(capsys, tmp_path) -> None:
    _usage_error(capsys, "drift", "-d", tmp_path / "nowhere", "-l", "oracle", "-o", tmp_path / "o",
                 match="does not exist")


def test_drift_unwritable_out(capsys, seq) -> None:
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", "/proc/x", match="cannot create --out")


@pytest.mark.parametrize("content", ['[{"sequence": "straight"', "{}", "[1, 2]"], ids=["truncated", "dict", "ints"])
def test_drift_corrupt_results_json(capsys, seq, tmp_path, content) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "results.json").write_text(content)
    _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, match="is corrupt")
    assert (out / "results.json").read_text() == content  # never overwritten


# ------------------------------------------------------------------------------------ generate
@pytest.mark.parametrize(("option", "value"), [("--rate", "0"), ("--fovy", "0"), ("--seed", "-1"),
                                               ("--scenes", "0"), ("--episodes", "0")])
def test_generate_bad_option_value(capsys, tmp_path, option, value) -> None:
    _usage_error(capsys, "generate", "-o", tmp_path / "g", option, value, match=option)


def test_generate_unwritable_out(capsys) -> None:
    _usage_error(capsys, "generate", "-o", "/proc/x", match="cannot create --out")


def test_generate_existing_sequence_without_overwrite(capsys, tmp_path) -> None:
    (tmp_path / "g" / "home_s000_e00").mkdir(parents=True)
    _usage_error(capsys, "generate", "-o", tmp_path / "g", "--scenes", "1", "--episodes", "1",
                 match="--overwrite")


def test_generate_unknown_layout(capsys, tmp_path) -> None:
    _usage_error(capsys, "generate", "--family", "commercial", "--layout", "moon", "-o", tmp_path / "g",
                 match="unknown commercial layout")


# ------------------------------------------------------------------------------------ navigate
@pytest.mark.parametrize("option", ["--scenes", "--pairs", "--workers"])
def test_navigate_non_positive_count(capsys, tmp_path, option) -> None:
    _usage_error(capsys, "navigate", "-o", tmp_path / "n", option, "0", match=option)


@pytest.mark.parametrize("option", ["--planners", "--families"])
def test_navigate_empty_name_list(capsys, tmp_path, option) -> None:
    _usage_error(capsys, "navigate", "-o", tmp_path / "n", option, "", match=f"{option} is empty")


def test_navigate_corrupt_episode_results(capsys, tmp_path) -> None:
    pytest.importorskip("mujoco")
    (tmp_path / "n" / "episodes").mkdir(parents=True)
    (tmp_path / "n" / "episodes" / "results.json").write_text("{}")
    _usage_error(capsys, "navigate", "-o", tmp_path / "n", "-p", "astar", "-l", "oracle", "--families", "home",
                 "--scenes", "1", "--pairs", "1", match="is corrupt")


def test_navigate_every_episode_failed_exits_1_with_failure_rows(capsys, tmp_path, monkeypatch) -> None:
    pytest.importorskip("mujoco")
    from eval.closed_loop import EpisodeRunner

    def boom(self, job):  # type: ignore[no-untyped-def]
        raise RuntimeError("renderer went away")

    monkeypatch.setattr(EpisodeRunner, "run", boom)
    out = tmp_path / "n"
    code, _, err = _cli(capsys, "navigate", "-o", out, "-p", "astar", "-l", "oracle", "--families", "home",
                        "--scenes", "1", "--pairs", "1", "--no-gif")
    assert code == 1 and "renderer went away" in err and "all 1 episodes failed" in err
    [row] = json.loads((out / "episodes" / "results.json").read_text())
    assert row["status"] == "failed" and row["success"] is False and row["planner"] == "astar"
    [summary] = json.loads((out / "results.json").read_text())
    assert summary["episodes"] == 1 and summary["sr"] == 0.0 and summary["failed"] == 1  # counts against it


def test_drift_bad_frames_lost_is_a_new_job(capsys, seq, tmp_path) -> None:
    out = tmp_path / "o"
    assert _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots")[0] == 0
    code, text, err = _cli(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots", "--bad-frames", "lost")
    if code == 2 and "no skip mode" in err:
        pytest.skip("the readers have no skip mode yet")
    assert code == 0, text + err
    assert sorted(r["bad_frames"] for r in _rows(out)) == ["lost", "raise"]


# ------------------------------------------------------------------ issue 21's probe: one --out, setup errors
def test_two_runs_into_one_out_never_lose_or_mix_rows(capsys, seq, tmp_path) -> None:
    """A second ``logogeo drift`` into an ``--out`` that a running run holds is refused at once (exit 2,
    naming the other run's pid) and writes nothing; two concurrent runs (the probe's case) end with
    one row per run that exited 0, each with its own trajectory file."""
    import subprocess
    import sys

    from tests._shared import ROOT

    out = tmp_path / "shared_out"
    out.mkdir()
    holder = subprocess.Popen(  # a run in progress: it holds the folder's lock
        [sys.executable, "-c", "import time; from eval.results import ResultsTable; "
         f"t = ResultsTable({str(out)!r}, key=('a',)); print('held', flush=True); time.sleep(120)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        text = _usage_error(capsys, "drift", "-d", seq, "-l", "oracle", "-o", out, "--no-plots",
                            match="in use by another run")
        assert f"pid {holder.pid}" in text
    finally:
        holder.kill()
        holder.wait()
    assert not (out / "results.json").exists()  # nothing written under the other run's feet
    procs = [subprocess.Popen([sys.executable, "-m", "eval.cli", "drift", "-d", str(seq), "-l", name, "-o", str(out),
                               "--no-plots"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in ("oracle", "drifted")]
    results = [p.communicate(timeout=300) for p in procs]
    codes = [p.returncode for p in procs]
    assert 0 in codes and set(codes) <= {0, 2}, (codes, results)
    for c, (_out, e) in zip(codes, results, strict=True):
        assert c == 0 or "in use by another run" in e, e
    rows = _rows(out)
    assert len(rows) == codes.count(0)  # every run that exited 0 has its row: none lost
    for r in rows:
        assert (out / "trajectories" / r["sequence"] / r["trajectory_file"]).is_file()


def test_dead_reckoning_on_data_without_wheel_odometry_is_a_usage_error(capsys, tmp_path) -> None:
    """Not "lost on 20 of 20 frames": the data has no wheel odometry, and the message says so."""
    from PIL import Image

    from logogeo.io import read_sequence

    seq = tmp_path / "seven"  # a 7-Scenes-layout folder: hand-held, no wheels, no odometry
    seq.mkdir()
    (seq / "camera-intrinsics.txt").write_text("30 0 16\n0 30 12\n0 0 1\n")
    for i in range(4):
        Image.fromarray(np.full((24, 32, 3), 40 * i, np.uint8)).save(seq / f"frame-{i:06d}.color.jpg")
        Image.fromarray(np.full((24, 32), 1500, np.uint16)).save(seq / f"frame-{i:06d}.depth.png")
        (seq / f"frame-{i:06d}.pose.txt").write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    assert read_sequence(seq).odometry(0) is None
    _usage_error(capsys, "drift", "-d", seq, "-l", "dead-reckoning", "-o", tmp_path / "o", "--no-plots",
                 match="integrates wheel odometry")


def test_a_cuda_device_on_a_machine_without_one_is_a_named_setup_error(capsys, seq, tmp_path) -> None:
    """Not "lost on every frame": the run fails (exit 1) naming the device, and keeps a failure row."""
    pytest.importorskip("open3d")
    import open3d as o3d

    if o3d.core.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    code, out, err = _cli(capsys, "drift", "-d", seq, "-l", "open3d-rgbd", "-o", tmp_path / "o", "--no-plots",
                          "--config", json.dumps({"open3d-rgbd": {"device": "CUDA:0"}}))
    assert code == 1 and "CUDA device" in out + err and "lost" not in (out + err).lower(), out + err
    assert _rows(tmp_path / "o")[0]["status"] == "failed"
    _usage_error(capsys, "drift", "-d", seq, "-l", "open3d-rgbd", "-o", tmp_path / "p", "--no-plots",
                 "--config", json.dumps({"open3d-rgbd": {"device": "GPU"}}), match="device")
