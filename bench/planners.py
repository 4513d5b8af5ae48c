"""Benchmark: one planning step of each planner (median milliseconds), on frames of the embedded world.

    python bench/planners.py [--planners astar] [--frames 60] [--families home commercial] [--repeats 3]

For each family, one held-out scene and episode of ``logogeo navigate`` (seed 0) is rendered along its
expert trajectory; every frame, with the oracle's estimate, goes to ``planner.plan`` in order (so the
map fusion sees a real history), and each call is timed. The table shows the median, 10th and 90th
percentile over all calls and repeats, with the grid size. Single thread (OMP/MKL/OPENBLAS = 1, set
before numpy is imported); the first call of each run is a warm-up and not counted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))


def _frames(family: str, n: int, consecutive: bool = False) -> tuple[list, list, object, object, np.ndarray]:
    """Rendered frames and oracle estimates along the expert path of the benchmark's first episode:
    ``n`` frames spread over the path, or the first ``n`` in a row (``consecutive``: the learned
    planners' windows then see real motion)."""
    import localizers
    from eval.navigate import EpisodeSpec, make_episode
    from logogeo.io import RGBDFrame
    from logogeo.sim import World

    spec = EpisodeSpec(family, 0, 0, 0)
    scene, ep, mount = make_episode(spec)
    world = World(scene, mount=mount)
    loc = localizers.create("oracle")
    loc.reset(world.camera, mount)
    frames, ests = [], []
    m = min(n, len(ep.poses))
    idx = np.arange(m) if consecutive else np.linspace(0, len(ep.poses) - 1, m).round().astype(int)
    for k, i in enumerate(idx):
        world.set_pose(ep.poses[i])
        rgb, depth = world.render()
        f = RGBDFrame(timestamp=0.1 * k, rgb=rgb, depth=depth, camera=world.camera, T_world_cam=world.T_world_cam,
                      index=k)
        frames.append(f)
        ests.append(loc.update(f))
    world.close()
    return frames, ests, world.camera, mount, ep.to_start_frame(ep.goal)


def _plan_ms(planner, frames: list, ests: list, camera, mount, goal: np.ndarray, repeats: int,
             on_reset: Callable[[], None] | None = None) -> list[float]:
    """Milliseconds of each ``planner.plan`` call, the frames in order, over ``repeats`` runs (each after
    ``planner.reset`` and then ``on_reset``); the first call of each run is a warm-up and not counted."""
    ms: list[float] = []
    for _ in range(repeats):
        planner.reset(camera, mount, goal)
        if on_reset is not None:
            on_reset()
        for k, (f, e) in enumerate(zip(frames, ests, strict=True)):
            t0 = time.perf_counter()
            planner.plan(f, e)
            if k:
                ms.append((time.perf_counter() - t0) * 1e3)
    return ms


def main(argv: list[str] | None = None) -> str:
    import planners
    from eval.results import markdown_table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", nargs="+", default=["astar"])
    ap.add_argument("--families", nargs="+", default=["home", "commercial"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    rows = []
    for fam in args.families:
        frames, ests, cam, mount, goal = _frames(fam, args.frames)
        for name in args.planners:
            p = planners.create(name)
            ms = _plan_ms(p, frames, ests, cam, mount, goal, args.repeats)
            n = getattr(p, "n", None)
            rows.append({"planner": name, "family": fam, "calls": len(ms), "median": float(np.median(ms)),
                         "p10": float(np.percentile(ms, 10)), "p90": float(np.percentile(ms, 90)),
                         "grid": f"{n}x{n}" if n else "–", "hz": 1e3 / float(np.median(ms))})
    table = markdown_table(rows, [("planner", "planner", ""), ("family", "family", ""), ("grid", "grid", ""),
                                  ("calls", "calls", "d"), ("median", "median ms", ".1f"), ("p10", "p10 ms", ".1f"),
                                  ("p90", "p90 ms", ".1f"), ("hz", "Hz (median)", ".0f")])
    print(table)
    return table


if __name__ == "__main__":
    main()
