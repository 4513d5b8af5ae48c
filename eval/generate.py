"""``logogeo generate``: render episodes of the embedded world as sequences (TUM RGB-D layout + sidecar).

Registered by :mod:`eval.cli` as ``logogeo generate --family home --scenes 3 --episodes 2 --seed 0 --out DIR``.
Its options are the fields of :class:`logogeo.sim.dataset.GenerateConfig` (what is rendered, with
``limits.rate`` as ``--rate``) and of :class:`GenerateOptions` (where it goes, the sensor profile),
rendered by :func:`eval.dataclass_cli.dataclass_command`. MuJoCo is imported inside the command only.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import typer

from eval.dataclass_cli import dataclass_command
from logogeo.dataclass_fields import check_options, option
from logogeo.sim.generate_config import GenerateConfig
from logogeo.sim.sensor import DEFAULT_SENSOR, PROFILES

__all__ = ["GenerateOptions", "generate"]


@dataclass(frozen=True)
class GenerateOptions:
    """The options of ``logogeo generate`` besides :class:`~logogeo.sim.dataset.GenerateConfig`'s."""

    out: Path = option(Path("out/sequences"), "Output folder; one sequence folder per episode: "
                                              "<family>_s<scene>_e<episode>/.", short="-o")
    sensor: str = option(DEFAULT_SENSOR, f"Sensor and base profile: {DEFAULT_SENSOR} (a Kinect v1 on an "
                         "uncalibrated differential-drive base, see docs/world.md) or clean (exact images and "
                         "wheel odometry).", choices=tuple(PROFILES))
    sensor_config: str | None = option(None, "JSON (or a JSON file) of SensorProfile fields overriding --sensor, "
                                             "e.g. '{\"base\": \"clean\", \"disparity_step_px\": 0.125}' "
                                             "(docs/world.md lists the knobs).")
    noise: bool = option(False, f"Deprecated: the default --sensor {DEFAULT_SENSOR} replaces it.", hidden=True)
    overwrite: bool = option(False, "Replace existing sequence folders.", switch=True)

    def __post_init__(self) -> None:
        check_options(self)  # --sensor


def _generate(cfg: GenerateConfig, opts: GenerateOptions) -> None:
    """Generate home or commercial sequences from the embedded MuJoCo world (CPU, no download).

    Each episode is written in the TUM RGB-D layout (rgb/, depth/ 16-bit PNG at 5000 units per metre,
    rgb.txt, depth.txt, groundtruth.txt of camera poses) with a logogeo.json sidecar (intrinsics, mount,
    scene family, seed and MJCF, goal, expert path, chassis poses, actions, noisy odometry), plus a
    contact sheet and a top-down map with the expert path.
    """
    from eval.options import bad_parameter, output_folder
    from logogeo.sim import generate as sim_generate
    from logogeo.sim.sensor import get_profile

    if opts.noise:
        typer.echo(f"warning: --noise is deprecated and has no effect: the default --sensor {DEFAULT_SENSOR} "
                   "models the sensor noise", err=True)
    # the sensor profile checks itself (every field's type and range): a rejected config is a usage error
    # before --out is created or touched
    with bad_parameter("--sensor-config"):
        cfg = replace(cfg, sensor=get_profile(opts.sensor, _json_or_file(opts.sensor_config)))
    with bad_parameter():
        output_folder(opts.out)
    try:
        paths = sim_generate(opts.out, cfg, overwrite=opts.overwrite, progress=True)
    except FileExistsError as exc:
        raise typer.BadParameter(str(exc).replace("overwrite=True (--overwrite)", "--overwrite"),
                                 param_hint="--out") from None
    for p in paths:
        typer.echo(str(p))


def _json_or_file(text: str | None) -> str | None:
    """``text`` itself, or the contents of the file it names (ConfigError when that file cannot be read)."""
    from logogeo.config import ConfigError

    if text is None:
        return None
    p = Path(text)
    try:
        return p.read_text(encoding="utf-8") if not text.lstrip().startswith("{") and p.is_file() else text
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"file {p} cannot be read: {exc}") from None


generate = dataclass_command(_generate, GenerateConfig, GenerateOptions)
