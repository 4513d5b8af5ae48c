"""Benchmark of the sensor model (logogeo.sim.sensor): the cost per frame of ``kinect-v1`` and of its motion blur.

    python bench/sensor.py [--frames 200] [--width 160 --height 120] [--repeats 3]

Renders ``--frames`` exact frames along an expert episode of one home and one commercial scene (the world
without a sensor model), then, on the same frames and in one run, times ``SensorModel.apply`` with the
``kinect-v1`` profile (the whole pipeline of one frame) with its motion blur done two ways, alternating
frame by frame: :func:`logogeo.sim.image_motion.warp_mean` (what the model runs: buffers reused across the
five exposure offsets, uint8 gathers) and the textbook form (one plain bilinear warp per offset, float64
planes and fresh temporaries, summed and divided by their number: the model's code before ``warp_mean``).
The table gives the two medians, their ratio and whether the two pipelines' images are equal number for
number. The textbook form's cost depends on the allocator's state (each 160x120x3 float64 temporary is a
fresh mapping until glibc raises its mmap threshold), so its ratio varies from run to run and process to
process (1.06x to 2.1x measured on one machine); ``warp_mean`` allocates a fifth as often.

Medians over frames and repetitions; the machine may be shared, so read the ratio.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _frames(family: str, n: int, width: int, height: int) -> tuple[object, list[tuple[np.ndarray, ...]]]:
    """``n`` exact ``(rgb, depth, T_world_cam)`` along an expert episode (there and back again)."""
    from logogeo.camera import PinholeCamera
    from logogeo.sim import World, make_scene, navigation_grid, sample_episode
    from logogeo.sim.config import FOV_Y_DEG

    scene = make_scene(family, 0)
    cam = PinholeCamera.from_fov(width, height, math.radians(FOV_Y_DEG))
    world = World(scene, camera=cam)
    traj = sample_episode(navigation_grid(scene), np.random.default_rng(0)).poses
    while len(traj) < n:
        traj = np.concatenate([traj, traj[::-1]])
    out = []
    for p in traj[:n]:
        world.set_pose(p)
        rgb, depth = world.render()
        out.append((rgb, depth, world.T_world_cam_mujoco()))
    world.close()
    return cam, out


def _textbook(img: np.ndarray, flow: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The bilinear warp as the model ran it before :func:`~logogeo.sim.image_motion.warp_mean` (float64
    channel planes converted per call, fresh temporaries per product): the reference form."""
    H, W = img.shape[:2]
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    s = np.broadcast_to(np.asarray(s, dtype=np.float64).reshape(-1, 1), (H, W))
    us = np.clip(u + s * flow[..., 0], 0, W - 1)
    vs = np.clip(v + s * flow[..., 1], 0, H - 1)
    u0, v0 = np.floor(us).astype(np.intp), np.floor(vs).astype(np.intp)
    u1, v1 = np.minimum(u0 + 1, W - 1), np.minimum(v0 + 1, H - 1)
    a, b = (us - u0).ravel(), (vs - v0).ravel()
    a1, b1 = 1 - a, 1 - b
    r0, r1, u0, u1 = (v0 * W).ravel(), (v1 * W).ravel(), u0.ravel(), u1.ravel()
    f = np.ascontiguousarray(img.reshape(H * W, -1).T, dtype=np.float64)
    out = np.take(f, r0 + u0, axis=1) * a1 * b1
    out += np.take(f, r0 + u1, axis=1) * a * b1
    out += np.take(f, r1 + u0, axis=1) * a1 * b
    out += np.take(f, r1 + u1, axis=1) * a * b
    return out.T.reshape(img.shape)


def _textbook_mean(img: np.ndarray, flow: np.ndarray, offsets: list[np.ndarray]) -> np.ndarray:
    return sum(_textbook(img, flow, s) for s in offsets) / len(offsets)  # type: ignore[return-value]


def _time(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import logogeo.sim.sensor as sensor_module
    from logogeo.sim.sensor import SensorModel, get_profile

    prof = get_profile("kinect-v1")
    print(f"\nlogogeo.sim.sensor benchmark: {args.frames} frames {args.width}x{args.height} per family, "
          f"{os.cpu_count()} CPUs, {args.repeats} repeats, the two forms alternating frame by frame\n")
    print("| family | apply, warp_mean blur (ms/frame) | apply, textbook blur (ms/frame) | ratio | equal |")
    print("|---|---:|---:|---:|---|")
    fast = sensor_module.warp_mean
    for family in ("home", "commercial"):
        cam, frames = _frames(family, args.frames, args.width, args.height)
        models = {"new": SensorModel(prof, cam, 10.0), "old": SensorModel(prof, cam, 10.0)}
        times: dict[str, list[float]] = {"new": [], "old": []}
        equal = True
        try:
            for rep in range(args.repeats):
                rngs = {k: np.random.default_rng(rep) for k in models}
                for m in models.values():
                    m.reset()
                for k, (rgb, depth, T) in enumerate(frames):
                    out = {}
                    for name in (("new", "old") if (k + rep) % 2 else ("old", "new")):
                        sensor_module.warp_mean = fast if name == "new" else _textbook_mean  # type: ignore[assignment]
                        t0 = time.perf_counter()
                        out[name] = models[name].apply(rgb, depth, T, rngs[name])
                        times[name].append(time.perf_counter() - t0)
                    equal &= all(np.array_equal(a, b) for a, b in zip(out["new"], out["old"]))
        finally:
            sensor_module.warp_mean = fast  # type: ignore[assignment]
        med = statistics.median
        print(f"| {family} | {med(times['new']) * 1e3:.2f} | {med(times['old']) * 1e3:.2f} | "
              f"{med(times['old']) / med(times['new']):.2f}x | {'yes' if equal else 'NO'} |")


if __name__ == "__main__":
    main()
