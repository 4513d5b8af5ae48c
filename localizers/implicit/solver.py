"""The implicit localizer's geometric pose head: learned correspondence weights, a closed-form solve.

Per frame pair (previous ``k-1``, current ``k``), at the model's input size (80x60), top to bottom:

1. :func:`correspondences`: dense optical flow (OpenCV's DIS) between the grey images (and, with ``backward``,
   back); a grid of the previous frame's pixels (every ``stride``-th) with a valid depth, a flow end inside the
   image (and a forward-backward error under ``fb_max`` pixels) is lifted with its depth through the pinhole camera and
   the mount into the previous chassis frame (``points0``), the flow end with the current depth into the
   current chassis frame (``points1``, where that depth is valid), and the flow end is kept as a ray of the
   current camera (``target``, normalised image coordinates). Each correspondence gets cheap features
   (:data:`STATIC_FEATURES`).
2. :func:`solve`: a weight in (0, 1) per correspondence from a tiny MLP (:class:`NumpyWeights` at inference,
   its torch twin in :mod:`localizers.implicit.solver_train`), then

   - the closed-form weighted planar Procrustes (:func:`planar_procrustes`, 2-D Kabsch) on the chassis
     x, y of ``points0`` against ``points1``: the increment ``T_{k-1}_k`` (x, y, yaw), the start;
   - ``iterations`` Gauss-Newton steps (:func:`gauss_newton_step`) on the weighted reprojection error of
     ``points0`` against ``target``, the weights recomputed before each step from the features and the
     current residuals (a learned M-estimator). Besides (x, y, yaw) each step estimates a small relative
     camera pitch and roll (a shaken mount: the chassis stays planar, the camera does not), which is
     dropped from the result.

Every function of step 2 is written once for numpy arrays and torch tensors over leading batch axes, so
training differentiates through the solve and inference runs it in numpy. Conventions: the increment
``x = T_{k-1}_k`` is the current chassis pose in the previous chassis frame, so
``points0 ≈ x ⊕ points1`` on the ground plane; the chassis frame is x forward, y left, z up; camera frames
are OpenCV's. The weights ship as ``solver.safetensors`` (:func:`load_solver`); its metadata holds the
:class:`SolverSettings` it was trained with.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from logogeo._array import namespace
from logogeo.lie.matrix import (
    act_points,
    axis_rotation,
    planar_matrix,
    transform_points,
    xytheta_act,
    xytheta_act_inverse,
    xytheta_inverse,
)

__all__ = ["SolverSettings", "Correspondences", "STATIC_FEATURES", "DYNAMIC_FEATURES", "FORMAT", "correspondences",
           "planar_procrustes", "gauss_newton_step", "dynamic_features", "solve", "NumpyWeights", "load_solver",
           "PRESETS"]

FORMAT = "logogeo-implicit-solver/1"

PRESETS = ("ultrafast", "fast", "medium")
"""OpenCV's DIS presets by name."""

STATIC_FEATURES = ("depth0", "inv_depth0", "fb_error", "photometric", "gradient", "row", "column", "height0",
                   "height_change", "has_depth1", "flow", "depth_range")
"""Per correspondence, from the images alone: the previous depth (m) and its inverse, the forward-backward
flow error (px), the grey-level difference at the two ends (/255), the image gradient at the start (/255),
the row and column (in [0, 1] and [-0.5, 0.5]), the chassis height of the lifted start point (m), the change
of that height at the flow end (0 without a current depth: planar motion keeps it), whether the flow end has
a current depth, the flow length (px) and the depth range of the 3x3 neighbourhood of the start (m)."""

DYNAMIC_FEATURES = ("log_reprojection", "relative_reprojection", "log_planar")
"""Per correspondence and solver step, from the current estimate: the log of the reprojection error (px), that
error over its weighted mean, and the log of the planar (Procrustes) residual (mm; 0 without a current depth)."""


