"""``logogeo drift --start-frame/--max-frames``: a stretch of each sequence, with its own resume key."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests._cli import run_cli, usage_error
from tests.test_bad_input_core import _seven_scenes


def _rows(out: Path) -> list[dict]:
    return json.loads((out / "results.json").read_text())


def test_start_frame_runs_the_stretch_and_keys_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seq = _seven_scenes(tmp_path / "seq", n=8)
    out = tmp_path / "out"
    code, _, err = run_cli(capsys, "drift", "--dataset", seq, "-l", "oracle", "-o", out, "--no-plots",
                           "--start-frame", "3", "--max-frames", "4")
    assert code == 0, err
    [row] = _rows(out)
    assert row["frames"] == 4 and row["first_frame"] == 3 and row["max_frames"] == 4
    [traj] = [p for p in (out / "trajectories").rglob("oracle*.txt")]
    stamps = np.loadtxt(traj)[:, 0]
    assert len(stamps) == 4 and "-s3-n4" in traj.name
    # another stretch is another job (not a stale row), the same one resumes
    run_cli(capsys, "drift", "--dataset", seq, "-l", "oracle", "-o", out, "--no-plots", "--max-frames", "4")
    rows = _rows(out)
    assert sorted(r["first_frame"] for r in rows) == [0, 3]
    t0 = {r["first_frame"]: np.loadtxt(p)[0, 0] for r in rows
          for p in (out / "trajectories").rglob("oracle*.txt") if (r["first_frame"] == 3) == ("-s3" in p.name)}
    assert t0[3] > t0[0]  # frames 3.. start later than frames 0..
    run_cli(capsys, "drift", "--dataset", seq, "-l", "oracle", "-o", out, "--no-plots", "--start-frame", "3",
            "--max-frames", "4")
    assert len(_rows(out)) == 2


def test_start_frame_past_the_end_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seq = _seven_scenes(tmp_path / "seq", n=3)
    usage_error(capsys, "drift", "--dataset", seq, "-l", "oracle", "-o", tmp_path / "o", "--no-plots",
                "--start-frame", "5", match="--start-frame 5 is past its last frame (3 frames)")
    usage_error(capsys, "drift", "--dataset", seq, "-l", "oracle", "-o", tmp_path / "o2", "--start-frame", "-1",
                match="--start-frame")
