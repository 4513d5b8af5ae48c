"""``logogeo ape`` / ``logogeo rpe`` (issue 13, "evo's habits"): evo's numbers on two TUM files.

The printed statistics are checked against evo 1.38's python API run here the way ``evo_ape tum``
/ ``evo_rpe tum`` run it (associate, align, APE / RPE of the translation part), and the RMSE
against the reference figures of ../shared/data/README.md. The commands run in this process
through ``eval.cli.main`` (the console script's entry point).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli import run_cli as _cli
from _cli import usage_error as _usage_error

from _shared import DATA_ROOT, needs

pytest.importorskip("evo")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core import sync as evo_sync  # noqa: E402
from evo.core.metrics import PoseRelation, StatisticsType, Unit  # noqa: E402
from evo.tools import file_interface as evo_files  # noqa: E402

TUM_DIR = DATA_ROOT / "tum_trajectories"
needs_data = needs("tum_trajectories")
FR1 = ("freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt")
FR2 = ("fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt")
# ../shared/data/README.md (evo 1.38.1, max_diff 0.02, SE3): associated poses, ATE RMSE, RPE RMSE delta 1 m
README_FIGURES = {FR1: (786, 0.013473, 0.022563), FR2: (2225, 0.008146, 0.013236)}
STATS = ("max", "mean", "median", "min", "rmse", "sse", "std")


def _stats(out: str) -> dict[str, float]:
    table = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in STATS:
            table[parts[0]] = float(parts[1])
    assert set(table) == set(STATS), out
    return table


def _evo(pair: tuple[str, str], align: str, max_diff: float, rpe: tuple[float, Unit, bool] | None = None) -> dict:
    """evo_ape / evo_rpe's figures through evo's API (the steps of evo's ``main_ape`` / ``main_rpe``)."""
    ref = evo_files.read_tum_trajectory_file(str(TUM_DIR / pair[0]))
    est = evo_files.read_tum_trajectory_file(str(TUM_DIR / pair[1]))
    ref, est = evo_sync.associate_trajectories(ref, est, max_diff=max_diff)
    scale = 1.0
    if align != "none":
        scale = est.align(ref, correct_scale=(align == "sim3"))[2]
    if rpe is None:
        metric = evo_metrics.APE(PoseRelation.translation_part)
    else:
        delta, unit, all_pairs = rpe
        metric = evo_metrics.RPE(PoseRelation.translation_part, delta, unit, all_pairs=all_pairs)
    metric.process_data((ref, est))
    figures = {k: metric.get_statistic(StatisticsType(k)) for k in STATS}
    figures["n_poses"] = ref.num_poses
    figures["scale"] = scale
    return figures


def _assert_same(ours: dict[str, float], evo: dict) -> None:
    for k in STATS:
        assert ours[k] == pytest.approx(evo[k], abs=1e-6), k  # printed with 6 decimals


def _paths(pair: tuple[str, str]) -> list[Path]:
    return [TUM_DIR / pair[0], TUM_DIR / pair[1]]


@pytest.mark.data
@needs_data
@pytest.mark.parametrize("pair", [FR1, FR2], ids=["fr1_xyz", "fr2_desk"])
@pytest.mark.parametrize("align", ["se3", "sim3", "none"])
@pytest.mark.parametrize("max_diff", [0.02, None], ids=["max_diff_0.02", "evo_default"])
def test_ape_matches_evo(capsys: pytest.CaptureFixture[str], pair: tuple[str, str], align: str,
                         max_diff: float | None) -> None:
    extra = [] if max_diff is None else ["--t_max_diff", max_diff]
    code, out, err = _cli(capsys, "ape", *_paths(pair), "--align", align, *extra)
    assert code == 0, err
    evo = _evo(pair, align, 0.01 if max_diff is None else max_diff)
    _assert_same(_stats(out), evo)
    assert f"associated poses: {evo['n_poses']} " in out
    if align == "sim3":
        assert f"scale {evo['scale']:.6f}" in out
    if max_diff == 0.02:
        count, ate_rmse, _ = README_FIGURES[pair]
        assert evo["n_poses"] == count
        if align == "se3":
            assert _stats(out)["rmse"] == pytest.approx(ate_rmse, abs=1e-6)


@pytest.mark.data
@needs_data
@pytest.mark.parametrize("pair", [FR1, FR2], ids=["fr1_xyz", "fr2_desk"])
@pytest.mark.parametrize(("delta", "unit", "evo_unit", "all_pairs"), [
    ("1", "frames", Unit.frames, False), ("1", "f", Unit.frames, False), ("10", "frames", Unit.frames, True),
    ("1", "m", Unit.meters, False), ("0.5", "m", Unit.meters, True)])
@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_rpe_matches_evo(capsys: pytest.CaptureFixture[str], pair: tuple[str, str], delta: str, unit: str,
                         evo_unit: Unit, all_pairs: bool, align: str) -> None:
    args = ["rpe", *_paths(pair), "--delta", delta, "--delta_unit", unit, "--align", align, "--t_max_diff", 0.02]
    code, out, err = _cli(capsys, *args, *(["--all_pairs"] if all_pairs else []))
    assert code == 0, err
    _assert_same(_stats(out), _evo(pair, align, 0.02, (float(delta), evo_unit, all_pairs)))
    if (delta, unit, all_pairs, align) == ("1", "m", False, "se3"):
        assert _stats(out)["rmse"] == pytest.approx(README_FIGURES[pair][2], abs=1e-6)


@pytest.mark.data
@needs_data
def test_rpe_defaults_are_evo_rpe_with_se3(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _cli(capsys, "rpe", *_paths(FR1))
    assert code == 0
    assert "delta = 1 (frames) using consecutive pairs" in out and "SE(3)" in out
    _assert_same(_stats(out), _evo(FR1, "se3", 0.01, (1.0, Unit.frames, False)))


@pytest.mark.data
@needs_data
@pytest.mark.parametrize("command", ["ape", "rpe"])
def test_plot_writes_png(capsys: pytest.CaptureFixture[str], tmp_path: Path, command: str) -> None:
    png = tmp_path / "sub" / f"{command}.png"
    extra = ["--delta", "1", "--delta_unit", "m"] if command == "rpe" else []
    code, out, err = _cli(capsys, command, *_paths(FR1), *extra, "--plot", png)
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert f"plot: {png}" in out


@pytest.fixture
def tum(tmp_path: Path) -> Path:
    path = tmp_path / "a.txt"
    path.write_text("".join(f"{0.1 * i} {0.1 * i} {0.1 * (i % 3)} {0.05 * (i % 2)} 0 0 0 1\n" for i in range(20)))
    return path


@pytest.mark.parametrize("command", ["ape", "rpe"])
def test_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path, tum: Path, command: str) -> None:
    _usage_error(capsys, command, tmp_path / "nope.txt", tum, match="not found")
    _usage_error(capsys, command, tum, tmp_path, match="is a folder")


@pytest.mark.parametrize("command", ["ape", "rpe"])
def test_unreadable_file(capsys: pytest.CaptureFixture[str], tmp_path: Path, tum: Path, command: str) -> None:
    binary = tmp_path / "b.txt"
    binary.write_bytes(b"\x00\xff\xfe garbage\n")
    _usage_error(capsys, command, tum, binary, match="not UTF-8")
    bad = tmp_path / "c.txt"
    bad.write_text("0 1 2 3\n")
    _usage_error(capsys, command, bad, tum, match="expected 8 columns")


@pytest.mark.parametrize("command", ["ape", "rpe"])
def test_no_associated_pairs(capsys: pytest.CaptureFixture[str], tum: Path, command: str) -> None:
    _usage_error(capsys, command, tum, tum, "--t_offset", "100", match="no matching timestamps")


def test_bad_delta_and_plot_path(capsys: pytest.CaptureFixture[str], tmp_path: Path, tum: Path) -> None:
    _usage_error(capsys, "rpe", tum, tum, "--delta", "1.5", match="positive integer")
    _usage_error(capsys, "rpe", tum, tum, "--delta", "50", match="no pose pairs")
    _usage_error(capsys, "rpe", tum, tum, "--delta_unit", "km", match="delta_unit")
    _usage_error(capsys, "ape", tum, tum, "--align", "sim2", match="align")
    (tmp_path / "file").write_text("x")
    _usage_error(capsys, "ape", tum, tum, "--plot", tmp_path / "file" / "a.png", match="cannot be written")


def test_identical_files_have_zero_error(capsys: pytest.CaptureFixture[str], tum: Path) -> None:
    code, out, _ = _cli(capsys, "ape", tum, tum, "--align", "none")
    assert code == 0 and _stats(out)["max"] == 0.0 and "associated poses: 20 " in out
