"""The options of :func:`logogeo.sim.generate` (``logogeo generate``): :class:`GenerateConfig`.

Apart from :mod:`logogeo.sim.dataset` (which renders) so that reading the options imports no renderer,
planner or scene generator: ``logogeo --help`` builds the command from these fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from logogeo.dataclass_fields import check_options, option
from logogeo.sim.config import FOV_Y_DEG, Limits, MountRange, NoiseSpec, RobotSpec
from logogeo.sim.sensor import DEFAULT_SENSOR, SensorProfile, get_profile

__all__ = ["GenerateConfig"]


def _families() -> tuple[str, ...]:
    from logogeo.sim.scene import FAMILIES

    return FAMILIES


@dataclass(frozen=True)
class GenerateConfig:
    """Everything :func:`generate` needs besides the output folder; the fields with a help are the options
    of ``logogeo generate`` (:mod:`logogeo.dataclass_fields`).

    The others: ``noise`` (legacy: also add the old :class:`NoiseSpec` depth and RGB noise ``noise_spec``,
    on top of ``sensor``); ``robot``, ``limits`` (whose ``rate`` is ``--rate``), ``mount_range``: the robot's
    size, motion limits and frame rate, the camera mount ranges; ``sensor``: the
    :class:`~logogeo.sim.sensor.SensorProfile` (default :data:`~logogeo.sim.sensor.DEFAULT_SENSOR`), whose
    ``wheel`` corrupts the recorded odometry (sidecar ``odometry``); ``znear``, ``zfar``: the depth range
    rendered (metres). Square pixels, centred principal point.
    """

    family: str = option("home", "Scene family: home (rooms, doors, clutter) or commercial (office, supermarket, "
                                 "hospital, library halls).", choices=_families)
    scenes: int = option(3, "Number of scenes.", min=1)
    episodes: int = option(2, "Episodes (sequences) per scene.", min=1)
    seed: int = option(0, "Run seed: the same seed gives byte-identical scenes and frames.", min=0)
    width: int = option(160, "Image width in pixels.", min=8)
    height: int = option(120, "Image height in pixels.", min=8)
    fovy_deg: float = option(FOV_Y_DEG, "Vertical field of view in degrees, in (0, 180).", flag="fovy")
    noise: bool = False
    loop: bool = option(False, "Loop episodes that come back to their start (for loop-closure tests) instead of "
                               "start-goal episodes.")
    low_texture: bool = option(False, "Flat unmarked textures (a hard case for photometric odometry).",
                               off="textured")
    layout: str | None = option(None, "Commercial layout: office, supermarket, hospital or library (default: "
                                      "drawn per scene).")
    max_frames: int | None = option(None, "Cap on frames per sequence (default: the whole expert episode, 4-10 m "
                                          "at 10 Hz).", min=1)
    robot: RobotSpec = RobotSpec()
    limits: Limits = field(default_factory=Limits)
    mount_range: MountRange = MountRange()
    noise_spec: NoiseSpec = field(default_factory=NoiseSpec)
    sensor: SensorProfile = field(default_factory=lambda: get_profile(DEFAULT_SENSOR))
    znear: float = 0.05
    zfar: float = 30.0
    previews: bool = option(True, "Write contact_sheet.png and map.png into each sequence folder.")

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ConfigError naming the first option out of range (checked before anything is rendered)."""
        from logogeo.config import ConfigError
        from logogeo.sim.scene import LAYOUTS

        check_options(self)  # family, scenes, episodes, seed, width, height, max_frames
        if self.layout is not None and self.layout not in LAYOUTS[self.family]:
            raise ConfigError(f"unknown {self.family} layout {self.layout!r}; expected one of "
                              f"{', '.join(LAYOUTS[self.family])}")
        if not (0.0 < self.fovy_deg < 180.0):
            raise ConfigError(f"--fovy (fovy_deg) must be in (0, 180) degrees, got {self.fovy_deg}")
        rate = self.limits.rate
        if not (math.isfinite(rate) and rate > 0):
            raise ConfigError(f"--rate (limits.rate, the frame rate) must be > 0 Hz, got {rate}")
        if not (0 < self.znear < self.zfar):
            raise ConfigError(f"need 0 < znear < zfar, got znear={self.znear}, zfar={self.zfar}")
