"""Tests for logogeo.metrics: ATE, RPE and drift, checked against evo 1.38's python API.

The reference figures on the real TUM files (../shared/data/tum_trajectories, tests marked
``data``) are evo 1.38.1 with ``associate max_diff = 0.02`` and SE3 Umeyama without scale.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from logogeo.lie import SE2, SE3
from logogeo.metrics import Drift, ErrorStats, ate, drift, relative_pairs, rpe
from logogeo.trajectory import Trajectory, associate, read_tum

pytest.importorskip("evo")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core import sync as evo_sync  # noqa: E402
from evo.core.metrics import PoseRelation, StatisticsType, Unit  # noqa: E402
from evo.core.trajectory import PoseTrajectory3D  # noqa: E402
from evo.tools import file_interface as evo_files  # noqa: E402

from _shared import DATA_ROOT, needs  # noqa: E402
from test_trajectory import random_matrices  # noqa: E402

TUM_DIR = DATA_ROOT / "tum_trajectories"
needs_data = needs("tum_trajectories")

# (ref, est, associated poses, ATE RMSE, RPE RMSE delta 1 m consecutive) from evo 1.38.1
REFERENCE = [
    ("freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", 786, 0.013473, 0.022563),
    ("fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", 2225, 0.008146, 0.013236),
]
SETTINGS = settings(max_examples=25, deadline=None)
STATS = ("rmse", "mean", "median", "std", "min", "max")


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------




def noisy_pair(
    rng: np.random.Generator, n: int = 80, jitter: bool = True
) -> tuple[Trajectory, Trajectory]:
    """A reference and a drifting, noisy, rigidly moved estimate with its own timestamps."""
    ts = 5.0 + np.cumsum(rng.uniform(0.02, 0.04, size=n))
    M = random_matrices(rng, n)
    ref = Trajectory.from_matrices(ts, M)
    noise = np.tile(np.eye(4), (n, 1, 1))
    noise[:, :3, :3] = Rotation.from_rotvec(
        np.cumsum(rng.normal(scale=0.005, size=(n, 3)), axis=0)
    ).as_matrix()
    noise[:, :3, 3] = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    T[:3, 3] = rng.normal(size=3)
    est_M = T @ (M @ noise)
    est_M[:, :3, :3] = Rotation.from_matrix(est_M[:, :3, :3]).as_matrix()
    ts_est = ts + (rng.uniform(-0.008, 0.008, size=n) if jitter else 0.0)
    keep = np.sort(rng.choice(n, size=int(0.8 * n), replace=False))
    est = Trajectory.from_matrices(np.sort(ts_est[keep]), est_M[keep])
    return ref, est


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(poses_se3=list(np.array(traj.matrices)), timestamps=traj.timestamps)


def evo_prepare(ref: Trajectory, est: Trajectory, align: str, max_diff: float = 0.02):
    e_ref, e_est = evo_sync.associate_trajectories(to_evo(ref), to_evo(est), max_diff=max_diff)
    if align == "se3":
        e_est.align(e_ref)
    elif align == "sim3":
        e_est.align(e_ref, correct_scale=True)
    elif align == "origin":
        e_est.align_origin(e_ref)
    return e_ref, e_est


def assert_stats_equal(ours: ErrorStats, metric: evo_metrics.PE, atol: float = 1e-9) -> None:
    np.testing.assert_allclose(ours.errors, metric.error, atol=atol)
    for name in STATS:
        assert getattr(ours, name) == pytest.approx(
            metric.get_statistic(StatisticsType(name)), abs=atol
        ), name
    assert ours.n == len(metric.error)


# ---------------------------------------------------------------------------------------------
# ErrorStats
# ---------------------------------------------------------------------------------------------


def test_error_stats() -> None:
    s = ErrorStats.from_errors([3.0, 4.0, 0.0, 1.0])
    assert s.rmse == pytest.approx(np.sqrt(26 / 4))
    assert (s.mean, s.median, s.min, s.max, s.n) == (2.0, 2.0, 0.0, 4.0, 4)
    assert s.std == pytest.approx(np.std([3.0, 4.0, 0.0, 1.0]))
    assert s.unit == "m"
    with pytest.raises(ValueError):
        s.errors[0] = 1.0
    with pytest.raises(AttributeError):
        s.rmse = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="empty"):
        ErrorStats.from_errors([])
    assert set(s.as_dict()) == {*STATS, "n"}


# ---------------------------------------------------------------------------------------------
# reference figures on the real files
# ---------------------------------------------------------------------------------------------


@pytest.mark.data
@needs_data
@pytest.mark.parametrize(("ref_name", "est_name", "count", "ate_rmse", "rpe_rmse"), REFERENCE)
def test_reference_figures(
    ref_name: str, est_name: str, count: int, ate_rmse: float, rpe_rmse: float
) -> None:
    ref = read_tum(TUM_DIR / ref_name)
    est = read_tum(TUM_DIR / est_name)
    a = ate(ref, est, align="se3", max_diff=0.02)
    assert a.n == count
    assert a.rmse == pytest.approx(ate_rmse, abs=1e-6)
    r = rpe(ref, est, delta=1.0, unit="m", max_diff=0.02, align="se3")
    assert r.rmse == pytest.approx(rpe_rmse, abs=1e-6)
    assert rpe(ref, est, delta=1.0, unit="m").rmse == pytest.approx(r.rmse, abs=1e-12)


@pytest.mark.data
@needs_data
@pytest.mark.parametrize(("ref_name", "est_name"), [r[:2] for r in REFERENCE])
def test_matches_evo_on_tum(ref_name: str, est_name: str) -> None:
    ref = read_tum(TUM_DIR / ref_name)
    est = read_tum(TUM_DIR / est_name)
    e_ref, e_est = evo_sync.associate_trajectories(
        evo_files.read_tum_trajectory_file(str(TUM_DIR / ref_name)),
        evo_files.read_tum_trajectory_file(str(TUM_DIR / est_name)),
        max_diff=0.02,
    )
    e_est.align(e_ref)
    ape = evo_metrics.APE(PoseRelation.translation_part)
    ape.process_data((e_ref, e_est))
    assert_stats_equal(ate(ref, est), ape)
    ape_rot = evo_metrics.APE(PoseRelation.rotation_angle_deg)
    ape_rot.process_data((e_ref, e_est))
    assert_stats_equal(ate(ref, est, component="rot_deg"), ape_rot, atol=1e-7)
    for relation, component in (
        (PoseRelation.translation_part, "trans"),
        (PoseRelation.rotation_angle_deg, "rot_deg"),
    ):
        for delta, unit, evo_unit in ((1, "frames", Unit.frames), (0.5, "m", Unit.meters)):
            m = evo_metrics.RPE(relation, delta, evo_unit, all_pairs=False)
            m.process_data((e_ref, e_est))
            ours = rpe(ref, est, delta, unit, component=component)  # type: ignore[arg-type]
            assert_stats_equal(ours, m, atol=1e-7)
    d = drift(ref, est, segment_m=1.0)
    assert d.n > 100 and 0.0 < d.trans_pct < 10.0 and 0.0 < d.rot_deg_per_m < 10.0


# ---------------------------------------------------------------------------------------------
# ATE
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), method=st.sampled_from(["se3", "sim3", "origin", "none"]))
def test_ate_matches_evo_random(seed: int, method: str) -> None:
    rng = np.random.default_rng(seed)
    ref, est = noisy_pair(rng)
    e_ref, e_est = evo_prepare(ref, est, method)
    for relation, component in (
        (PoseRelation.translation_part, "trans"),
        (PoseRelation.rotation_angle_deg, "rot_deg"),
    ):
        m = evo_metrics.APE(relation)
        m.process_data((e_ref, e_est))
        assert_stats_equal(ate(ref, est, align=method, component=component), m)  # type: ignore[arg-type]


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.2, 5.0), planar=st.booleans())
def test_ate_alignment_invariance(seed: int, scale: float, planar: bool) -> None:
    rng = np.random.default_rng(seed)
    ts = np.cumsum(rng.uniform(0.02, 0.04, size=40))
    if planar:
        xy = np.cumsum(rng.normal(scale=0.1, size=(40, 2)), axis=0)
        th = np.cumsum(rng.normal(scale=0.1, size=40))
        ref = Trajectory(ts, SE2.from_xytheta(xy[:, 0], xy[:, 1], th))
        T = SE2.from_xytheta(rng.normal(), rng.normal(), rng.uniform(-np.pi, np.pi))
    else:
        ref = Trajectory.from_matrices(ts, random_matrices(rng, 40))
        M = np.eye(4)
        M[:3, :3] = Rotation.random(random_state=seed % (1 << 31)).as_matrix()
        M[:3, 3] = rng.normal(scale=3.0, size=3)
        T = SE3.from_matrix(M)
    moved = ref.transform(T)
    assert ate(ref, moved).rmse < 1e-9
    assert ate(ref, moved, component="rot_deg").max < 1e-6
    assert ate(ref, moved, align="origin").rmse < 1e-8
    assert ate(ref, moved.scaled(scale), align="sim3").rmse < 1e-9
    if abs(scale - 1.0) > 0.05:
        assert ate(ref, moved.scaled(scale), align="se3").rmse > 1e-3
    assert rpe(ref, moved).rmse < 1e-9
    assert rpe(ref, moved, component="rot_deg").max < 1e-6


def test_ate_already_associated_and_errors() -> None:
    rng = np.random.default_rng(1)
    ref, est = noisy_pair(rng, jitter=False)
    a_ref, a_est = associate(ref, est)
    s1 = ate(ref, est)
    s2 = ate(a_ref, a_est, associate=False)
    np.testing.assert_array_equal(s1.errors, s2.errors)
    with pytest.raises(ValueError, match="equal lengths"):
        ate(ref, est, associate=False)
    with pytest.raises(TypeError, match="to_planar"):
        ate(ref, est.to_planar())
    with pytest.raises(ValueError, match="component"):
        ate(ref, est, component="full")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# RPE
# ---------------------------------------------------------------------------------------------


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    delta_frames=st.integers(1, 6),
    delta_m=st.sampled_from([0.1, 0.3, 0.5, 1.0]),
    all_pairs=st.booleans(),
    from_ref=st.booleans(),
)
def test_rpe_matches_evo_random(
    seed: int, delta_frames: int, delta_m: float, all_pairs: bool, from_ref: bool
) -> None:
    rng = np.random.default_rng(seed)
    ref, est = noisy_pair(rng, n=70)
    e_ref, e_est = evo_prepare(ref, est, "se3")
    for relation, component in (
        (PoseRelation.translation_part, "trans"),
        (PoseRelation.rotation_angle_deg, "rot_deg"),
    ):
        for delta, unit, evo_unit in (
            (delta_frames, "frames", Unit.frames),
            (delta_m, "m", Unit.meters),
        ):
            m = evo_metrics.RPE(
                relation, delta, evo_unit, all_pairs=all_pairs, pairs_from_reference=from_ref
            )
            try:
                m.process_data((e_ref, e_est))
            except Exception as exc:  # evo raises FilterException for empty pair lists
                assert "empty index list" in str(exc)
                with pytest.raises(ValueError, match="no pose pairs"):
                    rpe(ref, est, delta, unit, all_pairs=all_pairs)  # type: ignore[arg-type]
                continue
            ours = rpe(
                ref,
                est,
                delta,
                unit,  # type: ignore[arg-type]
                all_pairs=all_pairs,
                component=component,  # type: ignore[arg-type]
                pairs_from="ref" if from_ref else "est",
                align="se3",
            )
            assert_stats_equal(ours, m)


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    delta=st.sampled_from([0.05, 0.2, 0.5, 1.0, 2.0]),
    stationary=st.booleans(),
    tol=st.sampled_from([0.0, 0.1, 0.5]),
)
def test_relative_pairs_by_path_match_evo(
    seed: int, delta: float, stationary: bool, tol: float
) -> None:
    from evo.core import filters as evo_filters

    rng = np.random.default_rng(seed)
    n = 60
    M = random_matrices(rng, n)
    if stationary:  # repeated positions: equal cumulative distances (ties)
        M[10:20, :3, 3] = M[10, :3, 3]
        M[30:33] = M[30]
    traj = Trajectory.from_matrices(np.arange(n, dtype=float), M)
    poses = list(np.array(traj.matrices))
    for all_pairs in (False, True):
        ours = relative_pairs(traj, delta, "m", all_pairs=all_pairs, rel_delta_tol=tol)
        theirs = evo_filters.filter_pairs_by_path(poses, delta, delta * tol, all_pairs)
        assert ours.tolist() == [list(p) for p in theirs]
    for k in (1, 3):
        for all_pairs in (False, True):
            ours = relative_pairs(traj, k, "frames", all_pairs=all_pairs)
            assert ours.tolist() == [list(p) for p in evo_filters.filter_pairs_by_index(poses, k, all_pairs)]


def test_rpe_argument_errors() -> None:
    rng = np.random.default_rng(2)
    ref, est = noisy_pair(rng)
    with pytest.raises(ValueError, match="positive integer"):
        rpe(ref, est, 1.5, "frames")
    with pytest.raises(ValueError, match="positive"):
        rpe(ref, est, -1.0, "m")
    with pytest.raises(ValueError, match="unit"):
        rpe(ref, est, 1, "s")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no pose pairs"):
        rpe(ref, est, 1e6, "m")
    with pytest.raises(ValueError, match="pairs_from"):
        rpe(ref, est, pairs_from="both")  # type: ignore[arg-type]


def test_rpe_sim3_rescales() -> None:
    rng = np.random.default_rng(3)
    ts = np.arange(30.0)
    ref = Trajectory.from_matrices(ts, random_matrices(rng, 30))
    est = ref.scaled(2.0)
    assert rpe(ref, est).rmse > 1e-3
    assert rpe(ref, est, align="sim3").rmse < 1e-9


# ---------------------------------------------------------------------------------------------
# planar (SE2) trajectories
# ---------------------------------------------------------------------------------------------


def test_planar_metrics_equal_embedded_se3() -> None:
    rng = np.random.default_rng(4)
    n = 60
    ts = np.cumsum(rng.uniform(0.02, 0.04, size=n))
    xy = np.cumsum(rng.normal(scale=0.1, size=(n, 2)), axis=0)
    th = np.cumsum(rng.normal(scale=0.1, size=n))
    ref = Trajectory(ts, SE2.from_xytheta(xy[:, 0], xy[:, 1], th))
    exy = xy + np.cumsum(rng.normal(scale=0.01, size=(n, 2)), axis=0)
    eth = th + np.cumsum(rng.normal(scale=0.01, size=n))
    est = Trajectory(ts + 0.003, SE2.from_xytheta(exy[:, 0], exy[:, 1], eth + 0.3)).transform(
        SE2.from_xytheta(1.0, -2.0, 0.7)
    )
    for method in ("se3", "sim3", "origin", "none"):
        for component in ("trans", "rot_deg"):
            a2 = ate(ref, est, align=method, component=component)  # type: ignore[arg-type]
            a3 = ate(ref.to_se3(), est.to_se3(), align=method, component=component)  # type: ignore[arg-type]
            np.testing.assert_allclose(a2.errors, a3.errors, atol=1e-9)
    for component in ("trans", "rot_deg"):
        for delta, unit in ((1, "frames"), (0.3, "m")):
            r2 = rpe(ref, est, delta, unit, component=component)  # type: ignore[arg-type]
            r3 = rpe(ref.to_se3(), est.to_se3(), delta, unit, component=component)  # type: ignore[arg-type]
            np.testing.assert_allclose(r2.errors, r3.errors, atol=1e-9)
    d2 = drift(ref, est, 0.5)
    d3 = drift(ref.to_se3(), est.to_se3(), 0.5)
    assert d2.trans_pct == pytest.approx(d3.trans_pct, abs=1e-9)
    assert d2.rot_deg_per_m == pytest.approx(d3.rot_deg_per_m, abs=1e-9)


def test_planar_yaw_error() -> None:
    ts = np.arange(10.0)
    x = np.linspace(0.0, 9.0, 10)
    ref = Trajectory(ts, SE2.from_xytheta(x, 0 * x, 0 * x))
    est = Trajectory(ts, SE2.from_xytheta(x, 0 * x, np.full(10, np.deg2rad(170.0))))
    a = ate(ref, est, align="none", component="rot_deg")
    np.testing.assert_allclose(a.errors, 170.0, atol=1e-9)
    est = Trajectory(ts, SE2.from_xytheta(x, 0 * x, np.deg2rad(200.0) * (ts % 2)))
    a = ate(ref, est, align="none", component="rot_deg")
    np.testing.assert_allclose(a.errors, 160.0 * (ts % 2), atol=1e-9)  # wrapped to [0, 180]


# ---------------------------------------------------------------------------------------------
# drift
# ---------------------------------------------------------------------------------------------


def _straight(n: int = 101, length: float = 10.0) -> Trajectory:
    ts = np.arange(n, dtype=float)
    x = np.linspace(0.0, length, n)
    return Trajectory(ts, SE2.from_xytheta(x, 0 * x, 0 * x))


def test_drift_scale_error_is_percent() -> None:
    ref = _straight()
    est = ref.scaled(1.02)
    d = drift(ref, est, segment_m=1.0)
    assert isinstance(d, Drift)
    assert d.trans_pct == pytest.approx(2.0, abs=1e-9)
    assert d.rot_deg_per_m == pytest.approx(0.0, abs=1e-9)
    assert d.segment_m == 1.0 and d.n == d.trans.n == d.rot.n
    np.testing.assert_allclose(d.trans.errors, 2.0, atol=1e-9)
    d3 = drift(ref.to_se3(), est.to_se3(), segment_m=2.0, step=5)
    assert d3.trans_pct == pytest.approx(2.0, abs=1e-9)
    assert d3.n == len(range(0, 101, 5)) - 4  # starts with 2 m of path left


def test_drift_heading_rate_is_deg_per_m() -> None:
    ref = _straight()
    x = ref.positions[:, 0]
    k = np.deg2rad(0.5)  # 0.5 degrees of heading error per metre
    est = Trajectory(ref.timestamps, SE2.from_xytheta(x, 0 * x, k * x))
    d = drift(ref, est, segment_m=1.0)
    assert d.rot_deg_per_m == pytest.approx(0.5, abs=1e-9)
    assert drift(ref, ref).trans_pct == pytest.approx(0.0, abs=1e-12)


def test_drift_errors() -> None:
    ref = _straight(11, 1.0)
    with pytest.raises(ValueError, match="shorter than one segment"):
        drift(ref, ref, segment_m=5.0)
    with pytest.raises(ValueError, match="segment_m"):
        drift(ref, ref, segment_m=0.0)
    with pytest.raises(ValueError, match="step"):
        drift(ref, ref, step=0)
