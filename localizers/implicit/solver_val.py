"""Val-split drift of the implicit localizer: the held-out episodes of its frame cache, run through the localizer.

The solver head's run-time choices (keyframe thresholds, ...) are made on these figures, never on the drift
sequences that docs/results.md reports. Each episode of the cache's validation split (split 1: held-out scenes,
the sensor drawn per scene as for training) is fed frame by frame at the cache's size (80x60, the frames the head
sees at inference after resampling), from an unknown mount (the floor mount estimates it), and its final chassis
trajectory is compared with the true one over 1 m segments (:func:`logogeo.metrics.drift`, the RPE of
``logogeo drift``'s chassis columns).

``python -m localizers.implicit.solver_val --data .cache/implicit_data_v5 --config '{"keyframe_translation": 0.1}'``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["val_drift", "by_mount", "MOUNT_BANDS"]


def _episode_frames(folder: Path, idx: np.ndarray, camera: Any) -> list[Any]:
    from logogeo.io import RGBDFrame

    rgb = np.load(folder / "rgb.npy", mmap_mode="r")
    depth = np.load(folder / "depth.npy", mmap_mode="r")
    return [RGBDFrame(timestamp=0.1 * k, rgb=np.asarray(rgb[i]), depth=np.asarray(depth[i], np.float32),
                      camera=camera, T_world_cam=None, index=k) for k, i in enumerate(idx)]


def _planar(xytheta: np.ndarray) -> Any:
    from logogeo.lie import SE2, SE3

    return SE3.from_planar(SE2.from_xytheta(np.asarray(xytheta, dtype=np.float64)))


def val_drift(folder: str | Path, config: dict[str, Any] | None = None, progress: bool = True) -> dict[str, Any]:
    """The mean chassis drift (%/m, deg/m), the LOST frames and the per-episode rows of ``localizers.create(
    "implicit", **config)`` over the validation episodes of the cache in ``folder``."""
    import localizers
    from logogeo import Trajectory, metrics
    from logogeo.camera import PinholeCamera
    from logogeo.lie.matrix import xytheta_between

    folder = Path(folder)
    if not (folder / "meta.json").exists():
        raise FileNotFoundError(f"{folder} is not a frame cache (no meta.json; `logogeo train localizer` builds one)")
    meta = json.loads((folder / "meta.json").read_text())
    c = meta["camera"]
    camera = PinholeCamera(c["fx"], c["fy"], c["cx"], c["cy"], c["width"], c["height"])
    episode, split = np.load(folder / "episode.npy"), np.load(folder / "split.npy")
    pose, mount = np.load(folder / "pose.npy"), np.load(folder / "mount.npy")  # (height m, pitch rad) per frame
    eps = np.unique(episode[split == 1])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(eps), desc="val episodes", unit="episode")
    rows = []
    for e in eps:
        idx = np.nonzero(episode == e)[0]
        loc = localizers.create("implicit", **(config or {}))
        loc.reset(camera, None)
        ests = [loc.update(f) for f in _episode_frames(folder, idx, camera)]
        final = loc.trajectory() if hasattr(loc, "trajectory") else [x.T_world_cam for x in ests]
        est = ests[-1].mount.base_from_camera(final).to_planar().xytheta
        truth = np.array([xytheta_between(pose[idx[0]], pose[i]) for i in idx])
        ts = 0.1 * np.arange(len(idx))
        try:
            d = metrics.drift(Trajectory(ts, _planar(truth)), Trajectory(ts, _planar(est)), 1.0, associate=False)
            pct, deg = float(d.trans_pct), float(d.rot_deg_per_m)
        except ValueError:  # a path under 1 m: no segment to measure
            pct = deg = float("nan")
        rows.append({"episode": int(e), "frames": len(idx), "lost": sum(not x.ok for x in ests),
                     "mount_height_m": float(mount[idx[0], 0]), "mount_pitch_deg": float(np.degrees(mount[idx[0], 1])),
                     "drift_pct": pct, "drift_deg_per_m": deg})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    measured = [r for r in rows if np.isfinite(r["drift_pct"])]
    mean = {k: float(np.mean([r[k] for r in measured])) if measured else float("nan")
            for k in ("drift_pct", "drift_deg_per_m")}
    return {"config": config or {}, "episodes": len(rows), "measured": len(measured),
            "frames": sum(r["frames"] for r in rows), "lost": sum(r["lost"] for r in rows), **mean,
            "by_mount": by_mount(measured), "rows": rows}


MOUNT_BANDS: tuple[tuple[str, float, float], ...] = (("low", 0.0, 0.58), ("mid", 0.58, 0.92), ("high", 0.92, 9.0))
"""Mount height bands (m) of :func:`by_mount`: the benchmark's range 0.25-1.25 m in thirds."""


def by_mount(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Mean chassis drift of the measured val rows per mount height band (:data:`MOUNT_BANDS`): the val-split
    reading of the cross-mount question (are low or high mounts harder?), with the episodes per band."""
    out = {}
    for name, lo, hi in MOUNT_BANDS:
        band = [r for r in rows if lo <= r["mount_height_m"] < hi]
        out[name] = {"episodes": len(band), **{k: float(np.mean([r[k] for r in band])) if band else float("nan")
                                                 for k in ("drift_pct", "drift_deg_per_m")}}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m localizers.implicit.solver_val", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, type=Path, help="the frame cache (its validation split is used)")
    p.add_argument("--config", action="append", default=[],
                   help="JSON options of the implicit localizer (repeat for a table of several)")
    p.add_argument("--rows", action="store_true", help="print every episode (its mount, frames, lost, drift)")
    a = p.parse_args(argv)
    for text in a.config or ["{}"]:
        r = val_drift(a.data, json.loads(text), progress=False)
        print(f"{text}: drift {r['drift_pct']:.3f} %/m, {r['drift_deg_per_m']:.4f} deg/m, "
              f"lost {r['lost']} of {r['frames']} frames ({r['episodes']} episodes); by mount: "
              + ", ".join(f"{k} {b['drift_pct']:.2f} %/m ({b['episodes']})" for k, b in r["by_mount"].items()))
        for row in r["rows"] if a.rows else []:
            print("  " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
