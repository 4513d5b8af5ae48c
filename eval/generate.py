"""``logogeo generate``: render episodes of the embedded world as sequences (TUM RGB-D layout + sidecar).

Registered by :mod:`eval.cli` as ``logogeo generate --family home --scenes 3 --episodes 2 --seed 0 --out DIR``.
MuJoCo is imported inside the command only.
"""

from __future__ import annotations

from pathlib import Path

import typer

from logogeo.sim.config import FOV_Y_DEG
from logogeo.sim.sensor import DEFAULT_SENSOR


def generate(
    family: str = typer.Option("home", help="Scene family: home (rooms, doors, clutter) or commercial "
                               "(office, supermarket, hospital, library halls)."),
    scenes: int = typer.Option(3, min=1, help="Number of scenes."),
    episodes: int = typer.Option(2, min=1, help="Episodes (sequences) per scene."),
    seed: int = typer.Option(0, min=0, help="Run seed: the same seed gives byte-identical scenes and frames."),
    out: Path = typer.Option(Path("out/sequences"), "--out", "-o", help="Output folder; one sequence folder "
                             "per episode: <family>_s<scene>_e<episode>/."),
    width: int = typer.Option(160, min=8, help="Image width in pixels."),
    height: int = typer.Option(120, min=8, help="Image height in pixels."),
    sensor: str = typer.Option(DEFAULT_SENSOR, "--sensor", help="Sensor and base profile: kinect-v1 (a Kinect v1 "
                               "on an uncalibrated differential-drive base, see docs/world.md) or clean "
                               "(exact images and wheel odometry)."),
    sensor_config: str = typer.Option(None, "--sensor-config", help="JSON (or a JSON file) of SensorProfile "
                                      "fields overriding --sensor, e.g. '{\"base\": \"clean\", "
                                      "\"disparity_step_px\": 0.125}' (docs/world.md lists the knobs)."),
    noise: bool = typer.Option(False, "--noise/--no-noise", hidden=True, help="Deprecated: the default "
                               "--sensor kinect-v1 replaces it."),
    loop: bool = typer.Option(False, "--loop/--no-loop", help="Loop episodes that come back to their start "
                              "(for loop-closure tests) instead of start-goal episodes."),
    low_texture: bool = typer.Option(False, "--low-texture/--textured", help="Flat unmarked textures (a "
                                     "hard case for photometric odometry)."),
    layout: str = typer.Option(None, help="Commercial layout: office, supermarket, hospital or library "
                               "(default: drawn per scene)."),
    max_frames: int = typer.Option(None, min=1, help="Cap on frames per sequence (default: the whole "
                                   "expert episode, 4-10 m at 10 Hz)."),
    fovy: float = typer.Option(FOV_Y_DEG, help="Vertical field of view in degrees, in (0, 180)."),
    rate: float = typer.Option(10.0, help="Frame rate in Hz (> 0)."),
    previews: bool = typer.Option(True, "--previews/--no-previews", help="Write contact_sheet.png and "
                                  "map.png into each sequence folder."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing sequence folders."),
) -> None:
    """Generate home or commercial sequences from the embedded MuJoCo world (CPU, no download).

    Each episode is written in the TUM RGB-D layout (rgb/, depth/ 16-bit PNG at 5000 units per metre,
    rgb.txt, depth.txt, groundtruth.txt of camera poses) with a logogeo.json sidecar (intrinsics, mount,
    scene family, seed and MJCF, goal, expert path, chassis poses, actions, noisy odometry), plus a
    contact sheet and a top-down map with the expert path.
    """
    import math

    from eval.options import bad_parameter, output_folder
    from logogeo.sim import Limits
    from logogeo.sim import generate as sim_generate

    if family not in ("home", "commercial"):
        raise typer.BadParameter(f"family must be home or commercial, got {family!r}", param_hint="--family")
    if not (math.isfinite(rate) and rate > 0):
        raise typer.BadParameter(f"the frame rate must be > 0 Hz, got {rate}", param_hint="--rate")
    if not (0.0 < fovy < 180.0):
        raise typer.BadParameter(f"the field of view must be in (0, 180) degrees, got {fovy}", param_hint="--fovy")
    from logogeo.sim.sensor import get_profile

    if noise:
        typer.echo("warning: --noise is deprecated and has no effect: the default --sensor kinect-v1 models the "
                   "sensor noise", err=True)
    # the sensor profile checks itself (every field's type and range): a rejected config is a usage error
    # before --out is created or touched
    with bad_parameter("--sensor"):
        base = get_profile(sensor)
    with bad_parameter("--sensor-config"):
        profile = get_profile(base, _json_or_file(sensor_config))
    with bad_parameter():
        output_folder(out)
    try:
        with bad_parameter():  # the library's checks of the other options
            paths = sim_generate(out, family=family, scenes=scenes, episodes=episodes, seed=seed, width=width,
                                 height=height, sensor=profile, loop=loop, low_texture=low_texture, layout=layout,
                                 max_frames=max_frames, fovy_deg=fovy, limits=Limits(rate=rate),
                                 previews=previews, overwrite=overwrite, progress=True)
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
