"""A sensor and a base that drift like real ones: :class:`SensorProfile` and what it does to rendered images.

The world renders exact colour and depth; a :class:`SensorProfile` turns them into what a structured-light
RGB-D camera on a wheeled base records. Each field is one knob (unit, what it models, the ``kinect-v1``
value and its source). Two named profiles: ``clean`` (exact images, exact wheel odometry: the noise-free
world) and ``kinect-v1`` (the default everywhere). The pipeline of one frame (:class:`SensorModel`):

1. the camera is rendered on a shaken mount (pitch/roll vibration) with the *true* intrinsics
   ``f (1 + focal_error)`` while methods are handed the nominal camera;
2. rolling shutter (colour and depth), motion blur (colour) and the RGB-to-depth time offset (depth) are
   approximated by warping the rendered images along the inter-frame flow of the camera's own motion
   (depth + relative pose of the previous render), linearly in time;
3. depth: projector shadow, edge dropouts and flying pixels at discontinuities, holes on dark and on
   grazing (specular-like) surfaces, random dropouts, axial noise sigma(z), lateral noise, disparity
   quantisation ``z^2 q / (f b)``, the range window, the depth-scale error ``(1 + depth_scale_error)``;
4. colour: additive Gaussian noise.

Sources: Khoshelham & Elberink 2012, "Accuracy and resolution of Kinect depth data for indoor mapping
applications", Sensors 12(2) (disparity in 1/8 px, depth resolution ``z^2 m / (f b)`` with f = 580 px,
b = 7.5 cm: about 7 cm at 5 m; random error growing with z^2; recommended range 1-3 m, data to 5 m;
systematic errors from calibration); Nguyen, Izadi & Lovell 2012, "Modeling Kinect sensor noise for
improved 3D reconstruction and tracking", 3DIMPVT (axial ``0.0012 + 0.0019 (z - 0.4)^2`` m, lateral
about 0.8 px, both growing sharply beyond ~70 degrees incidence); Sturm et al. 2012, "A benchmark for the
evaluation of RGB-D SLAM systems", IROS (Kinect v1 colour and depth are not synchronised: TUM associates
them within 20 ms; rolling-shutter colour camera); Borenstein & Feng 1996, "Measurement and correction of
systematic odometry errors in mobile robots" (UMBmark), IEEE T-RA 12(6) (wheel-diameter ratio Ed and
track-width error Eb); Chong & Kleeman 1997, "Accurate odometry and error modelling for a mobile robot",
ICRA (per-wheel random error with variance proportional to the distance travelled).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from logogeo.config import ConfigError
from logogeo.lie.matrix import axis_rotation, rigid_inverse
from logogeo.sim import sensor_kernels as _jit
from logogeo.sim.config import WheelSpec
from logogeo.sim.image_motion import inter_frame_flow, warp, warp_mean

__all__ = ["SensorProfile", "SensorModel", "PROFILES", "DEFAULT_SENSOR", "get_profile", "disparity_step",
           "quantize_depth", "edge_mask", "projector_shadow", "inter_frame_flow", "warp", "warp_mean", "profile_label"]

DEFAULT_SENSOR = "kinect-v1"


@dataclass(frozen=True)
class SensorProfile:
    """One RGB-D camera and wheeled base; every field is a knob (0 / False = off).

    Attributes:
        name: the profile's name (``clean``, ``kinect-v1`` or a label for an override).
        depth_min, depth_max: valid range, metres; outside it depth is 0. Kinect v1: 0.5 and 4.5 m
            (Khoshelham & Elberink 2012 measure 0.5-5 m and recommend 1-3 m for mapping).
        disparity_step_px: disparity quantisation step of the native sensor, pixels; the depth step is
            ``z^2 q / (f b)``. Kinect v1: 1/8 px (Khoshelham & Elberink 2012: 2.9 mm at 1 m, 2.6 cm at 3 m,
            7.2 cm at 5 m with f = 580 px, b = 0.075 m).
        native_focal_px, baseline_m: the native depth camera's focal length (pixels of its 640x480 image)
            and projector-camera baseline, metres, used by the quantisation. Kinect v1: 580 px, 0.075 m
            (Khoshelham & Elberink 2012).
        axial_noise: Gaussian axial noise ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` metres (Nguyen, Izadi &
            Lovell 2012, incidence below 60 degrees). Kinect v1: on.
        axial_scale: factor on that ``sigma(z)`` (both coefficients), for a unit noisier or quieter than the
            average one (:func:`randomized_profile` draws it). Kinect v1: 1.
        lateral_noise_px: lateral noise, standard deviation in native pixels (the render's pixel offset is
            scaled by ``f_render / native_focal_px``). Kinect v1: 0.8 px (Nguyen et al. 2012).
        projector_shadow: pixels that the camera sees but the projector (``baseline_m`` to the camera's right)
            does not light are invalid: the band on the left of foreground edges, ``f b (1/z_f - 1/z_b)``
            pixels wide. Kinect v1: on (geometry of Khoshelham & Elberink 2012's triangulation).
        edge_threshold: relative depth jump between 4-neighbours that counts as a discontinuity. 0.05.
        edge_dropout: probability that a pixel on a discontinuity is invalid (the correlation window of the
            block matcher straddles the edge). Kinect v1: 0.5 (assumed: real Kinect v1 edges are ragged,
            about every other edge pixel missing; no published figure).
        flying_pixels: probability that a (kept) edge pixel takes a depth between the two sides (mixed
            pixel). Kinect v1: 0.2 (assumed; flying pixels are milder than on time-of-flight cameras).
        random_dropout: probability that any valid pixel is dropped. Kinect v1: 0.01.
        dark_threshold, dark_dropout: holes on IR-absorbing (dark) materials: a pixel of luminance ``Y`` (0-1)
            below ``dark_threshold`` is dropped with probability ``dark_dropout * (1 - Y / dark_threshold)``.
            Kinect v1: 0.15, 0.8 (assumed: visible darkness stands in for IR reflectance).
        grazing_deg, grazing_dropout: holes on shiny/grazing surfaces: beyond ``grazing_deg`` incidence a pixel
            is dropped with probability rising linearly to ``grazing_dropout`` at 90 degrees (Nguyen et al.
            2012: noise grows sharply beyond about 70 degrees). Kinect v1: 75 degrees, 0.8.
        rgb_sigma: additive Gaussian RGB noise, intensity levels (0-255). Kinect v1: 2.
        exposure_s: colour exposure time, seconds: motion blur along the camera's own motion. Kinect v1:
            0.015 (indoor auto-exposure; assumed, the colour camera runs at 30 Hz).
        readout_s: rolling-shutter readout time, top row to bottom row, seconds (colour and depth; frame
            time = the middle row). Kinect v1: 0.03 (a 30 Hz rolling-shutter sensor reads a frame in about
            one frame period; Sturm et al. 2012 note the rolling shutter).
        rgb_depth_offset_s: depth is captured this much before the colour image, seconds. Kinect v1: 0.015
            (Sturm et al. 2012: unsynchronised streams, associated within 20 ms).
        focal_error: the world renders with focal length ``f (1 + focal_error)``; methods get ``f``.
            Kinect v1: 0.01 (assumed: factory intrinsics versus a per-device calibration differ by about
            1 %; Khoshelham & Elberink 2012 attribute systematic errors to calibration).
        depth_scale_error: the recorded depth is ``z (1 + depth_scale_error)``; methods get the nominal
            scale. Kinect v1: 0.01 (Khoshelham & Elberink 2012: systematic depth errors of a few cm at 3-5 m).
        shake_deg, shake_hz: camera shake, a pitch/roll vibration of the mount of amplitude ``shake_deg``
            degrees at ``shake_hz`` Hz (roll at 1.37x that), random phase per episode; the recorded ground
            truth is the rigid mount. Kinect v1 profile: 0.3 degrees, 3 Hz (assumed: a mast on a wheeled base;
            the paper's legged-robot case is larger).
        wheel: the base's wheel odometry (:class:`logogeo.sim.config.WheelSpec`: UMBmark's Ed and Eb, scale,
            random slip per metre and per radian).

    Validation: on construction each field is checked against its rule (:data:`PROFILE_RULES`, :data:`WHEEL_RULES`;
    numbers real, not str/bool/NaN; ints become floats) and ``depth_min < depth_max``: a ConfigError names the
    field, the value and the rule.
    """

    name: str = "custom"
    depth_min: float = 0.0
    depth_max: float = math.inf
    disparity_step_px: float = 0.0
    native_focal_px: float = 580.0
    baseline_m: float = 0.075
    axial_noise: bool = False
    axial_scale: float = 1.0
    lateral_noise_px: float = 0.0
    projector_shadow: bool = False
    edge_threshold: float = 0.05
    edge_dropout: float = 0.0
    flying_pixels: float = 0.0
    random_dropout: float = 0.0
    dark_threshold: float = 0.0
    dark_dropout: float = 0.0
    grazing_deg: float = 90.0
    grazing_dropout: float = 0.0
    rgb_sigma: float = 0.0
    exposure_s: float = 0.0
    readout_s: float = 0.0
    rgb_depth_offset_s: float = 0.0
    focal_error: float = 0.0
    depth_scale_error: float = 0.0
    shake_deg: float = 0.0
    shake_hz: float = 0.0
    wheel: WheelSpec = field(default_factory=WheelSpec)

    def __post_init__(self) -> None:
        for f in fields(self):  # ConfigError naming the field, the value and the rule
            object.__setattr__(self, f.name, _check_field("", f.name, getattr(self, f.name)))
        if not self.depth_min < self.depth_max:
            raise ConfigError(f"SensorProfile.depth_max = {self.depth_max!r}: must be > depth_min "
                              f"({self.depth_min!r}): the valid depth range 0 <= depth_min < depth_max is empty")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (infinite ranges as None)."""
        d = asdict(self)
        for k in ("depth_max",):
            if not math.isfinite(d[k]):
                d[k] = None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SensorProfile:
        """The inverse of :meth:`to_dict` (ConfigError for an unknown field)."""
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(f"unknown sensor option(s) {bad}; known: {', '.join(sorted(names))}")
        d = dict(d)
        if "depth_max" in d and d["depth_max"] is None:
            d["depth_max"] = math.inf
        if isinstance(d.get("wheel"), dict):
            wn = {f.name for f in fields(WheelSpec)}
            wbad = sorted(set(d["wheel"]) - wn)
            if wbad:
                raise ConfigError(f"unknown wheel option(s) {wbad}; known: {', '.join(sorted(wn))}")
            d["wheel"] = WheelSpec(**d["wheel"])
        return cls(**d)

    @property
    def is_clean(self) -> bool:
        """Whether the images are exact (the wheel odometry may still be noisy)."""
        return replace(self, name="", wheel=WheelSpec()) == replace(PROFILES["clean"], name="")


_TESTS: dict[str, Any] = {">= 0": lambda v: v >= 0, "> 0": lambda v: v > 0, "> -1": lambda v: v > -1,
                         "in [0, 1]": lambda v: 0 <= v <= 1, "in [0, 90]": lambda v: 0 <= v <= 90,
                         "in [0, 90)": lambda v: 0 <= v < 90}
PROFILE_RULES: dict[str, str] = {
    "name": "str", "depth_min": ">= 0", "depth_max": "> 0", "disparity_step_px": ">= 0", "native_focal_px": "> 0",
    "baseline_m": "> 0", "axial_noise": "bool", "axial_scale": ">= 0", "lateral_noise_px": ">= 0",
    "projector_shadow": "bool",
    "edge_threshold": "> 0", "edge_dropout": "in [0, 1]", "flying_pixels": "in [0, 1]", "random_dropout": "in [0, 1]",
    "dark_threshold": "in [0, 1]", "dark_dropout": "in [0, 1]", "grazing_deg": "in [0, 90]",
    "grazing_dropout": "in [0, 1]", "rgb_sigma": ">= 0", "exposure_s": ">= 0", "readout_s": ">= 0",
    "rgb_depth_offset_s": ">= 0", "focal_error": "> -1", "depth_scale_error": "> -1", "shake_deg": "in [0, 90)",
    "shake_hz": ">= 0", "wheel": "WheelSpec"}
"""Each :class:`SensorProfile` field's rule: a type, or the range of a finite real number (``depth_max`` may be inf).
Probabilities and the luminance ``dark_threshold`` in [0, 1]; divisors and the relative ``edge_threshold`` > 0;
relative errors > -1 (true focal length and depth stay positive); ``rgb_depth_offset_s`` >= 0 (depth first)."""
WHEEL_RULES: dict[str, str] = {"track_width": "> 0", "diameter_ratio_error": "> -1", "track_width_error": "> -1",
                               "scale_error": "> -1", "slip_per_m": ">= 0", "slip_per_rad": ">= 0"}
"""The rule of each field of a profile's :class:`~logogeo.sim.config.WheelSpec` (Ed, Eb, Es > 0)."""


def _check_field(prefix: str, name: str, value: Any) -> Any:
    """``value`` of field ``prefix + name`` checked against its rule; ConfigError naming field, value and rule."""
    rule, inf_ok = (WHEEL_RULES if prefix else PROFILE_RULES)[name], name == "depth_max"
    if rule == "WheelSpec" and isinstance(value, WheelSpec):
        return replace(value, **{n: _check_field("wheel.", n, getattr(value, n)) for n in WHEEL_RULES})
    is_bool = isinstance(value, (bool, np.bool_))
    if rule in ("str", "bool", "WheelSpec"):
        if isinstance(value, str) if rule == "str" else (rule == "bool" and is_bool):
            return bool(value) if is_bool else value
        raise ConfigError(f"SensorProfile.{prefix}{name} = {value!r}: must be a {rule}")
    num = not is_bool and isinstance(value, (int, float, np.integer, np.floating))
    v = float(value) if num and not abs(value) > sys.float_info.max else math.inf if num and value > 0 else math.nan
    if (math.isfinite(v) or (inf_ok and v == math.inf)) and _TESTS[rule](v):
        return v
    raise ConfigError(f"SensorProfile.{prefix}{name} = {value!r}: must be a {'' if inf_ok else 'finite '}real number "
                      f"{rule}")


PROFILES: dict[str, SensorProfile] = {
    "clean": SensorProfile(name="clean"),
    "kinect-v1": SensorProfile(
        name="kinect-v1", depth_min=0.5, depth_max=4.5, disparity_step_px=0.125, axial_noise=True,
        lateral_noise_px=0.8, projector_shadow=True, edge_dropout=0.5, flying_pixels=0.2, random_dropout=0.01,
        dark_threshold=0.15, dark_dropout=0.8, grazing_deg=75.0, grazing_dropout=0.8, rgb_sigma=2.0,
        exposure_s=0.015, readout_s=0.03, rgb_depth_offset_s=0.015, focal_error=0.01, depth_scale_error=0.01,
        shake_deg=0.3, shake_hz=3.0, wheel=WheelSpec.umbmark()),
}
"""The named profiles: ``clean`` (noise-free world) and ``kinect-v1`` (the default)."""


def get_profile(sensor: str | SensorProfile | None = DEFAULT_SENSOR, overrides: str | dict | None = None
                ) -> SensorProfile:
    """A named profile (or a profile), with optional field overrides (a dict or a JSON string).

    ``overrides`` may also hold ``"base": NAME`` to start from another named profile; a ``wheel`` entry
    replaces fields of the base's :class:`WheelSpec`. ConfigError for an unknown name or field.
    """
    if isinstance(overrides, str):
        try:
            overrides = json.loads(overrides)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"--sensor-config is not valid JSON: {exc}") from None
        if not isinstance(overrides, dict):
            raise ConfigError("--sensor-config must be a JSON object of SensorProfile fields")
    overrides = dict(overrides or {})
    if "base" in overrides:
        sensor = overrides.pop("base")
        if not isinstance(sensor, str):
            raise ConfigError(f"sensor option base = {sensor!r}: must be a profile name, one of {', '.join(PROFILES)}")
    if sensor is None:
        sensor = DEFAULT_SENSOR
    if isinstance(sensor, str):
        if sensor not in PROFILES:
            raise ConfigError(f"unknown sensor profile {sensor!r}; expected one of {', '.join(PROFILES)}")
        prof = PROFILES[sensor]
    else:
        prof = sensor
    if not overrides:
        return prof
    d = prof.to_dict()
    wheel = overrides.pop("wheel", None)
    if wheel is not None:
        if not isinstance(wheel, dict):
            raise ConfigError(f"sensor option wheel = {wheel!r}: must be an object of {', '.join(WHEEL_RULES)}")
        d["wheel"] = {**d["wheel"], **wheel}
    d.update(overrides)
    if d["name"] == prof.name:
        d["name"] = f"{prof.name}+custom"
    return SensorProfile.from_dict(d)


def profile_label(profile: SensorProfile) -> str:
    """A folder-safe key of a profile: its name when it is the named one, else name + digest."""
    import hashlib

    if PROFILES.get(profile.name) == profile:
        return profile.name
    digest = hashlib.sha1(json.dumps(profile.to_dict(), sort_keys=True).encode()).hexdigest()[:8]
    return f"{profile.name.replace('+', '-').replace('/', '-')}-{digest}"


# ============================================================================ depth image effects
def disparity_step(z: np.ndarray | float, profile: SensorProfile) -> np.ndarray:
    """Depth quantisation step at ``z``: ``z^2 q / (f b)`` metres (Khoshelham & Elberink 2012, eq. 9)."""
    z = np.asarray(z, dtype=np.float64)
    return z**2 * profile.disparity_step_px / (profile.native_focal_px * profile.baseline_m)


def quantize_depth(z: np.ndarray, profile: SensorProfile) -> np.ndarray:
    """Depth rounded to the nearest representable disparity ``f b / z`` in steps of ``disparity_step_px``."""
    fb = profile.native_focal_px * profile.baseline_m
    q = profile.disparity_step_px
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(z > 0, fb / z, 0.0)
        dq = np.round(d / q) * q
        return np.where((z > 0) & (dq > 0), fb / dq, 0.0)


def edge_mask(depth: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels on a depth discontinuity (a 4-neighbour differs by more than ``threshold`` relative, or is invalid)
    and, for each, the far neighbour's depth (for mixed pixels)."""
    d = np.asarray(depth, dtype=np.float64)
    pad = np.pad(d, 1, mode="edge")
    edge = np.zeros(d.shape, dtype=bool)
    other = d.copy()
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nb = pad[1 + dy: 1 + dy + d.shape[0], 1 + dx: 1 + dx + d.shape[1]]
        jump = (d > 0) & (nb > 0) & (np.abs(nb - d) > threshold * d)
        jump |= (d > 0) & (nb <= 0)
        edge |= jump
        other = np.where(jump & (nb > 0) & (np.abs(nb - d) > np.abs(other - d)), nb, other)
    return edge, other


def projector_shadow(depth: np.ndarray, focal_px: float, baseline_m: float) -> np.ndarray:
    """Mask of pixels the projector (``baseline_m`` to the camera's right, along +x) cannot light.

    A pixel at column u with disparity ``d(u) = f b / z(u)`` is shadowed when some pixel ``u + k`` to its right
    is nearer by at least ``k`` pixels of disparity: ``d(u + k) - d(u) >= k`` (it blocks the projector's ray).
    """
    z = np.asarray(depth, dtype=np.float64)
    with np.errstate(divide="ignore"):
        d = np.where(z > 0, focal_px * baseline_m / np.maximum(z, 1e-6), 0.0)
    kmax = int(min(np.ceil(d.max(initial=0.0)), z.shape[1] - 1))
    shadow = np.zeros(z.shape, dtype=bool)
    for k in range(1, kmax + 1):
        shadow[:, :-k] |= (d[:, k:] - d[:, :-k] >= k) & (z[:, :-k] > 0)
    return shadow


def _grazing_cos(depth: np.ndarray, fx: float) -> np.ndarray:
    """|cos| of the incidence angle per pixel from depth gradients (1 = facing the camera)."""
    z = np.asarray(depth, dtype=np.float64)
    gy, gx = np.gradient(z)
    # surface slope along a pixel step: dz against the lateral size of a pixel at z (z / f)
    px = np.maximum(z, 1e-6) / fx
    sx, sy = gx / px, gy / px
    return 1.0 / np.sqrt(1.0 + sx**2 + sy**2)


# ============================================================================ motion
class SensorModel:
    """Applies a :class:`SensorProfile` to the images a world renders, frame after frame.

    Args:
        profile: the sensor profile.
        camera: the nominal camera (``PinholeCamera``) handed to methods.
        rate: frame rate, Hz (the period between renders).
    """

    def __init__(self, profile: SensorProfile, camera: Any, rate: float) -> None:
        self.profile = profile
        self.camera = camera
        self.dt = 1.0 / float(rate)
        self.render_camera = camera if profile.focal_error == 0 else _scaled_focal(camera, profile.focal_error)
        self.reset()

    def reset(self) -> None:
        """A new episode: no previous frame, time 0, new shake phases drawn at the next frame."""
        self._prev: np.ndarray | None = None
        self._n = 0
        self._phase: np.ndarray | None = None

    def shake(self, rng: np.random.Generator) -> np.ndarray | None:
        """The shake rotation of the next frame, ``R_cam_shaken`` (3x3; pitch about x, roll about z), or None
        without shake. The phases are drawn from ``rng`` at the first frame of an episode."""
        p = self.profile
        if p.shake_deg <= 0 or p.shake_hz <= 0:
            return None
        if self._phase is None:
            self._phase = rng.uniform(0.0, 2 * math.pi, 2)
        t = self._n * self.dt
        a = math.radians(p.shake_deg)
        pitch = a * math.sin(2 * math.pi * p.shake_hz * t + self._phase[0])
        roll = a * math.sin(2 * math.pi * 1.37 * p.shake_hz * t + self._phase[1])
        return axis_rotation(pitch, "x") @ axis_rotation(roll, "z")

    def apply(self, rgb: np.ndarray, depth: np.ndarray, T_world_cam: np.ndarray, rng: np.random.Generator
              ) -> tuple[np.ndarray, np.ndarray]:
        """The recorded ``(rgb uint8, depth float32 metres)`` of exact images rendered at ``T_world_cam``
        (4x4, the true camera pose of this frame, shake included)."""
        p = self.profile
        cam = self.render_camera
        H = depth.shape[0]
        z = depth.astype(np.float64)
        col = rgb.astype(np.float64)
        prev, self._prev = self._prev, np.asarray(T_world_cam, dtype=np.float64)
        self._n += 1
        if prev is not None and (p.exposure_s > 0 or p.readout_s > 0 or p.rgb_depth_offset_s > 0):
            T_cur_prev = rigid_inverse(self._prev) @ prev
            flow = inter_frame_flow(z, cam.K, T_cur_prev)
            rows = (np.arange(H) / max(H - 1, 1) - 0.5) * p.readout_s / self.dt
            n = 5 if p.exposure_s > 0 else 1
            offs = np.linspace(-0.5, 0.5, n) * p.exposure_s / self.dt if n > 1 else np.zeros(1)
            if _jit.ENABLED:
                col = _jit.warp_mean(rgb.reshape(*rgb.shape[:2], -1), flow, np.stack([rows + o for o in offs]))
                z = _jit.warp_nearest(z, flow, rows - p.rgb_depth_offset_s / self.dt)
            else:
                col = warp_mean(rgb, flow, [rows + o for o in offs])
                z = warp(z, flow, rows - p.rgb_depth_offset_s / self.dt, nearest=True)
        valid = z > 0
        if p.projector_shadow:
            valid &= ~(_jit.projector_shadow(z, cam.fx * p.baseline_m) if _jit.ENABLED
                       else projector_shadow(z, cam.fx, p.baseline_m))
        if p.edge_dropout > 0 or p.flying_pixels > 0:
            edge, other = _jit.edge_mask(z, p.edge_threshold) if _jit.ENABLED else edge_mask(z, p.edge_threshold)
            valid &= ~(edge & (rng.random(z.shape) < p.edge_dropout))
            fly = edge & (rng.random(z.shape) < p.flying_pixels)
            z = np.where(fly, z + rng.random(z.shape) * (other - z), z)
        if p.dark_dropout > 0 and p.dark_threshold > 0:
            lum = (rgb.astype(np.float64) @ np.array([0.299, 0.587, 0.114])) / 255.0
            pd = p.dark_dropout * np.clip(1.0 - lum / p.dark_threshold, 0.0, 1.0)
            valid &= rng.random(z.shape) >= pd
        if p.grazing_dropout > 0 and p.grazing_deg < 90:
            zv = np.where(valid, z, 0.0)
            cos = _jit.grazing_cos(zv, cam.fx) if _jit.ENABLED and min(z.shape) >= 2 else _grazing_cos(zv, cam.fx)
            ang = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
            pg = p.grazing_dropout * np.clip((ang - p.grazing_deg) / (90.0 - p.grazing_deg), 0.0, 1.0)
            valid &= rng.random(z.shape) >= pg
        if p.random_dropout > 0:
            valid &= rng.random(z.shape) >= p.random_dropout
        if p.lateral_noise_px > 0:
            s = p.lateral_noise_px * cam.fx / p.native_focal_px
            nu, nv = rng.standard_normal(z.shape), rng.standard_normal(z.shape)
            if _jit.ENABLED:
                z, valid = _jit.lateral_gather(z, valid, nu, nv, s)
            else:
                Hh, W = z.shape
                v, u = np.mgrid[0:Hh, 0:W]
                uu = np.clip(np.rint(u + nu * s), 0, W - 1).astype(int)
                vv = np.clip(np.rint(v + nv * s), 0, Hh - 1).astype(int)
                z, valid = z[vv, uu], valid[vv, uu]
        if p.axial_noise:
            from logogeo.sim.noise import kinect_sigma

            z = z + rng.standard_normal(z.shape) * (kinect_sigma(z) * p.axial_scale)
        if p.disparity_step_px > 0:
            z = quantize_depth(np.where(valid, z, 0.0), p)
        z = z * (1.0 + p.depth_scale_error)
        valid &= (z > 0) & (z >= p.depth_min) & (z <= p.depth_max)
        if p.rgb_sigma > 0 and _jit.ENABLED:
            out_rgb = _jit.rgb_out(col.reshape(rgb.shape), rng.standard_normal(rgb.shape), p.rgb_sigma)
        else:
            if p.rgb_sigma > 0:
                col = col + rng.standard_normal(col.shape) * p.rgb_sigma
            out_rgb = np.clip(np.rint(col), 0, 255).astype(np.uint8)
        return out_rgb, np.where(valid, z, 0.0).astype(np.float32)


def _scaled_focal(camera: Any, eps: float) -> Any:
    from logogeo.camera import PinholeCamera

    return PinholeCamera(fx=camera.fx * (1 + eps), fy=camera.fy * (1 + eps), cx=camera.cx, cy=camera.cy,
                         width=camera.width, height=camera.height)
