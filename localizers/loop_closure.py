"""Appearance-based loop candidates (ORB) and their geometric check (3D-3D RANSAC), for the pose graph.

A keyframe is described by OpenCV ORB features whose pixels have a valid depth, each lifted to a
3D point in its camera frame. :meth:`OrbPlaces.candidates` matches a new keyframe's descriptors
against every older keyframe (Hamming distance, Lowe's ratio test, mutual best) and returns the
keyframes with the most matches; :func:`ransac_rigid` then fits ``T_old_new`` to the matched 3D
points (minimal samples of 3, Kabsch on the inliers) and reports the inlier count. The pose graph
refines an accepted hypothesis with point-to-plane ICP on the depth clouds before it becomes a
factor (see :mod:`localizers.pose_graph`).

OpenCV (``cv2``) is imported lazily, when an :class:`OrbPlaces` is made or descriptors are matched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from logogeo.lie.matrix import transform_points

__all__ = ["OrbPlaces", "Place", "kabsch", "ransac_rigid", "match_descriptors"]


@dataclass
class Place:
    """One keyframe's ORB features with depth: descriptors (N, 32) uint8 and points (N, 3) metres."""

    descriptors: np.ndarray
    points: np.ndarray


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid 4x4 ``T`` minimising ``sum |T @ src_i - dst_i|^2`` (no scale)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def ransac_rigid(src: np.ndarray, dst: np.ndarray, threshold: float, iterations: int = 200,
                 seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Fit ``T`` with ``T @ src ~ dst`` robustly: returns ``(T, inlier mask)``.

    Minimal samples of three correspondences (degenerate ones skipped); the best by inlier count
    (``|T @ src - dst| < threshold`` metres) is refitted on its inliers. With fewer than three
    correspondences, the identity and no inliers.
    """
    n = len(src)
    if n < 3:
        return np.eye(4), np.zeros(n, dtype=bool)
    rng = np.random.default_rng(seed)
    best = np.zeros(n, dtype=bool)
    for _ in range(iterations):
        idx = rng.choice(n, 3, replace=False)
        a, b, c = src[idx]
        if np.linalg.norm(np.cross(b - a, c - a)) < 1e-4:  # nearly collinear
            continue
        T = kabsch(src[idx], dst[idx])
        inl = np.linalg.norm(transform_points(T, src) - dst, axis=1) < threshold
        if inl.sum() > best.sum():
            best = inl
    if best.sum() < 3:
        return np.eye(4), best
    T = kabsch(src[best], dst[best])
    inl = np.linalg.norm(transform_points(T, src) - dst, axis=1) < threshold
    if inl.sum() >= 3:
        T = kabsch(src[inl], dst[inl])
    return T, inl


def match_descriptors(d_new: np.ndarray, d_old: np.ndarray, ratio: float = 0.8) -> np.ndarray:
    """Mutual-best Hamming matches passing Lowe's ratio test: (M, 2) index pairs (new, old)."""
    import cv2

    if len(d_new) < 2 or len(d_old) < 2:
        return np.zeros((0, 2), dtype=int)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(d_new, d_old, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(d_old, d_new)}  # old -> best new
    out = [(m.queryIdx, m.trainIdx) for m, *rest in (p for p in fwd if p)
           if (not rest or m.distance < ratio * rest[0].distance) and back.get(m.trainIdx) == m.queryIdx]
    return np.asarray(out, dtype=int).reshape(-1, 2)


class OrbPlaces:
    """ORB descriptors of every keyframe, for appearance loop candidates.

    Args:
        camera: the pinhole camera of the images (lifts keypoints with the depth at their pixel).
        features: ORB features per keyframe (``cv2.ORB_create(nfeatures=...)``).
        ratio: Lowe's ratio of the descriptor matching.
    """

    def __init__(self, camera: Any, features: int = 500, ratio: float = 0.8,
                 depth_min: float = 0.1, depth_max: float = 4.0) -> None:
        import cv2

        self._cv2 = cv2
        self.camera, self.ratio = camera, ratio
        self.depth_min, self.depth_max = depth_min, depth_max
        self._orb = cv2.ORB_create(nfeatures=int(features))
        self.places: list[Place | None] = []

    def add(self, rgb: np.ndarray | None, depth: np.ndarray | None) -> Place | None:
        """Describe and store the next keyframe (None when it has no colour or depth)."""
        place = None
        if rgb is not None and depth is not None:
            gray = self._cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), self._cv2.COLOR_RGB2GRAY)
            kps, desc = self._orb.detectAndCompute(gray, None)
            if desc is not None and len(kps):
                uv = np.array([k.pt for k in kps], dtype=np.float64)
                u = np.clip(np.round(uv[:, 0]).astype(int), 0, depth.shape[1] - 1)
                v = np.clip(np.round(uv[:, 1]).astype(int), 0, depth.shape[0] - 1)
                z = depth[v, u].astype(np.float64)
                ok = (z > self.depth_min) & (z < self.depth_max)
                K = self.camera.K
                pts = np.stack([(uv[:, 0] - K[0, 2]) / K[0, 0] * z, (uv[:, 1] - K[1, 2]) / K[1, 1] * z, z], axis=1)
                place = Place(desc[ok], pts[ok])
        self.places.append(place)
        return place

    def candidates(self, k: int, older_than: int, min_matches: int, top: int) -> list[tuple[int, np.ndarray]]:
        """Keyframes ``j <= k - older_than`` with at least ``min_matches`` matches to keyframe ``k``,
        most matches first (at most ``top``): ``[(j, matches (M, 2) as (k index, j index))]``."""
        pk = self.places[k]
        if pk is None or len(pk.descriptors) < min_matches:
            return []
        found = []
        for j in range(k - older_than + 1):
            pj = self.places[j]
            if pj is None or len(pj.descriptors) < min_matches:
                continue
            m = match_descriptors(pk.descriptors, pj.descriptors, self.ratio)
            if len(m) >= min_matches:
                found.append((len(m), j, m))
        found.sort(key=lambda t: -t[0])
        return [(j, m) for _, j, m in found[:top]]

    def relative_pose(self, k: int, j: int, matches: np.ndarray, threshold: float,
                      iterations: int = 200) -> tuple[np.ndarray, int]:
        """``(T_j_k, inliers)`` from the matched 3D points of keyframes ``k`` and ``j`` (RANSAC)."""
        pk, pj = self.places[k], self.places[j]
        if pk is None or pj is None or len(matches) < 3:
            return np.eye(4), 0
        T, inl = ransac_rigid(pk.points[matches[:, 0]], pj.points[matches[:, 1]], threshold, iterations)
        return T, int(inl.sum())
