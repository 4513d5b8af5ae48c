"""The implicit geometry model: a small alternating-attention transformer over a window of RGB-D frames.

Architecture (LoGoPlanner's metric-aware visual geometry, at a size a CPU trains in minutes)
---------------------------------------------------------------------------------------------
Input: a window of ``N`` RGB-D frames at ``width x height`` (default 80x60), the last frame is the
reference. Each frame is cut into ``patch x patch`` patches (default 10: 8x6 = 48 per frame).

1. **Patch embedding, RGB and depth separately, fused per patch.** RGB patches go through one
   linear map, depth patches (metric depth, the two ray coordinates times depth, a validity mask:
   the depth is the metric-scale prior) through another; a small MLP fuses the two per patch.
   **Early fusion of the reference**: every frame's patch is embedded together with its
   difference to the reference (last) frame's patch at the same place, so motion is visible in
   the very first layer.
2. One learned **pose token** per frame (plus a frame-index embedding on every token).
3. ``pairs`` x (intra-frame attention, inter-frame attention) blocks with **2-D rotary position
   embeddings** (patch row and column; the pose token sits at position (0, 0)). Inter-frame
   attention is **full** inside the window: every frame sees the reference.
4. Heads, all relative to the **last frame's chassis** ``L`` (x forward, y left, z up):

   - ``T_L_cam`` ``(B, N, 4, 4)``: the camera pose of every frame (translation + 6-D rotation);
     for the last frame this is the mount ``T_base_cam``, estimated without calibration;
   - ``chassis`` ``(B, N, 3)``: the planar chassis pose ``(x, y, yaw)`` of every frame in ``L``
     (zero for the last frame), from the pose features;
   - ``local_points`` ``(B, N, H, W, 3)``: per-pixel 3-D points in each camera frame;
   - ``world_points`` ``(B, N, H, W, 3)``: per-pixel points in ``L`` through the output
     transform ``sign(z) * (exp(|z|) - 1)``;
   - ``goal`` ``(B, 2)``: a goal given in the chassis frame of the window's first frame,
     expressed in ``L``;
   - features for downstream queries: ``pose_features`` ``(B, N, C)``, ``point_features``
     ``(B, N, P, C)``, ``goal_features`` ``(B, C)``.

Regression targets are normalised with statistics stored in the model as buffers
(``chassis_mean/std``, ``cam_t_mean/std``, per window index), so a checkpoint carries them.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from logogeo.config import check_min
from logogeo.mount import mount_rotation

__all__ = ["ModelConfig", "ImplicitGeometryModel", "rotation_6d_to_matrix", "world_point_transform",
           "inverse_world_point_transform"]


@dataclass(frozen=True)
class ModelConfig:
    """Size of the model and of its input (stored as JSON in every checkpoint).

    Attributes:
        window: frames per window ``N`` (the last one is the reference).
        width, height: input image size (frames are resampled to it).
        patch: patch side in pixels (must divide width and height).
        dim: token width ``C``.
        heads: attention heads.
        pairs: number of (intra-frame, inter-frame) attention block pairs.
        mlp_ratio: hidden width of the block MLPs, in multiples of ``dim``.
        depth_scale: metres that map to 1 in the depth input channels.
        goal_scale: metres that map to 1 in the goal input and output.
        depth_input: feed the metric depth (the depth channels of the patch embedding and the depth
            terms of the motion cues). False (the ``logogeo ablate backbone`` row "RGB only"): the
            depth channels are zeroed, so the backbone sees RGB alone; depth still supervises the
            point heads in training. True (every checkpoint written before the field existed).

    ``window = 1`` is a single-frame backbone (the ``logogeo ablate backbone`` row "single
    frame"): it has no previous frame, so it gives no chassis odometry (see
    :func:`localizers.implicit.odometry.previous_chassis`); its camera pose (the mount), points and
    features are those of the one frame.
    """

    window: int = 4
    width: int = 80
    height: int = 60
    patch: int = 10
    dim: int = 128
    heads: int = 4
    pairs: int = 2
    mlp_ratio: float = 2.0
    depth_scale: float = 3.0
    goal_scale: float = 5.0
    depth_input: bool = True

    def __post_init__(self) -> None:
        if self.width % self.patch or self.height % self.patch:
            raise ValueError(f"patch {self.patch} must divide the input size {self.width}x{self.height}")
        if self.dim % self.heads or (self.dim // self.heads) % 4:
            raise ValueError("dim / heads must be a multiple of 4 (2-D rotary embeddings)")
        check_min(self, 1, "window")  # a ConfigError, i.e. a ValueError

    @property
    def grid(self) -> tuple[int, int]:
        """Patches per frame as (rows, cols)."""
        return self.height // self.patch, self.width // self.patch

    @property
    def patches(self) -> int:
        """Patches per frame."""
        r, c = self.grid
        return r * c

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> ModelConfig:
        d = json.loads(text)
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


# ------------------------------------------------------------------------------- helpers
MOTION_FEATURES = 13
"""Per-patch motion cues of a frame against the reference (see :func:`motion_cues`)."""


def _grad(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central differences along W and H of ``(..., H, W)`` (replicated edges)."""
    gx = torch.cat([x[..., :, 1:2] - x[..., :, 0:1], (x[..., :, 2:] - x[..., :, :-2]) / 2,
                    x[..., :, -1:] - x[..., :, -2:-1]], dim=-1)
    gy = torch.cat([x[..., 1:2, :] - x[..., 0:1, :], (x[..., 2:, :] - x[..., :-2, :]) / 2,
                    x[..., -1:, :] - x[..., -2:-1, :]], dim=-2)
    return gx, gy


