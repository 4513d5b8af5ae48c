"""The spread of the real-data figures that tests pin: the same run with its input rounded differently.

Another CPU (AVX2 against AVX-512, Intel against AMD) rounds some float operations of the wrapped
libraries differently. Its effect on a figure is emulated here by running the same localizer on the
same 7-Scenes frames with every depth pixel moved by ``k`` units in the last place of float32
(``k = 0 .. runs - 1``): a perturbation at the level of rounding, which the tracking chain then
amplifies as it would amplify another CPU's rounding. The table gives each figure's spread over the
runs (max - min), and a test that pins a figure keeps a margin of at least 3x that spread
(tests/test_handheld_real.py and tests/test_open3d_model.py quote this table).

Usage (from the repository root)::

    .venv/bin/python bench/spread.py                         # the pinned figures, 5 runs each
    .venv/bin/python bench/spread.py --frames 60 --runs 5 --only open3d-rgbd
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: The figures tests pin: (label, localizer, options over the hand-held defaults).
PINNED: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("frame to frame", "open3d-rgbd", {}),
    ("keyframes 0.1 m / 0.1 rad", "open3d-rgbd", {"keyframe_translation": 0.1, "keyframe_rotation": 0.1}),
    ("keyframe refine 0.05", "open3d-rgbd", {"keyframe_translation": 0.05, "keyframe_rotation": 0.05,
                                             "keyframe_refine": True}),
    ("pose graph, keyframe edges", "pose-graph", {"keyframe_edges": 2, "loop_appearance": True}),
    ("frame to model", "open3d-model", {}),
    ("kiss-icp", "kiss-icp", {}),
)


def perturbed(depth: np.ndarray, k: int) -> np.ndarray:
    """Depth with every valid pixel moved ``k`` float32 ulps up (0 stays 0)."""
    d = np.asarray(depth, dtype=np.float32).copy()
    for _ in range(k):
        d = np.where(d > 0, np.nextafter(d, np.float32(np.inf)), d).astype(np.float32)
    return d


def run_ate(name: str, given: dict[str, Any], frames: int, k: int, shared: Path) -> float:
    """ATE (m) of ``name`` on 7-Scenes frames 0..frames-1 with depth moved ``k`` ulps."""
    import dataclasses

    import localizers
    from logogeo import metrics
    from logogeo.io import read_sequence
    from logogeo.lie import SE3
    from logogeo.trajectory import Trajectory

    seq = read_sequence(shared / "7scenes_500")
    cfg = localizers.config_class(name).platform_defaults("hand-held", given)
    for key, v in given.items():
        cfg[key] = {**cfg[key], **v} if isinstance(v, dict) and isinstance(cfg.get(key), dict) else v
    loc = localizers.create(name, **cfg)
    loc.reset(seq.camera, None)
    est, gt = [], []
    for i in range(frames):
        f = seq[i]
        f = dataclasses.replace(f, depth=perturbed(f.depth, k))
        est.append(localizers.feed(loc, f).T_world_cam)
        gt.append(f.T_world_cam)
    t = np.arange(frames, dtype=float)
    return float(metrics.ate(Trajectory(t, SE3.stack(gt)), Trajectory(t, SE3.stack(est))).rmse)


def main(argv: list[str] | None = None) -> None:
    import os

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="frames 0..N-1 of 7-Scenes")
    p.add_argument("--runs", type=int, default=5, help="runs per figure (k = 0 .. runs-1 ulps)")
    p.add_argument("--only", nargs="*", help="labels or localizer names to run (default: all pinned)")
    a = p.parse_args(argv)
    shared = Path(os.environ.get("LOGOGEO_SHARED_DATA", ROOT.parent / "shared" / "data"))
    if not (shared / "7scenes_500").is_dir():
        sys.exit(f"7-Scenes not found at {shared / '7scenes_500'} (set LOGOGEO_SHARED_DATA)")
    print(f"7-Scenes frames 0-{a.frames - 1}, depth moved k = 0..{a.runs - 1} float32 ulps\n")
    print("| figure | localizer | ATE k=0 (m) | min | max | spread (m) | 3x spread |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, name, given in PINNED:
        if a.only and label not in a.only and name not in a.only:
            continue
        ates = [run_ate(name, given, a.frames, k, shared) for k in range(a.runs)]
        s = max(ates) - min(ates)
        print(f"| {label} | {name} | {ates[0]:.5f} | {min(ates):.5f} | {max(ates):.5f} | {s:.5f} | {3 * s:.5f} |",
              flush=True)


if __name__ == "__main__":
    main()
