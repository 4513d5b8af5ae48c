"""open3d-rgbd's registration, Open3D's own multi-scale call against the numpy pyramid, side by side.

Both register the same 7-Scenes frame pairs (320x240, hybrid, the localizer's defaults) from the
identity; the table gives the median milliseconds per registration (the pyramid of both images
included, as ``rgbd_odometry_multi_scale`` builds both on every call), their ratio, the largest
difference between the two transforms, and how many distinct transforms each gave over repeated
registrations of the first pair in this process (Open3D's IPP pyramid rounds with its buffers'
alignment; see :mod:`localizers.rgbd_pyramid`).

Usage (from the repository root)::

    .venv/bin/python bench/open3d_pyramid.py --pairs 60 --repeats 8
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> None:
    import localizers
    from localizers.open3d_common import load_open3d
    from logogeo.io import read_sequence

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=60, help="consecutive frame pairs registered")
    p.add_argument("--repeats", type=int, default=8, help="registrations of the first pair (distinct results)")
    a = p.parse_args(argv)
    shared = Path(os.environ.get("LOGOGEO_SHARED_DATA", ROOT.parent / "shared" / "data"))
    seq = read_sequence(shared / "7scenes_500")
    o3d = load_open3d()
    loc = localizers.create("open3d-rgbd", keyframe_translation=0, keyframe_rotation=0)
    loc.reset(seq.camera, None)
    cfg = loc.config
    odo = o3d.t.pipelines.odometry
    K = o3d.core.Tensor(loc._cam.K, o3d.core.float64)
    params = odo.OdometryLossParams(cfg.depth_outlier_trunc, cfg.depth_huber_delta, cfg.intensity_huber_delta)

    def open3d_call(src, tgt):  # the localizer's registration before the numpy pyramid
        def img(x):
            color, d = x[1][0], x[1][1]
            return o3d.t.geometry.RGBDImage(o3d.t.geometry.Image(color), o3d.t.geometry.Image(d))
        r = odo.rgbd_odometry_multi_scale(img(src), img(tgt), K, o3d.core.Tensor(np.eye(4)), 1.0, cfg.depth_max,
                                          loc._criteria, odo.Method.Hybrid, params)
        return r.transformation.numpy()

    def numpy_call(src, tgt):
        src = loc.pyramid_image(src[1][0], src[1][1])  # both pyramids built per call, as Open3D does
        tgt = loc.pyramid_image(tgt[1][0], tgt[1][1])
        return loc.register(src, tgt, np.eye(4))[0]

    frames = []
    for i in range(a.pairs + 1):
        f = seq[i]
        d = np.asarray(f.depth, np.float32)
        img, bufs = loc._image(f, d)
        frames.append((img, bufs, (f, d)))
    times: dict[str, list[float]] = {"open3d": [], "numpy": []}
    diff = 0.0
    for i in range(a.pairs):
        out = {}
        for name, fn in (("open3d", open3d_call), ("numpy", numpy_call)):
            t0 = time.perf_counter()
            out[name] = fn(frames[i + 1], frames[i])
            times[name].append(time.perf_counter() - t0)
        diff = max(diff, float(np.abs(out["open3d"] - out["numpy"]).max()))
    distinct = {name: len({fn(frames[1], frames[0]).tobytes() for _ in range(a.repeats)})
                for name, fn in (("open3d", open3d_call), ("numpy", numpy_call))}
    m = {k: 1000 * float(np.median(v)) for k, v in times.items()}
    print(f"7-Scenes frame pairs 0-{a.pairs}, 320x240 hybrid, {a.repeats} repeats of pair 0-1\n")
    print("| registration | median ms | ratio to open3d | distinct transforms over repeats |")
    print("|---|---:|---:|---:|")
    for k in ("open3d", "numpy"):
        print(f"| {k} pyramid | {m[k]:.1f} | {m[k] / m['open3d']:.2f} | {distinct[k]} |")
    print(f"\nlargest transform difference between the two: {diff:.2e}")


if __name__ == "__main__":
    main()
