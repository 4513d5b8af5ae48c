"""Benchmark of the sensor model (logogeo.sim.sensor): the cost per frame of ``kinect-v1``, compiled and numpy.

    python bench/sensor.py [--frames 200] [--width 160 --height 120] [--repeats 3]

Renders ``--frames`` exact frames along an expert episode of one home and one commercial scene (the world
without a sensor model), then, on the same frames and in one run, times ``SensorModel.apply`` with the
``kinect-v1`` profile (the whole pipeline of one frame) in three forms, rotating which goes first frame by
frame: ``compiled`` (:mod:`logogeo.sim.sensor_kernels`, numba: what the model runs where numba is installed),
``numpy`` (the numpy form, with :func:`logogeo.sim.image_motion.warp_mean`'s blur: buffers reused across the
five exposure offsets) and ``textbook`` (the numpy form with one plain bilinear warp per offset, float64
planes and fresh temporaries: the model's code before ``warp_mean``). The table gives the medians, the ratios
against the compiled form and whether all three pipelines' images are equal number for number. The textbook
form's cost depends on the allocator's state (each 160x120x3 float64 temporary is a fresh mapping until glibc
raises its mmap threshold), so its ratio varies from run to run and process to process.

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


FORMS = ("compiled", "numpy", "textbook")
"""The three forms of ``SensorModel.apply`` timed side by side: the compiled kernels (``sensor_kernels``, what the
model runs where numba is installed), the numpy form with ``warp_mean`` (without numba) and the numpy form with
the textbook blur."""


def _set_form(sensor_module, kernels, name: str, fast) -> None:  # type: ignore[no-untyped-def]
    kernels.ENABLED = name == "compiled"
    sensor_module.warp_mean = _textbook_mean if name == "textbook" else fast


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    import logogeo.sim.sensor as sensor_module
    from logogeo.sim import sensor_kernels as kernels
    from logogeo.sim.sensor import SensorModel, get_profile

    forms = FORMS if kernels.ENABLED else FORMS[1:]
    prof = get_profile("kinect-v1")
    print(f"\nlogogeo.sim.sensor benchmark: {args.frames} frames {args.width}x{args.height} per family, "
          f"{os.cpu_count()} CPUs, {args.repeats} repeats, the forms rotating frame by frame"
          f"{'' if kernels.ENABLED else ' (numba not installed: no compiled form)'}\n")
    print("| family | " + " | ".join(f"apply, {f} (ms/frame)" for f in forms) + " | "
          + " | ".join(f"{f} / {forms[0]}" for f in forms[1:]) + " | equal |")
    print("|---|" + "---:|" * (2 * len(forms) - 1) + "---|")
    fast, enabled = sensor_module.warp_mean, kernels.ENABLED
    for family in ("home", "commercial"):
        cam, frames = _frames(family, args.frames, args.width, args.height)
        models = {f: SensorModel(prof, cam, 10.0) for f in forms}
        times: dict[str, list[float]] = {f: [] for f in forms}
        equal = True
        try:
            for rep in range(args.repeats):
                rngs = {f: np.random.default_rng(rep) for f in forms}
                for m in models.values():
                    m.reset()
                for k, (rgb, depth, T) in enumerate(frames):
                    out = {}
                    for j in range(len(forms)):  # each form first in turn
                        name = forms[(j + k + rep) % len(forms)]
                        _set_form(sensor_module, kernels, name, fast)
                        t0 = time.perf_counter()
                        out[name] = models[name].apply(rgb, depth, T, rngs[name])
                        times[name].append(time.perf_counter() - t0)
                    equal &= all(np.array_equal(a, b) for f in forms[1:] for a, b in zip(out[forms[0]], out[f]))
        finally:
            sensor_module.warp_mean, kernels.ENABLED = fast, enabled  # type: ignore[assignment]
        med = {f: statistics.median(times[f]) for f in forms}
        print(f"| {family} | " + " | ".join(f"{med[f] * 1e3:.2f}" for f in forms) + " | "
              + " | ".join(f"{med[f] / med[forms[0]]:.2f}x" for f in forms[1:]) + f" | {'yes' if equal else 'NO'} |")


if __name__ == "__main__":
    main()
