"""No privileged information: frames reaching a method carry no ground truth.

Every registered localizer (the oracle and the drift injector aside, which are told the truth through
``set_truth``) and every registered planner runs on GT-free frames; the closed loop and the drift study
never hand a non-privileged method a frame with ``T_world_cam`` set; dead reckoning integrates the frame's
wheel odometry only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")

import localizers  # noqa: E402
import planners  # noqa: E402
from eval.closed_loop import EpisodeRunner, NavSettings  # noqa: E402
from eval.episodes import EpisodeSpec, NavJob  # noqa: E402
from localizers.base import feed, is_privileged  # noqa: E402
from logogeo.io import RGBDFrame  # noqa: E402

PRIVILEGED = {"oracle", "drifted"}
_CLEAN = {"sensor": "clean"} if "sensor" in NavSettings.__dataclass_fields__ else {}  # the sensor helper's field
SMALL = NavSettings(width=32, height=24, max_seconds=0.5, mount="given", **_CLEAN)
SPEC = EpisodeSpec("commercial", 1, 0, 0)


@pytest.fixture(scope="module")
def gt_free_frames() -> tuple[Any, Any, list[RGBDFrame], list[Any]]:
    """Eight GT-free frames of a short drive in a generated scene (the world's wheel odometry on them),
    and the true camera poses beside them."""
    import dataclasses

    from eval.episodes import make_episode

    runner = EpisodeRunner([], dataclasses.replace(SMALL, width=64, height=48))
    scene, w = runner.world_for(SPEC)
    scene, ep, mount = make_episode(SPEC, scene, w)
    w.set_mount(mount)
    w.reset(ep.start)
    cam = w.camera
    frames, truth = [], []
    try:
        for k in range(8):
            rgb, depth = w.render()
            frames.append(RGBDFrame(0.1 * k, rgb, depth, cam, index=k, odometry=w.odometry))
            truth.append(w.T_world_cam)
            w.step(0.3, 0.2)
    finally:
        runner.close()
    return cam, mount, frames, truth


def test_frames_carry_odometry_and_strip_their_truth(gt_free_frames) -> None:  # type: ignore[no-untyped-def]
    cam, _, frames, truth = gt_free_frames
    f = RGBDFrame(0.0, frames[0].rgb, frames[0].depth, cam, T_world_cam=truth[0], odometry=(1.0, 2.0, 0.5))
    g = f.without_truth()
    assert g.T_world_cam is None and f.T_world_cam is not None
    assert g.rgb is f.rgb and np.array_equal(g.odometry, [1.0, 2.0, 0.5]) and not g.odometry.flags.writeable
    assert g.without_truth() is g
    with pytest.raises(ValueError, match="odometry"):
        RGBDFrame(0.0, f.rgb, f.depth, cam, odometry=(1.0, np.nan, 0.0))
    assert all(fr.T_world_cam is None and fr.odometry is not None for fr in frames)


@pytest.mark.parametrize("name", sorted(set(localizers.available()) - PRIVILEGED))
def test_every_localizer_runs_on_gt_free_frames(name: str, gt_free_frames) -> None:  # type: ignore[no-untyped-def]
    cam, mount, frames, _ = gt_free_frames
    loc = localizers.create(name)
    assert not is_privileged(loc)
    loc.reset(cam, mount)
    for fr in frames[:4]:
        est = feed(loc, fr)
        assert np.isfinite(np.asarray(est.T_world_cam.as_matrix())).all()
    if name == "dead-reckoning":  # the wheel odometry alone: no LOST frame
        assert est.ok and est.mount is mount and not est.mount_estimated


def test_dead_reckoning_follows_the_odometry_and_is_lost_without_it(gt_free_frames) -> None:  # type: ignore[no-untyped-def]
    cam, mount, frames, truth = gt_free_frames
    loc = localizers.create("dead-reckoning")
    loc.reset(cam, mount)
    ests = [feed(loc, fr) for fr in frames]
    # the clean-spec world's odometry is close to the true motion after 0.7 m
    true_rel = mount.base_from_camera(truth[0]).inverse() @ mount.base_from_camera(truth[-1])
    est_xy = np.asarray(ests[-1].planar.xytheta)[:2]
    assert np.hypot(*(est_xy - np.asarray(true_rel.to_planar().xytheta)[:2])) < 0.05
    loc.reset(cam, mount)
    assert not feed(loc, RGBDFrame(0.0, frames[0].rgb, frames[0].depth, cam)).ok  # no wheels: LOST


def test_privileged_localizers_get_the_truth_only_through_set_truth(gt_free_frames) -> None:  # type: ignore[no-untyped-def]
    cam, mount, frames, truth = gt_free_frames
    for label in ("oracle", "drifted"):
        loc = localizers.create(label)
        assert is_privileged(loc)
        loc.reset(cam, mount)
        ests = [feed(loc, fr, truth=t) for fr, t in zip(frames, truth)]
        assert all(e.ok for e in ests)
        lost = feed(loc, frames[0])  # a GT-free frame and no truth: LOST, never a stale truth
        assert not lost.ok


def _spy(monkeypatch: pytest.MonkeyPatch, cls: type, method: str, seen: list) -> None:
    orig = getattr(cls, method)

    def spy(self, frame, *a, **k):  # type: ignore[no-untyped-def]
        seen.append(frame.T_world_cam)
        return orig(self, frame, *a, **k)

    monkeypatch.setattr(cls, method, spy)


def test_the_loop_never_hands_a_method_ground_truth(monkeypatch: pytest.MonkeyPatch) -> None:
    from localizers.base import TrackingLocalizer
    from localizers.oracle import OracleLocalizer
    from planners.base import BasePlanner

    loc_seen: list = []
    plan_seen: list = []
    truths: list = []
    _spy(monkeypatch, TrackingLocalizer, "update", loc_seen)
    _spy(monkeypatch, BasePlanner, "plan", plan_seen)
    orig = OracleLocalizer.set_truth
    monkeypatch.setattr(OracleLocalizer, "set_truth", lambda self, T: (truths.append(T), orig(self, T))[1])
    runner = EpisodeRunner([], SMALL)
    try:
        for loc in ("dead-reckoning", "oracle"):
            row = runner.run(NavJob("astar", loc, SPEC))
            assert row["mount"] == "given"
    finally:
        runner.close()
    assert loc_seen and plan_seen and all(t is None for t in loc_seen + plan_seen)
    assert truths and all(t is not None for t in truths)  # the oracle was told, beside the frame


@pytest.mark.parametrize("name", planners.available())
def test_every_planner_runs_on_gt_free_frames(name: str) -> None:
    runner = EpisodeRunner([], SMALL)
    try:
        row = runner.run(NavJob(name, "dead-reckoning" if planners.uses_localizer(name) else "none", SPEC))
    finally:
        runner.close()
    assert row["status"] == "ok" and row["steps"] >= 1
    assert row["mount"] in ("given", "estimated")


def test_estimated_mount_reaches_the_rows() -> None:
    import dataclasses

    runner = EpisodeRunner([], dataclasses.replace(SMALL, mount="estimated"))
    try:
        row = runner.run(NavJob("astar", "dead-reckoning", SPEC))
    finally:
        runner.close()
    assert row["mount"] in ("estimated", "none")


def test_drift_job_hands_gt_free_frames_and_reads_the_sidecar_odometry(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from eval.drift_job import DriftJob, run_job
    from localizers.dead_reckoning import DeadReckoningLocalizer
    from logogeo.sim import generate

    folder = tmp_path / "seq"
    seq_dir = generate(folder, family="commercial", scenes=1, episodes=1, seed=3, width=32, height=24,
                       max_frames=20)[0]
    seen: list = []
    odo: list = []
    orig = DeadReckoningLocalizer.update

    def spy(self, frame):  # type: ignore[no-untyped-def]
        seen.append(frame.T_world_cam)
        odo.append(frame.odometry)
        return orig(self, frame)

    monkeypatch.setattr(DeadReckoningLocalizer, "update", spy)
    row = run_job(DriftJob(str(seq_dir), "s", "dead-reckoning"), tmp_path / "out")
    assert row["status"] == "ok" and row["mount"] == "given" and row["lost_frames"] == 0
    assert seen and all(t is None for t in seen) and all(o is not None for o in odo)
    est = run_job(DriftJob(str(seq_dir), "s", "oracle", mount_mode="estimated"), tmp_path / "out")
    assert est["mount_mode"] == "estimated" and est["mount"] in ("estimated", "none")
    assert est["ate_rmse_m"] < 1e-6  # the oracle is still told the truth