def motion_cues(gray: torch.Tensor, depth: torch.Tensor, patch: int) -> torch.Tensor:
    """Lucas-Kanade style per-patch cues of every frame against the last (reference) frame.

    ``gray (B, N, H, W)`` normalised intensity, ``depth (B, N, H, W)`` metres. Per patch: the
    structure-tensor sums ``Ix², Iy², IxIy``, the temporal terms ``IxIt, IyIt, It²``, the regularised
    LK flow ``(u, v)`` they imply, and the depth terms ``Zt, ZxZt, ZyZt, Zx², Zy²`` (``t``: frame
    minus reference, gradients of the mean of the two). The early fusion of the reference frame:
    products of spatial and temporal differences that a linear patch embedding cannot form.
    Returns ``(B, N, P, 13)``, squashed with ``asinh``.
    """
    B, N, H, W = gray.shape
    g = F.avg_pool2d(gray.reshape(B * N, 1, H, W), 3, 1, 1, count_include_pad=False).view(B, N, H, W)
    ref = g[:, -1:]
    ix, iy = _grad(0.5 * (g + ref))
    it = g - ref
    valid = (depth > 0).to(depth.dtype)
    vb = valid * valid[:, -1:]
    z = depth
    zx, zy = _grad(0.5 * (z + z[:, -1:]))
    zt = (z - z[:, -1:]) * vb
    zx, zy = zx * vb, zy * vb
    terms = torch.stack([ix * ix, iy * iy, ix * iy, ix * it, iy * it, it * it, zt, zx * zt, zy * zt, zx * zx, zy * zy],
                        dim=-1)
    rows, cols = H // patch, W // patch
    s = terms.view(B, N, rows, patch, cols, patch, -1).mean(dim=(3, 5)).reshape(B, N, rows * cols, -1)
    sxx, syy, sxy, sxt, syt = s[..., 0], s[..., 1], s[..., 2], s[..., 3], s[..., 4]
    lam = 1e-3
    a, d, b = sxx + lam, syy + lam, sxy
    det = a * d - b * b
    u = -(d * sxt - b * syt) / det
    v = -(-b * sxt + a * syt) / det
    feats = torch.cat([s[..., :6] * 10.0, u[..., None], v[..., None], s[..., 6:7] * 5.0, s[..., 7:] * 20.0], dim=-1)
    return torch.asinh(feats)


