"""Benchmark: the closed loop one episode at a time against episodes in lockstep batches, on the same episodes.

    python bench/navigate.py [--per-cell 2] [--max-seconds 30] [--batch 8] [--workers 1] [--sensor kinect-v1]

The episodes are the default grid's mix: astar and diffusion, each with oracle and open3d-rgbd, and
logoplanner end to end (no localizer), on the test split (seed 0), ``--per-cell`` episodes per cell
and family (scene 0, pairs 0 .. per-cell - 1, home and commercial). Each is run

1. **serial**: today's loop, :class:`eval.closed_loop.EpisodeRunner` in this process, one episode at a time;
2. **batched**: :func:`eval.batched.run_episodes` with ``--batch`` episodes in lockstep per worker
   (``--workers`` processes; 1: this process), the learned planners' sampling and critic batched.

Both see the same jobs in the same order and the same settings (``--max-seconds`` shortens the 120 s
timeout to keep the run short). The rows are compared with the timing columns left out: the table gives
episodes per second of each and how many episodes differ (outcome, any field). The last line is
``speedup X.XX``: batched episodes per second over serial episodes per second, on this machine and its
load at the time, measured side by side in one run. Before it, the Amdahl bound of the batched loop: the
share of the serial per-step work that batching can share (the learned planners' sampling and critic;
rendering, the sensor model, the localizers, astar, the controller and the physics stay per episode)
and the speedup if that share cost nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))

TIMING = {"wall_s", "ms_per_step", "loc_ms_per_step", "loop_ms_per_step"}
CELLS = (("astar", "oracle"), ("astar", "open3d-rgbd"), ("diffusion", "oracle"), ("diffusion", "open3d-rgbd"),
         ("logoplanner", "none"))


def jobs_of(per_cell: int, cells=CELLS, families=("home", "commercial")) -> list:
    """The benchmark's jobs: every cell on ``per_cell`` episodes per family (test split, seed 0)."""
    from eval.episodes import EpisodeSpec, NavJob

    return [NavJob(p, loc, EpisodeSpec(fam, 0, pair, 0, "test")) for fam in families for pair in range(per_cell)
            for p, loc in cells]


def strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING}


def timings(rows: dict, jobs: list) -> list[str]:
    """Per cell: mean ms per step of planning, localization and the whole step (render and sensor model,
    localizer, planner, controller, world step) over the cell's episodes, weighted by steps."""
    out = ["| cell | steps | plan ms/step | localizer ms/step | step ms (all) |", "|---|---|---|---|---|"]
    for cell in CELLS:
        rs = [rows[j.key] for j in jobs if (j.planner, j.localizer) == cell and "steps" in rows[j.key]]
        n = sum(r["steps"] for r in rs) or 1
        mean = lambda k: sum((r[k] or 0.0) * r["steps"] for r in rs) / n  # noqa: E731
        out.append(f"| {cell[0]} / {cell[1]} | {n} | {mean('ms_per_step'):.1f} | {mean('loc_ms_per_step'):.1f} | "
                   f"{mean('loop_ms_per_step'):.1f} |")
    return out


def run_serial(jobs: list, settings) -> tuple[dict, float]:
    from eval.closed_loop import EpisodeRunner

    runner = EpisodeRunner(sorted({j.planner for j in jobs}), settings)
    t0 = time.perf_counter()
    try:
        rows = {j.key: runner.run(j) for j in jobs}
    finally:
        runner.close()
    return rows, time.perf_counter() - t0


def run_batched(jobs: list, settings, batch: int, workers: int) -> tuple[dict, float]:
    from eval.batched import run_episodes

    rows: dict = {}

    def on_result(job, row):
        rows[job.key] = row

    def on_failure(job, exc):
        rows[job.key] = {"outcome": f"failed: {type(exc).__name__}: {exc}"}

    t0 = time.perf_counter()
    run_episodes(jobs, sorted({j.planner for j in jobs}), settings, {}, None, batch=batch, workers=workers,
                 on_result=on_result, on_failure=on_failure, progress=False)
    return rows, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-cell", type=int, default=2, help="episodes per cell and family")
    ap.add_argument("--max-seconds", type=float, default=30.0, help="episode timeout, simulated seconds")
    ap.add_argument("--batch", type=int, default=8, help="episodes in lockstep per worker")
    ap.add_argument("--workers", type=int, default=1, help="worker processes of the batched run")
    ap.add_argument("--sensor", default="kinect-v1")
    a = ap.parse_args(argv)
    from eval.closed_loop import NavSettings

    settings = NavSettings(max_seconds=a.max_seconds, sensor=a.sensor)
    jobs = jobs_of(a.per_cell)
    serial_t, t_serial = run_serial(jobs, settings)
    batched_t, t_batched = run_batched(jobs, settings, a.batch, a.workers)
    serial = {k: strip(r) for k, r in serial_t.items()}
    batched = {k: strip(r) for k, r in batched_t.items()}
    n = len(jobs)
    outcome = sum(serial[j.key]["outcome"] != batched[j.key]["outcome"] for j in jobs)
    anyfield = sum(serial[j.key] != batched[j.key] for j in jobs)
    steps = sum(serial[j.key]["steps"] for j in jobs)
    print(f"{n} episodes ({len(CELLS)} cells x 2 families x {a.per_cell}), {steps} steps, sensor {a.sensor}, "
          f"timeout {a.max_seconds:g} s, torch threads 1")
    print()
    print("| loop | workers | batch | seconds | episodes/s | steps/s | outcomes differing | rows differing |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| serial (EpisodeRunner) | 1 | 1 | {t_serial:.1f} | {n / t_serial:.3f} | {steps / t_serial:.1f} | - | - |")
    print(f"| batched (BatchedRunner) | {a.workers} | {a.batch} | {t_batched:.1f} | {n / t_batched:.3f} | "
          f"{steps / t_batched:.1f} | {outcome} of {n} | {anyfield} of {n} |")
    for j in jobs:
        if serial[j.key] != batched[j.key]:
            s, b = serial[j.key], batched[j.key]
            diff = sorted(k for k in set(s) | set(b) if s.get(k) != b.get(k))
            print(f"differs: {j.planner}/{j.localizer}/{j.episode.family} p{j.episode.pair}: {s['outcome']} vs "
                  f"{b.get('outcome')} ({', '.join(diff[:6])})")
    print()
    print("Serial, per cell:")
    print("\n".join(timings(serial_t, jobs)))
    print()
    print("Batched, per cell (a batched forward's time shared among its episodes):")
    print("\n".join(timings(batched_t, jobs)))
    # what batching can buy at most: the learned planners' planning is the only work the lockstep batch shares
    # (render, sensor model, localizer, astar, controller and physics stay per episode); their planning
    # context is per episode too, so this bound is generous
    loop = sum(serial_t[j.key]["loop_ms_per_step"] * serial_t[j.key]["steps"] for j in jobs) / 1e3
    learned = sum(serial_t[j.key]["ms_per_step"] * serial_t[j.key]["steps"] for j in jobs
                  if j.planner in ("diffusion", "logoplanner")) / 1e3
    print()
    print(f"Per-step work of the serial run: {loop:.1f} s, of which the learned planners' planning {learned:.1f} s "
          f"({100 * learned / loop:.0f} %). Bound on one worker if batching made that free: "
          f"{loop / max(loop - learned, 1e-9):.2f}x; with {a.workers} worker(s): "
          f"{a.workers * loop / max(loop - learned, 1e-9):.2f}x (Amdahl).")
    print()
    print(f"speedup {t_serial / t_batched:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
