"""Tests for logogeo.trajectory: the Trajectory type, TUM files, association, Umeyama, align.

Reference behaviour is evo 1.38 (its python API is called directly where it defines the
answer); real TUM files come from ../shared/data (tests marked ``data`` skip without them).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from logogeo.lie import SE2, SE3
from logogeo.trajectory import (
    Aligned,
    AlignmentError,
    TimedPose,
    Trajectory,
    TUMFormatError,
    align,
    associate,
    associate_indices,
    read_tum,
    umeyama,
    write_tum,
)

evo_sync = pytest.importorskip("evo.core.sync")
from evo.core import geometry as evo_geometry  # noqa: E402
from evo.core.trajectory import PoseTrajectory3D  # noqa: E402
from evo.tools import file_interface as evo_files  # noqa: E402

from _shared import DATA_ROOT, needs  # noqa: E402

TUM_DIR = DATA_ROOT / "tum_trajectories"
PAIRS = [
    ("freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", 786),
    ("fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", 2225),
]
needs_data = needs("tum_trajectories")

SETTINGS = settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def random_matrices(rng: np.random.Generator, n: int, step: float = 0.1) -> np.ndarray:
    """A smooth random SE3 walk: (n, 4, 4)."""
    rv = np.cumsum(rng.normal(scale=0.05, size=(n, 3)), axis=0)
    pos = np.cumsum(rng.normal(scale=step, size=(n, 3)), axis=0)
    M = np.tile(np.eye(4), (n, 1, 1))
    M[:, :3, :3] = Rotation.from_rotvec(rv).as_matrix()
    M[:, :3, 3] = pos
    return M


def random_traj(rng: np.random.Generator, n: int = 50, t0: float = 100.0) -> Trajectory:
    ts = t0 + np.cumsum(rng.uniform(0.02, 0.05, size=n))
    return Trajectory.from_matrices(ts, random_matrices(rng, n))


def planar_traj(rng: np.random.Generator, n: int = 40) -> Trajectory:
    ts = np.cumsum(rng.uniform(0.02, 0.05, size=n))
    xy = np.cumsum(rng.normal(scale=0.1, size=(n, 2)), axis=0)
    th = np.cumsum(rng.normal(scale=0.1, size=n))
    return Trajectory(ts, SE2.from_xytheta(xy[:, 0], xy[:, 1], th))


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(poses_se3=list(np.array(traj.matrices)), timestamps=traj.timestamps)


def random_se3_matrix(rng: np.random.Generator, t_scale: float = 2.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    T[:3, 3] = rng.normal(scale=t_scale, size=3)
    return T


# ---------------------------------------------------------------------------------------------
# Trajectory
# ---------------------------------------------------------------------------------------------


def test_construction_and_protocol() -> None:
    rng = np.random.default_rng(0)
    traj = random_traj(rng, 20)
    assert len(traj) == 20
    assert not traj.is_planar and traj.dim == 3
    item = traj[3]
    assert isinstance(item, TimedPose)
    assert item.timestamp == traj.timestamps[3]
    np.testing.assert_allclose(item.pose.as_matrix(), traj.matrices[3], atol=1e-12)
    assert traj[-1].timestamp == traj.timestamps[-1]
    with pytest.raises(IndexError):
        traj[20]
    sub = traj[2:10:2]
    assert isinstance(sub, Trajectory) and len(sub) == 4
    np.testing.assert_array_equal(sub.timestamps, traj.timestamps[2:10:2])
    np.testing.assert_array_equal(sub.matrices, traj.matrices[2:10:2])  # exact
    np.testing.assert_array_equal(sub.poses.as_matrix(), traj.matrices[2:10:2])
    mask = np.zeros(20, dtype=bool)
    mask[[1, 5]] = True
    np.testing.assert_array_equal(traj[mask].timestamps, traj.timestamps[[1, 5]])
    np.testing.assert_array_equal(traj[np.array([0, 19])].timestamps, traj.timestamps[[0, 19]])
    assert traj.positions.shape == (20, 3)
    assert "SE3" in repr(traj) and "20 poses" in repr(traj)
    assert [tp.timestamp for tp in traj] == list(traj.timestamps)


def test_immutable_arrays() -> None:
    traj = random_traj(np.random.default_rng(1), 5)
    with pytest.raises(ValueError):
        traj.timestamps[0] = 0.0
    with pytest.raises(ValueError):
        traj.positions[0, 0] = 1.0
    with pytest.raises(AttributeError):
        traj.foo = 1  # type: ignore[attr-defined]
    ts = np.arange(5.0)
    t2 = Trajectory(ts, traj.poses)
    ts[0] = 99.0  # the trajectory keeps its own copy
    assert t2.timestamps[0] == 0.0


def test_validation_errors() -> None:
    M = random_matrices(np.random.default_rng(2), 4)
    poses = SE3.from_matrix(M)
    with pytest.raises(ValueError, match="one pose per timestamp"):
        Trajectory(np.arange(3.0), poses)
    with pytest.raises(ValueError, match="non-decreasing"):
        Trajectory(np.array([0.0, 1.0, 0.5, 2.0]), poses)
    with pytest.raises(ValueError, match="finite"):
        Trajectory(np.array([0.0, np.nan, 1.0, 2.0]), poses)
    with pytest.raises(ValueError, match="1-D"):
        Trajectory(np.zeros((4, 1)), poses)
    with pytest.raises(TypeError, match="SE3 or SE2"):
        Trajectory(np.arange(4.0), M)  # type: ignore[arg-type]
    bad = M.copy()
    bad[2, 0, 3] = np.nan
    with pytest.raises(ValueError):
        Trajectory.from_matrices(np.arange(4.0), bad)
    # repeated timestamps are allowed (real TUM ground truth has them)
    t = Trajectory(np.array([0.0, 1.0, 1.0, 2.0]), poses)
    assert len(t) == 4


def test_path_length_and_cumulative_distances() -> None:
    traj = random_traj(np.random.default_rng(3), 30)
    p = traj.positions
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = traj.cumulative_distances()
    assert cum.shape == (30,) and cum[0] == 0.0
    np.testing.assert_allclose(cum[1:], np.cumsum(steps), rtol=1e-12)
    assert traj.path_length() == pytest.approx(steps.sum(), rel=1e-12)
    evo_traj = to_evo(traj)
    assert traj.path_length() == pytest.approx(evo_traj.path_length, rel=1e-12)


def test_transform_and_scaled() -> None:
    rng = np.random.default_rng(4)
    traj = random_traj(rng, 10)
    T = random_se3_matrix(rng)
    moved = traj.transform(SE3.from_matrix(T))
    np.testing.assert_allclose(moved.matrices, T @ traj.matrices, atol=1e-12)
    np.testing.assert_allclose(traj.transform(T).matrices, moved.matrices, atol=1e-15)
    with pytest.raises(ValueError):
        traj.transform(np.eye(3))
    s = traj.scaled(2.5)
    np.testing.assert_allclose(s.positions, 2.5 * traj.positions, atol=1e-12)
    np.testing.assert_allclose(s.matrices[:, :3, :3], traj.matrices[:, :3, :3], atol=1e-12)


def test_planar_conversions() -> None:
    rng = np.random.default_rng(5)
    traj = random_traj(rng, 15)
    planar = traj.to_planar()
    assert planar.is_planar and planar.dim == 2 and planar.positions.shape == (15, 2)
    expected = traj.poses.to_planar()
    np.testing.assert_allclose(planar.matrices, expected.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(planar.positions, traj.positions[:, :2], atol=1e-12)
    assert planar.to_planar() is planar
    back = planar.to_se3()
    assert not back.is_planar
    np.testing.assert_allclose(back.positions[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(back.positions[:, :2], planar.positions, atol=1e-12)
    assert "SE2" in repr(planar)


# ---------------------------------------------------------------------------------------------
# TUM files
# ---------------------------------------------------------------------------------------------


def test_read_tum_comments_blank_lines_and_str_path(tmp_path: Path) -> None:
    f = tmp_path / "t.txt"
    f.write_text(
        "# timestamp tx ty tz qx qy qz qw\n"
        "\n"
        "1.0 1 2 3 0 0 0 1\n"
        "   \n"
        "# a comment\n"
        "2.5 4 5 6 0 0 0.7071067811865476 0.7071067811865476  # trailing comment\n"
        "3.0 0 0 0 0 0 0 2\n"  # not normalised: normalised on read
    )
    for path in (f, str(f)):
        traj = read_tum(path)
        assert len(traj) == 3
        np.testing.assert_array_equal(traj.timestamps, [1.0, 2.5, 3.0])
        np.testing.assert_array_equal(traj.positions[0], [1.0, 2.0, 3.0])
        Rz = traj.matrices[1, :3, :3]
        np.testing.assert_allclose(Rz, Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12)
        np.testing.assert_allclose(traj.matrices[2], np.eye(4), atol=1e-15)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("2.0 1 2 3 0 0 0\n", "expected 8 columns"),
        ("2.0 1 2 3 0 0 0 1 5\n", "expected 8 columns"),
        ("2.0 1 abc 3 0 0 0 1\n", "non-numeric value 'abc' in column 3"),
        ("2.0 1 nan 3 0 0 0 1\n", "non-finite value 'nan' in column 3"),
        ("2.0 1 2 3 0 0 0 inf\n", "non-finite"),
        ("2.0 1 2 3 0 0 0 0\n", "zero quaternion"),
        ("0.5 1 2 3 0 0 0 1\n", "non-decreasing"),
    ],
)
def test_read_tum_errors_name_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    f = tmp_path / "bad.txt"
    f.write_text("# header\n1.0 0 0 0 0 0 0 1\n\n" + line)
    with pytest.raises(TUMFormatError, match=message) as info:
        read_tum(f)
    assert f"{f}:4:" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_read_tum_empty_and_missing(tmp_path: Path) -> None:
    f = tmp_path / "empty.txt"
    f.write_text("# only a comment\n\n")
    with pytest.raises(TUMFormatError, match="no poses"):
        read_tum(f)
    with pytest.raises(FileNotFoundError):
        read_tum(tmp_path / "missing.txt")


def test_write_tum_atomic_and_readable_by_evo(tmp_path: Path) -> None:
    traj = random_traj(np.random.default_rng(6), 25)
    f = tmp_path / "out.txt"
    f.write_text("old content\n")
    write_tum(f, traj)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temp file left
    evo_traj = evo_files.read_tum_trajectory_file(str(f))
    np.testing.assert_array_equal(evo_traj.timestamps, traj.timestamps)
    np.testing.assert_allclose(np.array(evo_traj.poses_se3), traj.matrices, atol=1e-12)


def test_write_tum_failure_keeps_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    traj = random_traj(np.random.default_rng(7), 5)
    f = tmp_path / "out.txt"
    f.write_text("old content\n")

    def boom(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_tum(f, traj)
    assert f.read_text() == "old content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_write_tum_planar_as_z0(tmp_path: Path) -> None:
    planar = planar_traj(np.random.default_rng(8), 12)
    f = tmp_path / "planar.txt"
    write_tum(f, planar)
    back = read_tum(f)
    assert not back.is_planar
    np.testing.assert_allclose(back.positions[:, 2], 0.0, atol=0)
    np.testing.assert_allclose(back.to_planar().matrices, planar.matrices, atol=1e-12)


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),
    t0=st.floats(0.0, 2e9),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
)
def test_tum_round_trip(tmp_path: Path, seed: int, n: int, t0: float, scale: float) -> None:
    rng = np.random.default_rng(seed)
    ts = t0 + np.cumsum(rng.uniform(0.0, 0.1, size=n))  # repeated stamps possible
    M = random_matrices(rng, n, step=scale)
    traj = Trajectory.from_matrices(ts, M)
    f = tmp_path / f"rt_{seed}_{n}.txt"
    write_tum(f, traj)
    back = read_tum(f)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)
    np.testing.assert_array_equal(back.positions, traj.positions)
    np.testing.assert_allclose(back.matrices[:, :3, :3], traj.matrices[:, :3, :3], atol=1e-14)


@pytest.mark.data
@needs_data
@pytest.mark.parametrize("name", sorted({p[0] for p in PAIRS} | {p[1] for p in PAIRS}))
def test_read_tum_matches_evo(name: str) -> None:
    ours = read_tum(TUM_DIR / name)
    theirs = evo_files.read_tum_trajectory_file(str(TUM_DIR / name))
    np.testing.assert_array_equal(ours.timestamps, theirs.timestamps)
    np.testing.assert_array_equal(ours.positions, theirs.positions_xyz)
    np.testing.assert_allclose(ours.matrices, np.array(theirs.poses_se3), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# association
# ---------------------------------------------------------------------------------------------


def _evo_associate(ref: Trajectory, est: Trajectory, max_diff: float, offset: float = 0.0):
    return evo_sync.associate_trajectories(
        to_evo(ref), to_evo(est), max_diff=max_diff, offset_2=offset
    )


@pytest.mark.data
@needs_data
@pytest.mark.parametrize(("ref_name", "est_name", "count"), PAIRS)
def test_associate_matches_evo_on_tum(ref_name: str, est_name: str, count: int) -> None:
    ref = read_tum(TUM_DIR / ref_name)
    est = read_tum(TUM_DIR / est_name)
    a_ref, a_est = associate(ref, est, max_diff=0.02)
    assert len(a_ref) == len(a_est) == count
    e_ref, e_est = evo_sync.associate_trajectories(
        evo_files.read_tum_trajectory_file(str(TUM_DIR / ref_name)),
        evo_files.read_tum_trajectory_file(str(TUM_DIR / est_name)),
        max_diff=0.02,
    )
    np.testing.assert_array_equal(a_ref.timestamps, e_ref.timestamps)
    np.testing.assert_array_equal(a_est.timestamps, e_est.timestamps)
    np.testing.assert_array_equal(a_ref.positions, e_ref.positions_xyz)


def _stamps(rng: np.random.Generator, n: int, t0: float, lo: float, hi: float) -> np.ndarray:
    return t0 + np.cumsum(rng.uniform(lo, hi, size=n))


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n_ref=st.integers(1, 60),
    n_est=st.integers(1, 60),
    max_diff=st.sampled_from([0.0, 0.005, 0.01, 0.02, 0.05]),
    offset=st.sampled_from([0.0, 0.013, -0.3]),
    quantize=st.booleans(),
)
def test_associate_matches_evo_random(
    seed: int, n_ref: int, n_est: int, max_diff: float, offset: float, quantize: bool
) -> None:
    rng = np.random.default_rng(seed)
    ts_ref = _stamps(rng, n_ref, 10.0, 0.0, 0.04)
    ts_est = _stamps(rng, n_est, 10.0 + rng.uniform(-0.2, 0.2), 0.0, 0.05)
    if quantize:  # exact ties and repeated stamps
        ts_ref, ts_est = np.round(ts_ref, 2), np.round(ts_est, 2)
    ref = Trajectory.from_matrices(ts_ref, random_matrices(rng, n_ref))
    est = Trajectory.from_matrices(ts_est, random_matrices(rng, n_est))
    i_ref, i_est = associate_indices(ts_ref, ts_est, max_diff=max_diff, offset=offset)
    try:
        e_ref, e_est = _evo_associate(ref, est, max_diff, offset)
    except evo_sync.SyncException:
        assert i_ref.size == 0
        with pytest.raises(ValueError, match="no matching timestamps"):
            associate(ref, est, max_diff=max_diff, offset=offset)
        return
    a_ref, a_est = associate(ref, est, max_diff=max_diff, offset=offset)
    np.testing.assert_array_equal(a_ref.timestamps, e_ref.timestamps)
    np.testing.assert_array_equal(a_est.timestamps, e_est.timestamps)
    np.testing.assert_allclose(a_est.matrices, np.array(e_est.poses_se3), atol=1e-12)

    # properties: within max_diff, monotone, the sparser side used at most once, nearest
    assert np.all(np.abs(ts_est[i_est] + offset - ts_ref[i_ref]) <= max_diff + 1e-12)
    assert np.all(np.diff(i_ref) >= 0) and np.all(np.diff(i_est) >= 0)
    sparse = i_ref if n_est > n_ref else i_est
    assert np.unique(sparse).size == sparse.size
    if n_est > n_ref:
        for a, b in zip(i_ref, i_est):
            assert abs(ts_est[b] + offset - ts_ref[a]) <= np.min(np.abs(ts_est + offset - ts_ref[a]))
    else:
        for a, b in zip(i_ref, i_est):
            assert abs(ts_ref[a] - offset - ts_est[b]) <= np.min(np.abs(ts_ref - offset - ts_est[b]))


def test_associate_identity_and_disjoint() -> None:
    traj = random_traj(np.random.default_rng(9), 30)
    a, b = associate(traj, traj)
    np.testing.assert_array_equal(a.timestamps, traj.timestamps)
    np.testing.assert_array_equal(b.timestamps, traj.timestamps)
    later = traj.with_timestamps(traj.timestamps + 1000.0)
    with pytest.raises(ValueError, match="no matching timestamps"):
        associate(traj, later)
    a, b = associate(traj, later, offset=-1000.0)
    assert len(a) == 30
    np.testing.assert_array_equal(b.timestamps, later.timestamps)  # own stamps kept


# ---------------------------------------------------------------------------------------------
# Umeyama and align
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 80), with_scale=st.booleans())
def test_umeyama_matches_evo(seed: int, n: int, with_scale: bool) -> None:
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, 3))
    dst = rng.normal(size=(n, 3)) * rng.uniform(0.1, 10) + rng.normal(size=3)
    R, t, s = umeyama(src, dst, with_scale)
    R_e, t_e, s_e = evo_geometry.umeyama_alignment(src.T, dst.T, with_scale)
    np.testing.assert_allclose(R, R_e, atol=1e-9)
    np.testing.assert_allclose(t, t_e, atol=1e-9)
    assert s == pytest.approx(s_e, abs=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 50), dim=st.sampled_from([2, 3]))
def test_umeyama_recovers_similarity(seed: int, n: int, dim: int) -> None:
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, dim))
    if dim == 3:
        R0 = Rotation.random(random_state=seed).as_matrix()
    else:
        a = rng.uniform(-np.pi, np.pi)
        R0 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    t0 = rng.normal(size=dim)
    s0 = rng.uniform(0.2, 5.0)
    dst = s0 * src @ R0.T + t0
    R, t, s = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(R, R0, atol=1e-9)
    np.testing.assert_allclose(t, t0, atol=1e-8)
    assert s == pytest.approx(s0, rel=1e-9)
    R, t, s = umeyama(src, src @ R0.T + t0)
    assert s == 1.0
    np.testing.assert_allclose(R, R0, atol=1e-9)


def test_umeyama_degenerate_inputs() -> None:
    rng = np.random.default_rng(10)
    with pytest.raises(AlignmentError, match="at least 3"):
        umeyama(rng.normal(size=(2, 3)), rng.normal(size=(2, 3)))
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0])
    with pytest.raises(AlignmentError, match="collinear"):
        umeyama(line, line + 1.0)
    same = np.ones((5, 3))
    with pytest.raises(AlignmentError):
        umeyama(same, same)
    with pytest.raises(AlignmentError, match="at least 2"):
        umeyama(np.zeros((1, 2)), np.zeros((1, 2)))
    # collinear points are fine in the plane: the in-plane rotation is determined
    line2 = np.outer(np.linspace(0, 1, 10), [1.0, 2.0])
    R, t, s = umeyama(line2, line2 + 1.0)
    np.testing.assert_allclose(R, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(t, [1.0, 1.0], atol=1e-12)
    with pytest.raises(ValueError, match="same|must both"):
        umeyama(np.zeros((4, 3)), np.zeros((5, 3)))
    assert issubclass(AlignmentError, ValueError)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), planar=st.booleans())
def test_align_rigid_copy(seed: int, planar: bool) -> None:
    rng = np.random.default_rng(seed)
    ref = planar_traj(rng, 30) if planar else random_traj(rng, 30)
    if planar:
        a = rng.uniform(-np.pi, np.pi)
        T = SE2.from_xytheta(rng.normal(), rng.normal(), a)
    else:
        T = SE3.from_matrix(random_se3_matrix(rng))
    est = ref.transform(T)
    out = align(ref, est, "se3")
    assert isinstance(out, Aligned)
    np.testing.assert_allclose(out.trajectory.matrices, ref.matrices, atol=1e-9)
    np.testing.assert_allclose(
        (out.transform.as_matrix() @ T.as_matrix()), np.eye(4 if not planar else 3), atol=1e-9
    )
    assert out.scale == 1.0
    # Sim3 recovers the scale
    s0 = float(rng.uniform(0.3, 3.0))
    scaled = est.scaled(s0)
    out = align(ref, scaled, "sim3")
    assert out.scale == pytest.approx(1.0 / s0, rel=1e-9)
    np.testing.assert_allclose(out.trajectory.positions, ref.positions, atol=1e-9)
    # origin alignment: first poses coincide
    out = align(ref, est, "origin")
    np.testing.assert_allclose(out.trajectory.matrices[0], ref.matrices[0], atol=1e-9)
    np.testing.assert_allclose(out.trajectory.matrices, ref.matrices, atol=1e-8)
    out = align(ref, est, "none")
    assert out.trajectory is est and out.scale == 1.0


@pytest.mark.parametrize("method", ["se3", "sim3", "origin"])
def test_align_matches_evo(method: str) -> None:
    rng = np.random.default_rng(11)
    ref = random_traj(rng, 60)
    noise = np.tile(np.eye(4), (60, 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.02, size=(60, 3))).as_matrix()
    noise[:, :3, 3] = rng.normal(scale=0.05, size=(60, 3))
    est = Trajectory.from_matrices(ref.timestamps, ref.matrices @ noise, project=True)
    est = est.transform(random_se3_matrix(rng))
    e_est, e_ref = to_evo(est), to_evo(ref)
    if method == "origin":
        e_est.align_origin(e_ref)
    else:
        e_est.align(e_ref, correct_scale=(method == "sim3"))
    out = align(ref, est, method)  # type: ignore[arg-type]
    np.testing.assert_allclose(out.trajectory.matrices, np.array(e_est.poses_se3), atol=1e-9)
    # first-n alignment as evo's n_to_align
    e_est2 = to_evo(est)
    e_est2.align(e_ref, n=10)
    np.testing.assert_allclose(
        align(ref, est, "se3", n=10).trajectory.matrices, np.array(e_est2.poses_se3), atol=1e-9
    )


def test_align_errors() -> None:
    rng = np.random.default_rng(12)
    ref = random_traj(rng, 10)
    with pytest.raises(ValueError, match="equal lengths"):
        align(ref, ref[:5])
    with pytest.raises(TypeError, match="SE3 or both SE2"):
        align(ref, ref.to_planar())
    with pytest.raises(ValueError, match="unknown method"):
        align(ref, ref, "affine")  # type: ignore[arg-type]
    with pytest.raises(AlignmentError):
        align(ref[:2], ref[:2])