def rotation_6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt of the 6-D rotation representation ``(..., 6)`` (two columns) -> ``(..., 3, 3)``."""
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = F.normalize(a1, dim=-1, eps=1e-6)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1, eps=1e-6)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def world_point_transform(z: torch.Tensor) -> torch.Tensor:
    """The world-point output transform ``sign(z) * (exp(|z|) - 1)``."""
    return torch.sign(z) * torch.expm1(z.abs())


def inverse_world_point_transform(p: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`world_point_transform`: ``sign(p) * log(1 + |p|)``."""
    return torch.sign(p) * torch.log1p(p.abs())


def _rope_tables(rows: torch.Tensor, cols: torch.Tensor, head_dim: int,
                 base: float = 100.0) -> tuple[torch.Tensor, torch.Tensor]:
    """cos/sin tables ``(T, head_dim/2)`` for 2-D RoPE: half the pairs rotate with the row, half with the column."""
    q = head_dim // 4
    freqs = base ** (-torch.arange(q, dtype=torch.float32) / q)
    ang = torch.cat([rows[:, None].float() * freqs, cols[:, None].float() * freqs], dim=-1)
    return ang.cos(), ang.sin()


def _apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate pairs (x[2i], x[2i+1]) of ``x (..., T, D)`` by the angle tables ``(T, D/2)``."""
    x1, x2 = x[..., 0::2], x[..., 1::2]
    y1 = x1 * cos - x2 * sin
    y2 = x1 * sin + x2 * cos
    return torch.stack([y1, y2], dim=-1).flatten(-2)


class _Block(nn.Module):
    """Pre-norm transformer block with 2-D rotary attention."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
        B, T, C = x.shape
        h = self.heads
        qkv = self.qkv(self.norm1(x)).view(B, T, 3, h, C // h).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        q, k = _apply_rope(q, cos, sin), _apply_rope(k, cos, sin)
        a = F.scaled_dot_product_attention(q, k, v)  # full attention (no causal mask)
        x = x + self.proj(a.transpose(1, 2).reshape(B, T, C))
        return x + self.mlp(self.norm2(x))


def _mlp(i: int, h: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, h), nn.GELU(), nn.Linear(h, o))


