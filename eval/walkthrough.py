"""A guided tour of the geometry core, and the ``demo`` entry point of ``make demo``.

The walkthrough drives a ground robot around a loop, mounts a camera on it, corrupts the camera
trajectory with a random-walk drift, and measures that drift with :mod:`logogeo.metrics` as a
localizer evaluation would: every step uses only the public API of :mod:`logogeo`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer


def _loop_trajectory(n: int, radius: float) -> np.ndarray:
    """(n, 3) planar chassis poses (x, y, theta) of a robot driving a circle from the origin."""
    phi = np.linspace(0.0, 2.0 * np.pi, n)
    x = radius * np.sin(phi)
    y = radius * (1.0 - np.cos(phi))
    return np.stack([x, y, phi], axis=-1)


def walkthrough(
    out: Path = typer.Option(Path("out/walkthrough"), help="Folder for the TUM files and the plot."),
    height: float = typer.Option(0.8, help="Camera height above the ground (m)."),
    pitch_deg: float = typer.Option(15.0, help="Camera pitch, down is positive (degrees)."),
    step_noise_pct: float = typer.Option(2.0, help="Odometry noise per step (% of the step length), "
                                         "integrated as a random walk."),
    seed: int = typer.Option(0, help="Seed of the injected drift."),
) -> None:
    """Tour the geometry core: mount, planar decomposition, drift metrics, TUM files, a plot."""
    from logogeo import SE2, SE3, CameraMount, Trajectory, metrics
    from logogeo.trajectory import write_tum

    rng = np.random.default_rng(seed)
    mount = CameraMount(height=height, pitch=np.deg2rad(pitch_deg))
    typer.echo(f"mount: {mount}")
    typer.echo("T_base_cam (camera in the chassis frame):")
    typer.echo(np.array2string(mount.T_base_cam.as_matrix(), precision=3, suppress_small=True))

    xytheta = _loop_trajectory(400, radius=3.0)
    T_world_base = SE3.from_planar(SE2.from_xytheta(xytheta[:, 0], xytheta[:, 1], xytheta[:, 2]))
    T_world_cam = mount.camera_from_base(T_world_base)
    stamps = np.arange(len(xytheta)) / 10.0
    truth = Trajectory(stamps, T_world_cam)
    typer.echo(f"ground truth: {len(truth)} camera poses, {truth.path_length():.2f} m of camera path")

    recovered = mount.decompose(T_world_cam)
    typer.echo(
        f"decompose(): height {recovered.mount.height:.4f} m, pitch "
        f"{np.rad2deg(recovered.mount.pitch):.3f} deg, max |roll| "
        f"{np.rad2deg(np.abs(recovered.roll_rad).max()):.2e} deg"
    )

    # A random-walk drift on the chassis increments: the way odometry errors accumulate.
    steps = T_world_base[:-1].between(T_world_base[1:])
    step_len = np.linalg.norm(steps.translation, axis=-1)
    sigma = step_noise_pct / 100.0 * step_len[:, None]
    noise = np.concatenate(
        [rng.normal(0, 1, (len(steps), 2)) * sigma, np.zeros((len(steps), 3)),
         rng.normal(0, 1, (len(steps), 1)) * sigma * 0.02],
        axis=-1,
    )
    noisy_steps = steps @ SE3.exp(noise)
    poses = [SE3.identity()]
    for k in range(len(noisy_steps)):
        poses.append(poses[-1] @ noisy_steps[k])
    est_base = T_world_base[0] @ SE3.stack(poses)
    estimate = Trajectory(stamps, mount.camera_from_base(est_base))

    ate = metrics.ate(truth, estimate, align="se3")
    rpe = metrics.rpe(truth, estimate, delta=1.0, unit="m")
    drift = metrics.drift(truth, estimate, segment_m=1.0)
    typer.echo("")
    typer.echo("| metric | value |")
    typer.echo("|---|---|")
    typer.echo(f"| ATE RMSE (SE3 aligned) | {ate.rmse:.4f} m |")
    typer.echo(f"| RPE RMSE over 1 m | {rpe.rmse:.4f} m |")
    typer.echo(f"| drift | {drift.trans_pct:.2f} % , {drift.rot_deg_per_m:.3f} deg/m |")

    out.mkdir(parents=True, exist_ok=True)
    write_tum(out / "groundtruth.txt", truth)
    write_tum(out / "estimate.txt", estimate)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 5))
        ax.plot(xytheta[:, 0], xytheta[:, 1], "k-", label="chassis, ground truth")
        ax.plot(est_base.translation[:, 0], est_base.translation[:, 1], "r--", label="chassis, drifted")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "trajectories.png", dpi=120)
        plt.close(fig)
    except ImportError:  # pragma: no cover - matplotlib is in the cli extra
        pass
    typer.echo(f"\nwrote {out}/groundtruth.txt, estimate.txt (TUM, readable by evo) and trajectories.png")


def demo(
    out: Path = typer.Option(Path("out/drift"), "--out", "-o", help="Output folder (resumable)."),
) -> None:
    """The main job: the drift study on the embedded default (every classical localizer on the
    seeded home, commercial and loop sequences), with its table, files and plots."""
    from eval.drift import DEFAULT_LOCALIZERS, drift_command
    from eval.options import call_command

    call_command(drift_command, dataset=[], localizers=",".join(DEFAULT_LOCALIZERS), out=out)
