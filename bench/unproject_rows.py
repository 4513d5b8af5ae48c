"""Benchmark: unprojecting a 480x640 float32 depth image, logogeo vs Open3D.

``rows()`` returns one dict per implementation (median wall time over ``repeats`` runs after a
warm-up, in milliseconds, and the ratio to Open3D's ``PointCloud.create_from_depth_image``).
Open3D is asked to run on one thread (``OMP_NUM_THREADS=1``, set before Open3D is first
imported; numpy's elementwise kernels are single-threaded anyway). Both sides start from a
float32 metre image that is already in memory (the Open3D ``Image`` is built outside the timed
region) and return every valid point: logogeo as an (H, W, 3) array plus mask, Open3D as a
point cloud of the valid points.

Run ``python bench/unproject_rows.py`` for a markdown table.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # effective only if open3d is not imported yet

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from logogeo.camera import PinholeCamera  # noqa: E402

OP = "unproject 480x640"


def _depth(camera: PinholeCamera, seed: int = 0) -> np.ndarray:
    """A float32 depth image in metres with ~10 % invalid (0) pixels and a few NaNs."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 6.0, camera.shape).astype(np.float32)
    depth[rng.random(camera.shape) < 0.1] = 0.0
    depth[::53, ::59] = np.nan
    return depth


def _times_ms(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, tuple[float, float]]:
    """(median, min) wall time (ms) per function; the runs are interleaved round-robin so that load
    from other processes on a shared machine hits every implementation alike."""
    for fn in fns.values():
        fn()  # warm-up (caches, page faults of the first allocation)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: (1e3 * statistics.median(ts), 1e3 * min(ts)) for name, ts in times.items()}


def rows(repeats: int = 7) -> list[dict]:
    """Median times (ms) of logogeo's unproject and Open3D's create_from_depth_image.

    Keys: ``op``, ``impl``, ``median_ms``, ``min_ms``, ``ratio_vs_open3d`` (of the medians;
    None when Open3D is missing).
    """
    camera = PinholeCamera(525.0, 525.0, 319.5, 239.5, 640, 480)
    depth = _depth(camera)
    buf = np.empty((*camera.shape, 3), np.float32)
    rays = camera.rays
    fns: dict[str, Callable[[], object]] = {
        "logogeo PinholeCamera.unproject (float32)": lambda: camera.unproject(depth),
        "logogeo PinholeCamera.unproject (float32, out=)": lambda: camera.unproject(depth, out=buf),
        "numpy depth[..., None] * rays (no validity mask)": lambda: depth[..., None] * rays,
    }
    o3d_name = "open3d PointCloud.create_from_depth_image"
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - optional dependency
        o3d = None
    if o3d is not None:
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        intr = o3d.camera.PinholeCameraIntrinsic(
            camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy
        )
        image = o3d.geometry.Image(depth)
        fns[o3d_name] = lambda: o3d.geometry.PointCloud.create_from_depth_image(
            image, intr, depth_scale=1.0, depth_trunc=1e6
        )
    timings = _times_ms(fns, repeats)
    o3d_ms = timings[o3d_name][0] if o3d_name in timings else None
    return [
        {
            "op": OP,
            "impl": impl,
            "median_ms": round(ms, 4),
            "min_ms": round(min_ms, 4),
            "ratio_vs_open3d": None if o3d_ms is None else round(ms / o3d_ms, 3),
        }
        for impl, (ms, min_ms) in timings.items()
    ]


def _markdown(table: list[dict]) -> str:
    lines = ["| op | impl | median ms | min ms | ratio vs Open3D |", "|---|---|---:|---:|---:|"]
    for r in table:
        ratio = "n/a" if r["ratio_vs_open3d"] is None else f"{r['ratio_vs_open3d']:.2f}"
        lines.append(f"| {r['op']} | {r['impl']} | {r['median_ms']:.3f} | {r['min_ms']:.3f} | {ratio} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(_markdown(rows(int(sys.argv[1]) if len(sys.argv) > 1 else 21)))