@dataclass(frozen=True)
class SolverSettings:
    """How correspondences are made and solved (stored in the weights file; training and inference share it).

    Attributes:
        stride: grid step of the previous frame's pixels, pixels. 2.
        preset: DIS preset, one of :data:`PRESETS`. "fast".
        finest_scale: the DIS pyramid level the flow is computed down to (0: full resolution; each level halves
            it); -1 = the preset's own. OpenCV lowers "fast"'s level 2 to 0 for images as small as 80x60, but
            only after the first pair, which it solves at level 2 (0.18 px apart at most on a val pair); 1 on
            the shipped weights: val drift 6.08 %/m against 2.39. -1.
        fb_max: forward-backward flow error beyond which a correspondence is dropped, pixels. 1.0.
        backward: compute the backward flow for that check (and the ``fb_error`` feature, 0 without it). True.
        iterations: Gauss-Newton steps after the Procrustes start. 4.
        shake: also estimate a relative camera pitch and roll in each step. True.
        shake_prior: weight of the zero prior on that pitch and roll, relative to the total weight. 0.01.
        min_points: fewer correspondences (or total weight) than this is a failed solve. 30.
        hidden: width of the weight MLP's two hidden layers. 32.
    """

    stride: int = 2
    preset: str = "fast"
    finest_scale: int = -1
    fb_max: float = 1.0
    backward: bool = True
    iterations: int = 4
    shake: bool = True
    shake_prior: float = 0.01
    min_points: int = 30
    hidden: int = 32

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.stride < 1 or self.iterations < 0 or self.min_points < 3 or self.hidden < 1 or self.finest_scale < -1:
            raise ValueError(f"need stride >= 1, iterations >= 0, min_points >= 3, hidden >= 1 and finest_scale >= -1, "
                             f"got {self}")
        if not (self.fb_max > 0 and self.shake_prior >= 0):
            raise ValueError(f"need fb_max > 0 and shake_prior >= 0, got {self}")

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str | dict[str, Any]) -> SolverSettings:
        d = json.loads(text) if isinstance(text, str) else dict(text)
        return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})


@dataclass(frozen=True)
class Correspondences:
    """Correspondences of one frame pair (``N`` of them; arrays, float64 unless said).

    Attributes:
        points0: ``(N, 3)`` start points in the previous chassis frame.
        points1: ``(N, 3)`` flow ends in the current chassis frame (zeros where ``has1`` is False).
        has1: ``(N,)`` bool, the flow end has a valid current depth.
        target: ``(N, 2)`` the flow ends as normalised image coordinates ``((u - cx) / fx, (v - cy) / fy)``.
        static: ``(N, F)`` float32 features (:data:`STATIC_FEATURES`).
        pixels: ``(N, 2)`` the start pixels (u, v).
    """

    points0: np.ndarray
    points1: np.ndarray
    has1: np.ndarray
    target: np.ndarray
    static: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return int(self.points0.shape[0])


# ------------------------------------------------------------------------ correspondences (numpy, cv2)
def load_cv2() -> Any:
    """OpenCV, or an ImportError naming the extra that installs it."""
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the implicit localizer's solver head needs OpenCV: pip install 'logogeo[opencv]'") from exc
    return cv2


def flow_engine(preset: str, finest_scale: int = -1) -> Any:
    """A DIS optical-flow object for ``preset`` (one of :data:`PRESETS`), computing the flow down to pyramid level
    ``finest_scale`` (-1: the preset's own)."""
    cv2 = load_cv2()
    code = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}[preset]
    engine = cv2.DISOpticalFlow_create(code)
    if finest_scale >= 0:
        engine.setFinestScale(int(finest_scale))
    return engine


