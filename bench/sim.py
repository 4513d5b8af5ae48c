"""Benchmark of the embedded world (logogeo.sim): scene generation and compile, rendering, collisions, planning.

    python bench/sim.py [--scenes 3] [--frames 300] [--width 160 --height 120]

For each family (home, commercial) over ``--scenes`` seeds it times, and prints as a markdown table of
medians (with the targets of the issue):

- generating a scene (``make_scene``: layout, palette, MJCF text) and compiling its MJCF with the robot
  (``mujoco.MjModel.from_xml_string``);
- the occupancy grid (footprints in the robot's band, inflation);
- rendering ``--frames`` frames (single pass RGB + depth, off-screen EGL, 160x120) along an expert
  episode: total seconds and milliseconds per frame;
- a collision query (``World.collides``: pose into qpos, ``mj_kinematics``, ``mj_collision``);
- planning for a start-goal pair 4-10 m apart (``plan_path``: Dijkstra on the cached grid graph, greedy
  shortcut, spline), plus the one-off graph build per grid.

Rendering uses whatever OpenGL EGL finds (llvmpipe on a CPU-only machine). The machine may be shared:
medians over seeds and repetitions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _t(fn, repeats: int = 1) -> list[float]:  # type: ignore[no-untyped-def]
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    args = ap.parse_args()

    import mujoco

    from logogeo.sim import RobotSpec, World, make_scene, navigation_grid, plan_path, sample_episode
    from logogeo.sim.planning import geodesic_from, grid_graph
    from logogeo.sim.world import robot_mjcf

    rows: list[tuple[str, str, float, str, str]] = []
    for family in ("home", "commercial"):
        gen, comp, grid_t, graph_t, plan, coll, render_total, render_frame = [], [], [], [], [], [], [], []
        for seed in range(args.scenes):
            gen += _t(lambda: make_scene(family, seed).mjcf, 3)
            scene = make_scene(family, seed)
            xml = scene.mjcf.replace("    <!-- robot -->\n", robot_mjcf(RobotSpec()))
            comp += _t(lambda: mujoco.MjModel.from_xml_string(xml), 3)

            def build_grid() -> None:
                scene.__dict__.pop("_grids", None)  # drop the scene's cached grids
                navigation_grid(scene)

            grid_t += _t(build_grid, 2)
            grid = navigation_grid(scene)
            graph_t += _t(lambda: (grid._cache.clear(), grid_graph(grid)), 1)
            grid_graph(grid)
            rng = np.random.default_rng(seed)
            free = np.argwhere(grid.free & (grid.clearance > 0.1))
            n_pairs = 0
            while n_pairs < 5:
                iy, ix = free[rng.integers(len(free))]
                s = grid.cell_to_world(np.array([ix, iy]))
                D = geodesic_from(grid, s)
                cand = np.argwhere((D >= 4) & (D <= 10) & grid.free)
                if not len(cand):
                    continue
                gy, gx = cand[rng.integers(len(cand))]
                g = grid.cell_to_world(np.array([gx, gy]))
                plan += _t(lambda: plan_path(grid, s, g), 1)
                n_pairs += 1
            world = World(scene, width=args.width, height=args.height)
            poses = np.concatenate([free[:, ::-1] * grid.resolution + grid.origin + 0.025,
                                    rng.uniform(-3, 3, (len(free), 1))], axis=1)[rng.integers(len(free), size=2000)]
            t0 = time.perf_counter()
            for p in poses:
                world.collides(p)
            coll.append((time.perf_counter() - t0) / len(poses))
            ep = sample_episode(grid, np.random.default_rng(seed))
            traj = ep.poses
            while len(traj) < args.frames:  # long enough: there and back again
                traj = np.concatenate([traj, traj[::-1]])
            traj = traj[: args.frames]
            world.set_pose(traj[0])
            world.render()  # warm-up
            per = []
            t0 = time.perf_counter()
            for p in traj:
                t1 = time.perf_counter()
                world.set_pose(p)
                world.render()
                per.append(time.perf_counter() - t1)
            render_total.append(time.perf_counter() - t0)
            render_frame.append(statistics.median(per))
            world.close()
        med = statistics.median
        rows += [
            (family, "scene generation (make_scene + MJCF text)", med(gen) * 1e3, "ms", ""),
            (family, "scene compile (MjModel.from_xml_string)", med(comp) * 1e3, "ms", "<= 50 ms"),
            (family, "occupancy grid (footprints + inflation)", med(grid_t) * 1e3, "ms", ""),
            (family, "grid graph build (once per grid)", med(graph_t) * 1e3, "ms", ""),
            (family, "plan_path, 4-10 m pair", med(plan) * 1e3, "ms", "<= 50 ms"),
            (family, "collision query (World.collides)", med(coll) * 1e6, "us", "<= 50 us"),
            (family, f"render {args.frames} frames {args.width}x{args.height} (total)", med(render_total), "s",
             "<= 5 s"),
            (family, "render one frame, RGB + depth (median)", med(render_frame) * 1e3, "ms", "<= 10 ms"),
        ]
    gl = "?"
    try:
        from OpenGL import GL

        w = World(make_scene("home", 0), width=16, height=12)
        w._gl.make_current()  # type: ignore[union-attr]
        gl = GL.glGetString(GL.GL_RENDERER).decode()
        w.close()
    except Exception:  # pragma: no cover
        pass
    print(f"\nlogogeo.sim benchmark: {args.scenes} scenes per family, {os.cpu_count()} CPUs, OpenGL: {gl}, "
          f"mujoco {mujoco.__version__}\n")
    print("| family | what | median | unit | target |")
    print("|---|---|---:|---|---|")
    for fam, what, val, unit, target in rows:
        print(f"| {fam} | {what} | {val:.3g} | {unit} | {target} |")


if __name__ == "__main__":
    main()