# ------------------------------------------------------------------------------- the model
class ImplicitGeometryModel(nn.Module):
    """See the module docstring. ``forward(rgb, depth, rays, goal=None) -> dict``."""

    def __init__(self, config: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.config = cfg = config
        C, p, N, P = cfg.dim, cfg.patch, cfg.window, cfg.patches
        self.rgb_embed = nn.Linear(2 * 3 * p * p, C)
        self.depth_embed = nn.Linear(2 * 4 * p * p, C)
        self.fuse = _mlp(2 * C, C, C)
        self.motion_embed = _mlp(MOTION_FEATURES, C, C)
        self.frame_embed = nn.Parameter(torch.zeros(N, C))
        self.pose_token = nn.Parameter(torch.zeros(1, C))
        self.patch_pos = nn.Parameter(torch.zeros(P, C))
        self.intra = nn.ModuleList([_Block(C, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.pairs)])
        self.inter = nn.ModuleList([_Block(C, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.pairs)])
        self.norm = nn.LayerNorm(C)
        self.camera_head = _mlp(C, C, 9)
        self.chassis_head = _mlp(C, C, 3)
        self.local_head = nn.Linear(C, 3 * p * p)
        self.world_head = nn.Linear(C, 3 * p * p)
        self.goal_embed = _mlp(2, C, C)
        self.goal_head = _mlp(3 * C, C, 2)
        self.goal_feat = nn.Linear(3 * C, C)
        # normalisation statistics (set from training data; saved with the weights)
        self.register_buffer("chassis_mean", torch.zeros(N, 3))
        self.register_buffer("chassis_std", torch.ones(N, 3))
        self.register_buffer("cam_t_mean", torch.zeros(N, 3))
        self.register_buffer("cam_t_std", torch.ones(N, 3))
        self.register_buffer("rgb_mean", torch.full((3,), 0.5))
        self.register_buffer("rgb_std", torch.full((3,), 0.25))
        rows, cols = cfg.grid
        rr, cc = torch.meshgrid(torch.arange(rows) + 1, torch.arange(cols) + 1, indexing="ij")
        r = torch.cat([torch.zeros(1, dtype=torch.long), rr.flatten()])
        c = torch.cat([torch.zeros(1, dtype=torch.long), cc.flatten()])
        cos, sin = _rope_tables(r, c, C // cfg.heads)
        self.register_buffer("rope_cos", cos, persistent=False)
        self.register_buffer("rope_sin", sin, persistent=False)
        self.register_buffer("rope_cos_all", cos.repeat(N, 1), persistent=False)
        self.register_buffer("rope_sin_all", sin.repeat(N, 1), persistent=False)
        self._init()

    def _init(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)
        nn.init.trunc_normal_(self.frame_embed, std=0.02)
        nn.init.trunc_normal_(self.pose_token, std=0.02)
        nn.init.trunc_normal_(self.patch_pos, std=0.02)
        with torch.no_grad():  # start the camera head at a mid-range mount (pitched down 15 degrees)
            R = mount_rotation(math.radians(15.0))  # its first two columns are the 6-D rotation
            self.camera_head[-1].bias[3:9] = torch.as_tensor(R[:, :2].T.reshape(6))

    # -- input --------------------------------------------------------------------------
    def _patchify(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, H, W, ch)`` -> ``(B, N, P, p*p*ch)``."""
        B, N, H, W, ch = x.shape
        p = self.config.patch
        x = x.view(B, N, H // p, p, W // p, p, ch).permute(0, 1, 2, 4, 3, 5, 6)
        return x.reshape(B, N, (H // p) * (W // p), p * p * ch)

    def embed(self, rgb: torch.Tensor, depth: torch.Tensor, rays: torch.Tensor) -> torch.Tensor:
        """Fused patch tokens ``(B, N, P, C)`` from ``rgb (B,N,H,W,3)`` in [0, 1], ``depth (B,N,H,W)`` metres,
        ``rays (H,W,2)`` or ``(B,H,W,2)`` normalised image coordinates."""
        cfg = self.config
        B, N = depth.shape[:2]
        if rays.dim() == 3:
            rays = rays.unsqueeze(0)
        rays = rays[:, None].expand(B, N, *rays.shape[1:])
        if not cfg.depth_input:  # RGB only: no metric depth prior (the depth embedding sees zeros)
            depth = torch.zeros_like(depth)
        d = depth / cfg.depth_scale
        dch = torch.stack([d, d * rays[..., 0], d * rays[..., 1], (depth > 0).to(depth.dtype)], dim=-1)
        r = (rgb - self.rgb_mean) / self.rgb_std
        rp, dp = self._patchify(r), self._patchify(dch)
        rp = torch.cat([rp, rp - rp[:, -1:]], dim=-1)  # early fusion of the reference frame
        dp = torch.cat([dp, dp - dp[:, -1:]], dim=-1)
        er, ed = self.rgb_embed(rp), self.depth_embed(dp)
        mc = self.motion_embed(motion_cues(r.mean(-1), depth, cfg.patch))
        return er + ed + self.fuse(torch.cat([er, ed], dim=-1)) + mc

    # -- forward ------------------------------------------------------------------------
    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, rays: torch.Tensor,
                goal: torch.Tensor | None = None, points: bool = True) -> dict[str, torch.Tensor]:
        """The heads' outputs (see the module docstring) for a window ``(B, N, H, W, ...)``. ``points=False``
        leaves out the per-pixel point maps (``local_points``, ``world_points``, ``world_points_raw``): a
        localizer that reads poses only skips their cost; every other output is the same."""
        cfg = self.config
        B, N = depth.shape[:2]
        if N != cfg.window:
            raise ValueError(f"the model was built for windows of {cfg.window} frames, got {N}")
        C, P = cfg.dim, cfg.patches
        tok = self.embed(rgb, depth, rays) + self.patch_pos
        pose = self.pose_token.expand(B, N, C).unsqueeze(2)
        x = torch.cat([pose, tok], dim=2) + self.frame_embed[None, :, None]  # (B, N, 1+P, C)
        T = 1 + P
        for intra, inter in zip(self.intra, self.inter):
            x = intra(x.reshape(B * N, T, C), self.rope_cos, self.rope_sin).view(B, N, T, C)
            x = inter(x.reshape(B, N * T, C), self.rope_cos_all, self.rope_sin_all).view(B, N, T, C)
        x = self.norm(x)
        pose_f, point_f = x[:, :, 0], x[:, :, 1:]
        out: dict[str, torch.Tensor] = {"pose_features": pose_f, "point_features": point_f}

        cam = self.camera_head(pose_f)  # (B, N, 9)
        out["cam_t_norm"] = cam[..., :3]
        t = cam[..., :3] * self.cam_t_std + self.cam_t_mean
        R = rotation_6d_to_matrix(cam[..., 3:9])
        Tm = torch.zeros(B, N, 4, 4, dtype=t.dtype, device=t.device)
        Tm[..., :3, :3] = R
        Tm[..., :3, 3] = t
        Tm[..., 3, 3] = 1.0
        out["T_L_cam"] = Tm

        ch = self.chassis_head(pose_f)  # (B, N, 3) normalised
        out["chassis_norm"] = ch
        chassis = ch * self.chassis_std + self.chassis_mean
        last = torch.zeros_like(chassis[:, :1])
        out["chassis"] = torch.cat([chassis[:, :-1], last], dim=1)

        p = cfg.patch
        rows, cols = cfg.grid

        def unpatch(y: torch.Tensor) -> torch.Tensor:  # (B, N, P, p*p*3) -> (B, N, H, W, 3)
            y = y.view(B, N, rows, cols, p, p, 3).permute(0, 1, 2, 4, 3, 5, 6)
            return y.reshape(B, N, rows * p, cols * p, 3)

        if points:
            out["local_points"] = unpatch(self.local_head(point_f))
            out["world_points_raw"] = unpatch(self.world_head(point_f))
            out["world_points"] = world_point_transform(out["world_points_raw"])

        g = torch.zeros(B, 2, dtype=x.dtype, device=x.device) if goal is None else goal / cfg.goal_scale
        gin = torch.cat([pose_f[:, 0], pose_f[:, -1], self.goal_embed(g)], dim=-1)
        out["goal_norm"] = self.goal_head(gin)
        out["goal"] = out["goal_norm"] * cfg.goal_scale
        out["goal_features"] = self.goal_feat(gin)
        return out

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


def describe(model: ImplicitGeometryModel) -> dict[str, Any]:
    """Size summary of a model (for logs)."""
    return {"parameters": model.num_parameters(), **asdict(model.config)}


def _selftest() -> None:  # pragma: no cover - manual timing helper
    import time

    m = ImplicitGeometryModel()
    print(describe(m))
    B, N = 16, m.config.window
    rgb = torch.rand(B, N, 60, 80, 3)
    d = torch.rand(B, N, 60, 80) * 4
    rays = torch.zeros(60, 80, 2)
    opt = torch.optim.AdamW(m.parameters(), 1e-3)
    for _i in range(6):
        t0 = time.perf_counter()
        out = m(rgb, d, rays)
        loss = sum(v.float().pow(2).mean() for k, v in out.items()
                   if k in ("chassis_norm", "cam_t_norm", "local_points"))
        opt.zero_grad()
        loss.backward()
        opt.step()
        print("step", time.perf_counter() - t0)
    m.eval()
    with torch.no_grad():
        for _i in range(5):
            t0 = time.perf_counter()
            m(rgb[:1], d[:1], rays)
            print("infer", time.perf_counter() - t0)


if __name__ == "__main__":  # pragma: no cover
    _selftest()