def grey(rgb: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 grey image of an ``(H, W, 3)`` uint8 RGB image."""
    cv2 = load_cv2()
    return cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY)


def _sample(cv2: Any, img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image (or of each channel) at pixels ``(u, v)`` (border replicated)."""
    return cv2.remap(img, u.astype(np.float32)[None], v.astype(np.float32)[None], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)[0]


Inputs = tuple[np.ndarray, np.ndarray, np.ndarray]
"""One frame's solver inputs: grey image, depth and gradient magnitude (:func:`frame_inputs`)."""


def correspondences(frame0: Inputs, frame1: Inputs, camera: Any, T_base_cam: np.ndarray, settings: SolverSettings,
                    engine: Any = None) -> Correspondences:
    """The correspondences from the previous frame ``frame0`` to the current ``frame1``.

    Args:
        frame0, frame1: ``(grey (H, W) uint8, depth (H, W) float32 metres with 0 = invalid, gradient (H, W)
            float32)`` of each frame, for ``camera`` (:func:`frame_inputs` makes them).
        camera: the :class:`~logogeo.camera.PinholeCamera` of the images.
        T_base_cam: the mount, 4x4.
        settings: grid, flow preset and forward-backward limit.
        engine: a :func:`flow_engine` to reuse (made from ``settings`` when None).
    """
    cv2 = load_cv2()
    (g0, d0, grad0), (g1, d1, _) = frame0, frame1
    H, W = d0.shape
    engine = engine or flow_engine(settings.preset, settings.finest_scale)
    fwd = engine.calc(g0, g1, None)
    bwd = engine.calc(g1, g0, None) if settings.backward else None
    s = settings.stride
    vi, ui = (a.ravel() for a in np.mgrid[s // 2:H:s, s // 2:W:s])
    u, v = ui.astype(np.float64), vi.astype(np.float64)
    z0 = d0[vi, ui].astype(np.float64)
    f = fwd[vi, ui].astype(np.float64)
    u1, v1 = u + f[:, 0], v + f[:, 1]
    inside = (u1 >= 0) & (u1 <= W - 1) & (v1 >= 0) & (v1 <= H - 1)
    if bwd is not None:
        back = _sample(cv2, bwd, u1, v1).astype(np.float64)
        fb = np.hypot(f[:, 0] + back[:, 0], f[:, 1] + back[:, 1])
    else:
        fb = np.zeros_like(u)
    keep = (z0 > 0) & inside & (fb < settings.fb_max) & np.isfinite(f).all(axis=1)
    vi, ui, u, v, z0, u1, v1, fb, f = (a[keep] for a in (vi, ui, u, v, z0, u1, v1, fb, f))
    z1 = d1[np.rint(v1).astype(np.intp), np.rint(u1).astype(np.intp)].astype(np.float64)
    has1 = z1 > 0
    rays0 = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1)
    rays1 = np.stack([(u1 - camera.cx) / camera.fx, (v1 - camera.cy) / camera.fy, np.ones_like(u)], axis=-1)
    points0 = transform_points(T_base_cam, rays0 * z0[:, None])
    points1 = np.where(has1[:, None], transform_points(T_base_cam, rays1 * z1[:, None]), 0.0)
    photo = np.abs(_sample(cv2, g1.astype(np.float32), u1, v1) - g0[vi, ui]) / 255.0
    kernel = np.ones((3, 3), np.uint8)
    depth_range = (cv2.dilate(d0, kernel) - cv2.erode(d0, kernel))[vi, ui]
    static = np.stack([
        z0, 1.0 / z0, np.minimum(fb, 3.0), photo, grad0[vi, ui] / 255.0, v / max(H - 1, 1), u / max(W - 1, 1) - 0.5,
        points0[:, 2], np.where(has1, np.clip(points1[:, 2] - points0[:, 2], -0.5, 0.5), 0.0), has1,
        np.hypot(f[:, 0], f[:, 1]), np.minimum(depth_range, 1.0)], axis=-1).astype(np.float32)
    return Correspondences(points0, points1, has1, rays1[:, :2], static, np.stack([u, v], axis=-1))


def frame_inputs(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(grey uint8, depth float32 (0 = invalid), gradient magnitude float32)`` of one resampled frame."""
    cv2 = load_cv2()
    g = grey(rgb)
    gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    d = np.asarray(depth, dtype=np.float32)
    d = np.where(np.isfinite(d) & (d > 0), d, np.float32(0.0)).astype(np.float32)
    return g, d, np.sqrt(gx * gx + gy * gy) / 8.0


# ------------------------------------------------------------------------ the solve (numpy or torch)
def _sum(xp: Any, a: Any, axis: int, keepdims: bool = False) -> Any:
    return xp.sum(a, axis=axis, keepdims=keepdims)


def planar_procrustes(p: Any, q: Any, w: Any, eps: float = 1e-12) -> Any:
    """The planar pose ``x`` ``(..., 3)`` (x, y, yaw) minimising ``sum_i w_i |q_i - x ⊕ p_i|^2``.

    ``p``, ``q``: ``(..., N, 2)`` ground-plane points (their own frame, the parent frame); ``w``: ``(..., N)``
    weights >= 0. Closed form (the 2-D Kabsch / weighted Procrustes): the yaw is the angle of
    ``sum_i w_i (a_i . b_i, a_i x b_i)`` over the centred points, the translation maps the weighted centroid
    of ``p`` onto that of ``q``. Differentiable (torch) where the weighted cross-covariance is not zero.
    """
    xp = namespace(p, q, w)
    total = _sum(xp, w, -1, keepdims=True) + eps
    pc = _sum(xp, w[..., None] * p, -2) / total
    qc = _sum(xp, w[..., None] * q, -2) / total
    a, b = p - pc[..., None, :], q - qc[..., None, :]
    cos_part = _sum(xp, w * (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]), -1)
    sin_part = _sum(xp, w * (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]), -1)
    yaw = xp.atan2(sin_part, cos_part)
    zero = xp.zeros_like(yaw)
    rotated = xytheta_act(xp.stack([zero, zero, yaw], axis=-1), pc)  # R(yaw) pc
    t = qc - rotated
    return xp.stack([t[..., 0], t[..., 1], yaw], axis=-1)


def _rotation4(xp: Any, R: Any) -> Any:
    """``(..., 4, 4)`` rigid transforms with rotation blocks ``R`` ``(..., 3, 3)`` and no translation."""
    top = xp.concat([R, xp.zeros_like(R[..., :1])], axis=-1)
    bottom = xp.concat([xp.zeros_like(R[..., :1, :]), xp.ones_like(R[..., :1, :1])], axis=-1)
    return xp.concat([top, bottom], axis=-2)


def reprojection(x: Any, points0: Any, target: Any, T_cam_base: Any) -> tuple[Any, Any]:
    """Residuals ``(..., N, 2)`` (normalised image coordinates) of ``points0`` (previous chassis frame)
    reprojected into the current camera under the state ``x`` ``(..., 5)`` (x, y, yaw of ``T_{k-1}_k``, camera
    pitch, camera roll) against ``target``, and their Jacobian ``(..., N, 2, 5)``.

    The current camera sees a previous chassis point at ``S T_cam_base inverse(x) p`` with the shake
    rotation ``S = Rx(pitch) Rz(roll)``."""
    xp = namespace(x, points0)
    S = axis_rotation(x[..., 3], "x") @ axis_rotation(x[..., 4], "z")
    T = _rotation4(xp, S) @ T_cam_base @ planar_matrix(xytheta_inverse(x[..., :3]))
    C = act_points(T[..., None, :, :], points0)
    b1 = xytheta_act_inverse(x[..., None, :3], points0[..., :2])  # the points in the current chassis frame
    X, Y, Z = C[..., 0], C[..., 1], xp.clip(C[..., 2], 1e-3, None)
    r = xp.stack([X / Z - target[..., 0], Y / Z - target[..., 1]], axis=-1)
    c, s = xp.cos(x[..., 2])[..., None], xp.sin(x[..., 2])[..., None]
    A = S @ T_cam_base[..., :3, :3]  # d C / d b (the current chassis point b)
    a0, a1 = A[..., :, 0], A[..., :, 1]
    # b1 = R(yaw)^T (p - t): d b1 / d (tx, ty) = (-c, s), (-s, -c); d b1 / d yaw = (b1_y, -b1_x)
    d_tx, d_ty = -a0 * c + a1 * s, -a0 * s - a1 * c  # (..., 3), the same for every point
    columns = [tuple(d[..., i:i + 1] for i in range(3)) for d in (d_tx, d_ty)]
    columns.append(tuple(a0[..., i:i + 1] * b1[..., 1] - a1[..., i:i + 1] * b1[..., 0] for i in range(3)))
    zero = xp.zeros_like(X)
    sa, ca = xp.sin(x[..., 3])[..., None], xp.cos(x[..., 3])[..., None]
    # d C / d pitch = e_x x C; d C / d roll = (Rx(pitch) e_z) x C with Rx(pitch) e_z = (0, -sin, cos)
    columns += [(zero, -C[..., 2], Y), (-sa * C[..., 2] - ca * Y, ca * X, sa * X)]
    inv_z = 1.0 / Z
    u_z, v_z = X * inv_z**2, Y * inv_z**2
    J = xp.stack([xp.stack([xp.broadcast_to(dx * inv_z - u_z * dz, X.shape) for dx, _, dz in columns], axis=-1),
                  xp.stack([xp.broadcast_to(dy * inv_z - v_z * dz, X.shape) for _, dy, dz in columns], axis=-1)],
                 axis=-2)
    return r, J


def gauss_newton_step(x: Any, points0: Any, target: Any, w: Any, T_cam_base: Any, shake: bool = True,
                      shake_prior: float = 0.01, damping: float = 1e-9,
                      linearised: tuple[Any, Any] | None = None) -> Any:
    """One weighted Gauss-Newton step on the reprojection error (:func:`reprojection`): the new state ``(..., 5)``.

    ``x``: ``(..., 5)`` (x, y, yaw of ``T_{k-1}_k``, camera pitch, camera roll); ``points0`` ``(..., N, 3)``;
    ``target`` ``(..., N, 2)``; ``w`` ``(..., N)``; ``T_cam_base`` ``(4, 4)``. Without ``shake`` the pitch and
    roll stay as they are; ``shake_prior`` pulls them to zero with that fraction of the total weight.
    ``linearised``: the ``(r, J)`` of :func:`reprojection` at ``x`` when already computed.
    """
    xp = namespace(x, points0)
    r, J = linearised if linearised is not None else reprojection(x, points0, target, T_cam_base)
    n = 5 if shake else 3
    J = xp.reshape(J[..., :n], (*J.shape[:-3], -1, n))  # (..., 2N, n)
    Jw = J * xp.reshape(xp.stack([w, w], axis=-1), (*w.shape[:-1], -1))[..., None]
    Hm = Jw.mT @ J
    g = (Jw.mT @ xp.reshape(r, (*r.shape[:-2], -1))[..., None])[..., 0]
    total = xp.sum(w, axis=-1)[..., None]
    prior = [damping] * 3 + [shake_prior] * (n - 3)
    prior = xp.asarray(prior, dtype=x.dtype) if xp is np else xp.asarray(prior, dtype=x.dtype, device=x.device)
    eye = xp.eye(n, dtype=x.dtype) if xp is np else xp.eye(n, dtype=x.dtype, device=x.device)
    Hm = Hm + eye * (prior * total + damping)[..., None, :]
    g = g + xp.concat([xp.zeros_like(g[..., :3]), (prior[3:] * total) * x[..., 3:n]], axis=-1)
    step = xp.linalg.solve(Hm, g[..., None])[..., 0]
    if n == 5:
        return x - step
    return xp.concat([x[..., :3] - step, x[..., 3:]], axis=-1)


def dynamic_features(x: Any, r: Any, points0: Any, points1: Any, has1: Any, mask: Any, focal: float) -> Any:
    """:data:`DYNAMIC_FEATURES` ``(..., N, 3)`` at the state ``x`` with reprojection residuals ``r``."""
    xp = namespace(x, r)
    px = xp.sqrt(xp.sum(r * r, axis=-1) + 1e-12) * focal
    mean = xp.sum(px * mask, axis=-1, keepdims=True) / (xp.sum(mask, axis=-1, keepdims=True) + 1e-9)
    moved = xytheta_act(x[..., None, :3], points1[..., :2])
    d = points0[..., :2] - moved
    planar_mm = xp.sqrt(xp.sum(d * d, axis=-1) + 1e-12) * 1000.0
    return xp.stack([xp.log(px + 0.01), px / (mean + 1e-6), has1 * xp.log1p(planar_mm)], axis=-1)


def solve(batch: dict[str, Any], T_cam_base: Any, weights: Any, settings: SolverSettings,
          focal: float) -> tuple[list[Any], Any]:
    """The increment states ``(..., 5)`` after the Procrustes start and after each Gauss-Newton step, and the
    last step's weights ``(..., N)``.

    ``batch`` holds ``points0``, ``points1``, ``target``, ``static`` (:class:`Correspondences`' fields, with
    leading batch axes), ``has1`` and ``mask`` (1 for a real correspondence, 0 for padding) as floats;
    ``weights(step, features)`` gives the weights in (0, 1): step 0 with the static features, step 1 with
    static and dynamic ones. The state's first three entries are the increment ``T_{k-1}_k``.
    """
    xp = namespace(batch["points0"])
    p0, p1, has1, mask = batch["points0"], batch["points1"], batch["has1"], batch["mask"]
    w = weights(0, batch["static"]) * mask
    x = planar_procrustes(p1[..., :2], p0[..., :2], w * has1)
    x = xp.concat([x, xp.zeros_like(x[..., :2])], axis=-1)
    states = [x]
    for _ in range(settings.iterations):
        r, J = reprojection(x, p0, batch["target"], T_cam_base)
        features = xp.concat([batch["static"], dynamic_features(x, r, p0, p1, has1, mask, focal)], axis=-1)
        w = weights(1, features) * mask
        x = gauss_newton_step(x, p0, batch["target"], w, T_cam_base, settings.shake, settings.shake_prior,
                              linearised=(r, J))
        states.append(x)
    return states, w


# ------------------------------------------------------------------------ the weights at inference (numpy)
class NumpyWeights:
    """The weight MLPs in numpy: ``weights(step, features) -> (..., N)`` in (0, 1).

    ``tensors`` is the state dict of :class:`localizers.implicit.solver_train.WeightNet` as numpy arrays:
    ``mean`` / ``std`` of the static features and the ``net0.*`` (step 0) and ``net1.*`` (later steps)
    layers of ``Linear, ReLU, Linear, ReLU, Linear``."""

    def __init__(self, tensors: dict[str, np.ndarray]) -> None:
        self.mean = np.asarray(tensors["mean"], np.float64)
        self.std = np.asarray(tensors["std"], np.float64)
        self.layers = []
        for net in ("net0", "net1"):
            idx = sorted({int(k.split(".")[1]) for k in tensors if k.startswith(net + ".")})
            self.layers.append([(np.asarray(tensors[f"{net}.{i}.weight"], np.float64).T,
                                 np.asarray(tensors[f"{net}.{i}.bias"], np.float64)) for i in idx])

    BLOCK = 128
    """Rows per matrix product: small enough that OpenBLAS runs each on the calling thread (its own threads
    made one frame's weights 30x slower, 16 ms instead of 0.5, on a busy 2-core machine)."""

    def __call__(self, step: int, features: np.ndarray) -> np.ndarray:
        f = np.asarray(features, np.float64)
        F = self.mean.shape[0]
        h = np.concatenate([(f[..., :F] - self.mean) / self.std, f[..., F:]], axis=-1)
        rows = h.reshape(-1, h.shape[-1])
        out = np.empty(rows.shape[0])
        layers = self.layers[min(step, 1)]
        for a in range(0, rows.shape[0], self.BLOCK):
            z = rows[a:a + self.BLOCK]
            for i, (Wt, b) in enumerate(layers):
                z = z @ Wt + b
                if i < len(layers) - 1:
                    np.maximum(z, 0.0, out=z)
            out[a:a + self.BLOCK] = z[:, 0]
        return (1.0 / (1.0 + np.exp(-out))).reshape(h.shape[:-1])


def load_solver(path: str | Path) -> tuple[NumpyWeights, SolverSettings, dict[str, Any]]:
    """``(weights, settings, metadata)`` of a solver weights file (a :data:`FORMAT` safetensors file)."""
    from logogeo.checkpoint import load_arrays, read_metadata

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no solver weights at {path}; train them with `python -m "
                                "localizers.implicit.solver_train`")
    meta = read_metadata(path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a logogeo solver weights file (format {meta.get('format')!r})")
    arrays, meta = load_arrays(path)  # numpy only: the solver head runs without torch
    return NumpyWeights({k: v.astype(np.float64) for k, v in arrays.items()}), \
        SolverSettings.from_json(meta["settings"]), meta
