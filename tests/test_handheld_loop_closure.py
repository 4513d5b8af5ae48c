"""Appearance loop candidates and their geometric check (localizers/loop_closure.py), on synthetic data,
and the pose graph's keyframe-edge / appearance options wired end to end on a synthetic clip."""

from __future__ import annotations

import numpy as np
import pytest

from localizers.loop_closure import OrbPlaces, kabsch, match_descriptors, ransac_rigid
from logogeo.camera import PinholeCamera
from logogeo.lie import SE3

pytest.importorskip("cv2")


def _rigid(seed: int) -> np.ndarray:
    return SE3.exp(np.random.default_rng(seed).normal(scale=[0.2, 0.2, 0.2, 0.3, 0.3, 0.3])).as_matrix()


def test_kabsch_recovers_an_exact_motion() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    T = _rigid(1)
    np.testing.assert_allclose(kabsch(src, src @ T[:3, :3].T + T[:3, 3]), T, atol=1e-9)


def test_ransac_rejects_outliers_and_reports_inliers() -> None:
    rng = np.random.default_rng(2)
    src = rng.uniform(-1, 1, size=(100, 3)) + [0, 0, 2]
    T = _rigid(3)
    dst = src @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=0.003, size=src.shape)
    bad = rng.choice(100, 40, replace=False)
    dst[bad] = rng.uniform(-1, 1, size=(40, 3))  # 40 % wrong matches
    est, inl = ransac_rigid(src, dst, threshold=0.02)
    assert not inl[bad].any() and inl.sum() >= 55
    np.testing.assert_allclose(est[:3, 3], T[:3, 3], atol=0.005)
    assert np.linalg.norm(est[:3, :3] - T[:3, :3]) < 0.01


def test_ransac_with_too_few_matches_gives_no_inliers() -> None:
    T, inl = ransac_rigid(np.zeros((2, 3)), np.zeros((2, 3)), 0.01)
    assert inl.sum() == 0 and np.allclose(T, np.eye(4))


def _textured_scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, PinholeCamera]:
    """A random-blob image on a fronto-parallel plane 2 m away (ORB finds corners on it)."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.full((240, 320, 3), 128, np.uint8)
    for _ in range(150):
        c = tuple(int(x) for x in rng.integers(0, 255, 3))
        p = (int(rng.integers(0, 320)), int(rng.integers(0, 240)))
        cv2.rectangle(img, p, (p[0] + int(rng.integers(4, 20)), p[1] + int(rng.integers(4, 20))), c, -1)
    depth = np.full((240, 320), 2.0, np.float32)
    return img, depth, PinholeCamera(fx=290.0, fy=290.0, cx=160.0, cy=120.0, width=320, height=240)


def test_orb_places_finds_the_revisited_place_and_its_pose() -> None:
    img, depth, cam = _textured_scene()
    other, _, _ = _textured_scene(seed=7)
    places = OrbPlaces(cam, features=500)
    shift = 12  # the camera moved right by shift pixels at 2 m: T_old_new translation +x
    places.add(img, depth)                              # keyframe 0: the place
    places.add(other, depth)                            # keyframe 1: somewhere else
    places.add(np.roll(img, -shift, axis=1), depth)     # keyframe 2: the place again, shifted
    cands = places.candidates(2, older_than=1, min_matches=30, top=2)
    assert cands and cands[0][0] == 0, [(j, len(m)) for j, m in cands]
    T, n_in = places.relative_pose(2, 0, cands[0][1], threshold=0.03)
    assert n_in >= 30
    np.testing.assert_allclose(T[:3, 3], [shift * 2.0 / cam.fx, 0, 0], atol=0.01)
    assert places.candidates(1, older_than=1, min_matches=30, top=2) == []  # no match to keyframe 0


def test_match_descriptors_is_mutual_and_empty_safe() -> None:
    rng = np.random.default_rng(4)
    d = rng.integers(0, 256, size=(50, 32), dtype=np.uint8)
    m = match_descriptors(d, d[::-1].copy())
    assert len(m) == 50 and (m[:, 1] == 49 - m[:, 0]).all()
    assert match_descriptors(d[:1], d).shape == (0, 2)


def test_pose_graph_keyframe_edges_and_appearance_run_on_a_synthetic_clip() -> None:
    """The options are wired: extra keyframe edges are added, and the run stays on track."""
    pytest.importorskip("gtsam")
    pytest.importorskip("open3d")
    import cv2

    import localizers
    from logogeo.io.frame import RGBDFrame

    img, depth, cam = _textured_scene()
    loc = localizers.create("pose-graph", keyframe_edges=2, loop_appearance=True, keyframe_translation=0.01,
                            estimate_mount=False, front_end_config={"keyframe_translation": 0, "keyframe_rotation": 0})
    loc.reset(cam, None)
    est = None
    for i in range(8):  # the camera slides right 5 mm per frame over the textured wall
        px = 0.005 * i * cam.fx / 2.0
        M = np.float32([[1, 0, -px], [0, 1, 0]])
        im = cv2.warpAffine(img, M, (320, 240), borderMode=cv2.BORDER_REFLECT)
        est = loc.update(RGBDFrame(timestamp=i / 30, rgb=im, depth=depth, camera=cam))
    assert est is not None and est.info["keyframes"] >= 4
    assert est.info["keyframe_edges"] >= 1
    assert abs(est.T_world_cam.as_matrix()[0, 3] - 0.035) < 0.01
