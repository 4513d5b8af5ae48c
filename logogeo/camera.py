"""The pinhole camera: intrinsics, image size, unprojection of depth images and projection.

Conventions
-----------
- Camera frame: OpenCV, x right, y down, z forward (along the optical axis). Units: metres.
- Depth: metric z along the optical axis (not the range along the ray), float32 metres in
  memory, ``0`` = invalid. NaN, +-inf, non-positive and out-of-range depths are also invalid.
- Pixels: ``(u, v)`` = (column, row); the centre of pixel ``(i, j)`` is at ``u = j, v = i``
  (integer centres, as in OpenCV and Open3D), so the image covers ``[-0.5, W - 0.5) x
  [-0.5, H - 0.5)`` and rescaling by ``s`` maps ``c -> (c + 0.5) * s - 0.5``.
- A pixel ``(u, v)`` with depth ``d`` unprojects to ``d * ((u - cx) / fx, (v - cy) / fy, 1)``.

Raw sensor depth (uint16) is converted explicitly with :func:`depth_to_metres` and
:func:`depth_to_uint16`; ``scale`` is always "units per metre" (1000 for millimetres, 5000 for
the TUM RGB-D benchmark).

Only numpy is imported.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PinholeCamera", "depth_to_metres", "depth_to_uint16"]

_FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {v!r}")
    return v


def _check_finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def _check_size(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(
            f"{name} must be an int (pixels), got {type(value).__name__} {value!r}"
        )
    v = int(value)
    if v <= 0:
        raise ValueError(f"{name} must be a positive number of pixels, got {v}")
    return v


@lru_cache(maxsize=32)
def _ray_factors(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int, dtype: str
) -> tuple[NDArray[np.floating], NDArray[np.floating]]:
    """Separable ray factors ``x(u) = (u - cx) / fx`` (1, W) and ``y(v) = (v - cy) / fy`` (H, 1).

    Computed in float64 and rounded once to ``dtype``; read-only, shared by all equal cameras.
    """
    xr = ((np.arange(width, dtype=np.float64) - cx) / fx).astype(dtype)[None, :]
    yr = ((np.arange(height, dtype=np.float64) - cy) / fy).astype(dtype)[:, None]
    xr.setflags(write=False)
    yr.setflags(write=False)
    return xr, yr


@lru_cache(maxsize=16)
def _ray_grid(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int, dtype: str
) -> NDArray[np.floating]:
    """Ray grid (H, W, 3) with z = 1, read-only, cached by intrinsics and dtype."""
    xr, yr = _ray_factors(fx, fy, cx, cy, width, height, dtype)
    rays = np.empty((height, width, 3), dtype=dtype)
    rays[..., 0] = xr
    rays[..., 1] = yr
    rays[..., 2] = 1.0
    rays.setflags(write=False)
    return rays


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera without distortion, in the OpenCV camera frame (x right, y down, z forward).

    Parameters
    ----------
    fx, fy:
        Focal lengths in pixels (positive).
    cx, cy:
        Principal point in pixels; the centre of pixel column ``j`` is at ``u = j``.
    width, height:
        Image size in pixels (ints).

    Instances are immutable and hashable; equal cameras share their cached rays.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "fx", _check_positive("fx", self.fx))
        object.__setattr__(self, "fy", _check_positive("fy", self.fy))
        object.__setattr__(self, "cx", _check_finite("cx", self.cx))
        object.__setattr__(self, "cy", _check_finite("cy", self.cy))
        object.__setattr__(self, "width", _check_size("width", self.width))
        object.__setattr__(self, "height", _check_size("height", self.height))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_K(cls, K: ArrayLike, width: int, height: int) -> PinholeCamera:
        """From a 3x3 intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew)."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        if abs(K[0, 1]) > 1e-9 or np.any(np.abs(K[2] - (0.0, 0.0, 1.0)) > 1e-9) or abs(K[1, 0]) > 1e-9:
            raise ValueError(f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}")
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)

    @classmethod
    def from_fov(
        cls, width: int, height: int, fovy: float, fovx: float | None = None
    ) -> PinholeCamera:
        """From fields of view in radians (full angles, edge to edge of the image).

        ``fy = (height / 2) / tan(fovy / 2)``; ``fx = (width / 2) / tan(fovx / 2)`` or ``fx = fy``
        (square pixels) when ``fovx`` is None; the principal point is the image centre,
        ``cx = (width - 1) / 2``, ``cy = (height - 1) / 2``.
        """
        width = _check_size("width", width)
        height = _check_size("height", height)
        fovy = _check_positive("fovy", fovy)
        if fovy >= math.pi:
            raise ValueError(f"fovy must be in (0, pi) radians, got {fovy!r}")
        fy = (height / 2.0) / math.tan(fovy / 2.0)
        if fovx is None:
            fx = fy
        else:
            fovx = _check_positive("fovx", fovx)
            if fovx >= math.pi:
                raise ValueError(f"fovx must be in (0, pi) radians, got {fovx!r}")
            fx = (width / 2.0) / math.tan(fovx / 2.0)
        return cls(fx, fy, (width - 1) / 2.0, (height - 1) / 2.0, width, height)

    # ------------------------------------------------------------------ properties
    @property
    def K(self) -> NDArray[np.float64]:
        """The 3x3 intrinsic matrix (float64, a fresh array)."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``, as numpy orders a depth image."""
        return (self.height, self.width)

    @property
    def fovx(self) -> float:
        """Horizontal field of view in radians."""
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    @property
    def fovy(self) -> float:
        """Vertical field of view in radians."""
        return 2.0 * math.atan((self.height / 2.0) / self.fy)

    def _key(self, dtype: np.dtype) -> tuple:
        return (self.fx, self.fy, self.cx, self.cy, self.width, self.height, np.dtype(dtype).str)

    @property
    def rays(self) -> NDArray[np.float32]:
        """Ray directions (H, W, 3), float32, in the camera frame, scaled so that z = 1.

        ``depth[..., None] * rays`` is the unprojected point cloud. Cached (read-only) per
        intrinsics, so repeated access is free.
        """
        return _ray_grid(*self._key(np.float32))

    def rays_as(self, dtype: type | np.dtype = np.float64) -> NDArray[np.floating]:
        """:attr:`rays` in another float dtype (float32 or float64), also cached."""
        dtype = np.dtype(dtype)
        if dtype not in _FLOAT_DTYPES:
            raise TypeError(f"rays dtype must be float32 or float64, got {dtype}")
        return _ray_grid(*self._key(dtype))

    # ------------------------------------------------------------------ resizing
    def resized(self, width: int, height: int) -> PinholeCamera:
        """The same camera for the image resized to ``(width, height)`` pixels.

        Per axis with ``s = new / old``: ``f' = f * s`` and ``c' = (c + 0.5) * s - 0.5``
        (pixel centres at integers, the image edges map onto the image edges).
        """
        width = _check_size("width", width)
        height = _check_size("height", height)
        sx = width / self.width
        sy = height / self.height
        return PinholeCamera(
            self.fx * sx,
            self.fy * sy,
            (self.cx + 0.5) * sx - 0.5,
            (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        )

    def scaled(self, s: float) -> PinholeCamera:
        """The camera for the image scaled by ``s`` (e.g. 0.5 halves both sides).

        ``width * s`` and ``height * s`` must be whole numbers (within 1e-6); otherwise use
        :meth:`resized`, which scales the axes by the ratios of the integer sizes.
        Equal to ``resized(round(width * s), round(height * s))``.
        """
        s = _check_positive("s", s)
        w, h = self.width * s, self.height * s
        if abs(w - round(w)) > 1e-6 or abs(h - round(h)) > 1e-6 or round(w) < 1 or round(h) < 1:
            raise ValueError(
                f"scaled({s!r}) of a {self.width}x{self.height} image gives a non-integer size "
                f"{w:g}x{h:g}; use resized(width, height) instead"
            )
        return self.resized(int(round(w)), int(round(h)))

    # ------------------------------------------------------------------ geometry
    def unproject(
        self,
        depth: NDArray[np.floating],
        min_depth: float = 0.0,
        max_depth: float = math.inf,
        *,
        out: NDArray[np.floating] | None = None,
    ) -> tuple[NDArray[np.floating], NDArray[np.bool_]]:
        """Unproject a depth image into camera-frame points.

        Parameters
        ----------
        depth:
            ``(..., H, W)`` float32 (or float64) metric depth, z along the optical axis, in metres.
            Raw uint16 depth must be converted first with :func:`depth_to_metres`.
        min_depth, max_depth:
            Valid depths satisfy ``min_depth <= d <= max_depth`` and ``d > 0`` and ``d`` finite.
        out:
            Optional preallocated ``(..., H, W, 3)`` C-contiguous array of depth's dtype to
            write the points into (saves the allocation in tight loops).

        Returns
        -------
        points:
            ``(..., H, W, 3)`` points in the OpenCV camera frame (metres), depth's dtype;
            invalid pixels are set to ``(0, 0, 0)``.
        valid:
            ``(..., H, W)`` bool mask of valid pixels.
        """
        if not isinstance(depth, np.ndarray):
            raise TypeError(
                f"depth must be a numpy array of shape (..., {self.height}, {self.width}) float32 "
                f"metres, got {type(depth).__name__}"
            )
        if depth.dtype not in _FLOAT_DTYPES:
            hint = (
                "; convert raw sensor depth with depth_to_metres(raw, scale)"
                if np.issubdtype(depth.dtype, np.integer)
                else ""
            )
            raise TypeError(f"depth must be float32 (or float64) metres, got dtype {depth.dtype}{hint}")
        if depth.ndim < 2 or depth.shape[-2:] != (self.height, self.width):
            raise ValueError(
                f"depth must have shape (..., {self.height}, {self.width}) (height, width) for this "
                f"camera, got {depth.shape}"
            )
        min_depth = float(min_depth)
        max_depth = float(max_depth)
        if math.isnan(min_depth) or math.isnan(max_depth) or min_depth > max_depth:
            raise ValueError(f"need min_depth <= max_depth, got {min_depth} and {max_depth}")
        dtype = depth.dtype
        # Two comparisons give the whole mask: NaN fails both, +inf fails `<= finite_max`.
        hi = dtype.type(min(max_depth, float(np.finfo(dtype).max)))
        valid = depth >= dtype.type(min_depth) if min_depth > 0.0 else depth > 0
        valid &= depth <= hi
        # Zero the invalid depths branch-free (np.where is ~4x slower on a random mask):
        # AND the float bits with an all-ones / all-zeros integer mask.
        itype = np.int32 if dtype == np.float32 else np.int64
        bits = valid.view(np.uint8).astype(itype)
        np.negative(bits, out=bits)
        np.bitwise_and(depth.view(itype), bits, out=bits)
        clean = bits.view(dtype)

        out_shape = (*depth.shape, 3)
        if out is None:
            out = np.empty(out_shape, dtype=dtype)
        elif (
            not isinstance(out, np.ndarray)
            or out.shape != out_shape
            or out.dtype != dtype
            or not out.flags.c_contiguous
        ):
            got = (out.shape, out.dtype) if isinstance(out, np.ndarray) else type(out).__name__
            raise ValueError(f"out must be a C-contiguous {out_shape} {dtype} array, got {got}")
        xr, yr = _ray_factors(*self._key(dtype))
        # Separable rays: x = d * x(u), y = d * y(v), z = d, written in place (no (H,W,3) temporaries).
        np.multiply(clean, xr, out=out[..., 0])
        np.multiply(clean, yr, out=out[..., 1])
        out[..., 2] = clean
        return out, valid

    def project(
        self, points: ArrayLike, *, within_image: bool = False
    ) -> tuple[NDArray[np.floating], NDArray[np.bool_]]:
        """Project camera-frame points (OpenCV frame, metres) to pixel coordinates.

        Parameters
        ----------
        points:
            ``(..., 3)`` points in the camera frame.
        within_image:
            When True, points projecting outside the image ``[-0.5, W - 0.5) x [-0.5, H - 0.5)``
            are also marked invalid.

        Returns
        -------
        uv:
            ``(..., 2)`` pixel coordinates ``(u, v)`` = (column, row), float (float32 stays
            float32, anything else becomes float64). Points at or behind the camera
            (``z <= 0``) and points with a NaN or infinite coordinate get NaN; out-of-image
            points keep their coordinates.
        valid:
            ``(...)`` bool: finite and ``z > 0`` (and inside the image when ``within_image``).
        """
        p = np.asarray(points)
        if p.dtype != np.float32:
            p = p.astype(np.float64, copy=False)
        if p.ndim < 1 or p.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., 3), got {p.shape}")
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        with np.errstate(invalid="ignore"):
            valid = (z > 0) & np.isfinite(p).all(axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_z = np.where(valid, 1.0 / np.where(valid, z, 1), np.nan).astype(p.dtype, copy=False)
        uv = np.empty((*p.shape[:-1], 2), dtype=p.dtype)
        np.multiply(x, inv_z, out=uv[..., 0])
        uv[..., 0] *= p.dtype.type(self.fx)
        uv[..., 0] += p.dtype.type(self.cx)
        np.multiply(y, inv_z, out=uv[..., 1])
        uv[..., 1] *= p.dtype.type(self.fy)
        uv[..., 1] += p.dtype.type(self.cy)
        if within_image:
            u, v = uv[..., 0], uv[..., 1]
            with np.errstate(invalid="ignore"):
                valid = (
                    valid
                    & (u >= -0.5)
                    & (u < self.width - 0.5)
                    & (v >= -0.5)
                    & (v < self.height - 0.5)
                )
        return uv, valid


def depth_to_metres(raw: NDArray[np.integer], scale: float) -> NDArray[np.float32]:
    """Convert raw integer sensor depth to float32 metres: ``raw / scale``.

    ``scale`` is units per metre (1000 for millimetres, 5000 for TUM RGB-D). A raw 0 stays 0
    (invalid). Raises TypeError for a non-integer array (it is probably metres already).
    """
    scale = _check_positive("scale", scale)
    raw = np.asarray(raw)
    if not np.issubdtype(raw.dtype, np.integer):
        raise TypeError(
            f"raw depth must be an integer array (e.g. uint16 sensor units), got dtype {raw.dtype}"
        )
    if np.issubdtype(raw.dtype, np.signedinteger) and raw.size and raw.min() < 0:
        raise ValueError("raw depth must be non-negative")
    out = raw.astype(np.float32)
    np.divide(out, np.float32(scale), out=out)
    return out


def depth_to_uint16(
    depth_m: NDArray[np.floating],
    scale: float,
    *,
    overflow: Literal["raise", "clip"] = "raise",
) -> NDArray[np.uint16]:
    """Convert float metres to raw uint16 sensor units: ``round(depth * scale)``.

    ``scale`` is units per metre (1000 for millimetres, 5000 for TUM RGB-D). Invalid depth
    (0, negative, NaN, +-inf) becomes 0. Valid depths below ``0.5 / scale`` round to 0 and so
    become invalid too. Depths that round above 65535 raise ValueError (``overflow="raise"``,
    the default) or saturate at 65535 (``overflow="clip"``).
    """
    scale = _check_positive("scale", scale)
    if overflow not in ("raise", "clip"):
        raise ValueError(f"overflow must be 'raise' or 'clip', got {overflow!r}")
    d = np.asarray(depth_m)
    if not np.issubdtype(d.dtype, np.floating):
        raise TypeError(f"depth_m must be a float array in metres, got dtype {d.dtype}")
    d = d.astype(np.float64, copy=False)
    with np.errstate(invalid="ignore", over="ignore"):
        valid = np.isfinite(d) & (d > 0)
        units = np.rint(np.where(valid, d, 0.0) * scale)
    limit = np.iinfo(np.uint16).max
    too_big = units > limit
    if np.any(too_big):
        if overflow == "raise":
            raise ValueError(
                f"{int(too_big.sum())} depth value(s) up to {float(d[too_big].max()):g} m overflow "
                f"uint16 at scale {scale:g} units/m (max {limit / scale:g} m); "
                "pass overflow='clip' to saturate"
            )
        units = np.minimum(units, limit)
    return units.astype(np.uint16)
