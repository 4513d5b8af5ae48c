"""Report plots (PNG, matplotlib with the Agg backend): trajectories over maps, errors along distance."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_drift_study", "load_tum_xy"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_tum_xy(path: Path) -> np.ndarray:
    """(N, 2) x, y camera positions of a TUM file."""
    from logogeo.trajectory import read_tum

    return read_tum(path).positions[:, :2]


def scene_from_meta(meta: dict[str, Any]) -> Any:
    """Rebuild the embedded-world scene a sequence was rendered in (None for other data)."""
    scene = meta.get("scene") if meta.get("source") == "logogeo.sim" else None
    if not isinstance(scene, dict) or "family" not in scene:
        return None
    from logogeo.sim import make_scene

    opts = scene.get("options") or {}
    return make_scene(scene["family"], int(scene["seed"]), low_texture=bool(opts.get("low_texture", False)),
                      layout=scene.get("layout") if scene["family"] == "commercial" else None,
                      clutter=float(opts.get("clutter", 1.0)))


def _occupancy_background(ax: Any, sequence_path: str | None) -> bool:
    """Draw the scene's occupancy grid under the trajectories, where the sequence has one."""
    if not sequence_path:
        return False
    from logogeo.io import read_sequence

    try:
        scene = scene_from_meta(read_sequence(sequence_path).meta)
    except (OSError, ValueError):
        return False
    if scene is None:
        return False
    scene.grid().plot(ax)
    return True


def plot_drift_study(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Per sequence: top-down trajectories (world frame of the ground truth, each estimate
    SE3-aligned to it) and the position error along the travelled distance. Returns the PNGs."""
    from logogeo import metrics
    from logogeo.trajectory import AlignmentError, align, read_tum

    plt = _plt()
    out = Path(out)
    written: list[Path] = []
    by_seq: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_seq.setdefault(r["sequence"], []).append(r)
    for name, rs in sorted(by_seq.items()):
        folder = out / "trajectories" / name
        gt_path = folder / "groundtruth.txt"
        if not gt_path.exists():
            continue
        gt = read_tum(gt_path)
        fig, (ax_map, ax_err) = plt.subplots(1, 2, figsize=(12, 5.2))
        has_map = _occupancy_background(ax_map, rs[0].get("sequence_path"))
        ax_map.plot(gt.positions[:, 0], gt.positions[:, 1], "k-", lw=2, label="ground truth")
        dist = gt.cumulative_distances()
        for r in sorted(rs, key=lambda r: r["localizer"]):
            p = folder / r.get("trajectory_file", f"{r['localizer']}.txt")
            if not p.exists():
                continue
            est = read_tum(p)
            if len(est) != len(gt):
                continue
            try:
                aligned = align(gt, est, method=r.get("ate_alignment", "se3")).trajectory
            except AlignmentError:
                aligned = align(gt, est, method="origin").trajectory
            xy = aligned.positions
            label = f"{r['localizer']} (ATE {r['ate_rmse_m']:.3f} m)"
            ax_map.plot(xy[:, 0], xy[:, 1], "-", lw=1.2, label=label)
            err = metrics.ate(gt, est, align=r.get("ate_alignment", "se3"), associate=False).errors
            ax_err.plot(dist, err, lw=1.2, label=r["localizer"])
        ax_map.set_aspect("equal")
        ax_map.set_xlabel("x (m)")
        ax_map.set_ylabel("y (m)")
        ax_map.set_title(f"{name}: camera positions" + (" over the occupancy map" if has_map else ""))
        ax_map.legend(fontsize=7, loc="best")
        ax_err.set_xlabel("distance travelled (m)")
        ax_err.set_ylabel("position error after SE3 alignment (m)")
        ax_err.set_title("error along the path")
        ax_err.grid(alpha=0.3)
        ax_err.legend(fontsize=7)
        fig.tight_layout()
        target = out / "plots" / f"{name}.png"
        target.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(target, dpi=110)
        plt.close(fig)
        written.append(target)
    return written
