"""Benchmark: one planning step of the learned planners (median milliseconds) on frames of the embedded world.

    python bench/learned_planners.py [--planners diffusion logoplanner] [--frames 40] [--repeats 2]

For each family, the first held-out episode of ``logogeo navigate`` (seed 0) is rendered along its expert
trajectory; every frame, with the oracle's estimate, goes to ``planner.plan`` in order, and each call
is timed (16 samples, DDIM with the checkpoint's 10 steps, the critic over all 16). The breakdown
columns time the parts of the same calls: the encoder (diffusion: bird's-eye geometry tokens + context;
logoplanner: the backbone over the 4-frame window + context), the DDIM sampling and the critic.
Single thread (torch and BLAS), the first call of each run is a warm-up and not counted. Prints a
markdown table of medians.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))


def _bench_planners():
    """bench/planners.py as a module (its episode frames and its timing loop)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_planners", Path(__file__).with_name("planners.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Timer:
    """Wraps a callable and records the duration of each call (milliseconds)."""

    def __init__(self, fn):
        self.fn, self.ms = fn, []

    def __call__(self, *a, **k):
        t0 = time.perf_counter()
        out = self.fn(*a, **k)
        self.ms.append((time.perf_counter() - t0) * 1e3)
        return out


def main(argv: list[str] | None = None) -> str:
    import torch

    import planners
    from eval.results import markdown_table

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planners", nargs="+", default=["diffusion", "logoplanner"])
    ap.add_argument("--families", nargs="+", default=["home", "commercial"])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    bench = _bench_planners()
    rows = []
    for fam in args.families:
        # the first frames in a row of bench/planners.py's episode, with oracle estimates
        frames, ests, cam, mount, goal = bench._frames(fam, args.frames, consecutive=True)
        for name in args.planners:
            p = planners.create(name, threads=1)
            head = p.model.head
            enc = _Timer(p.model.context)
            smp = _Timer(head.sample)
            crt = _Timer(head.score)
            p.model.context, head.sample, head.score = enc, smp, crt
            bbt = None
            if name == "logoplanner":
                bbt = _Timer(p._features)
                p._features = bbt
            timers = (enc, smp, crt) + ((bbt,) if bbt else ())

            def mark_warm_up(timers: tuple[_Timer, ...] = timers) -> None:
                for t in timers:
                    t.ms.append(np.nan)  # marks the warm-up call

            ms = bench._plan_ms(p, frames, ests, cam, mount, goal, args.repeats, on_reset=mark_warm_up)

            def med(t: _Timer | None) -> float | None:
                if t is None:
                    return None
                v = np.asarray(t.ms, float)
                return float(np.nanmedian(v)) if np.isfinite(v).any() else None

            hc = head.cfg
            rows.append({"planner": name, "family": fam, "calls": len(ms), "samples": p.config.samples,
                         "steps": p.config.sample_steps or hc.sample_steps, "median": float(np.median(ms)),
                         "p10": float(np.percentile(ms, 10)), "p90": float(np.percentile(ms, 90)),
                         "backbone": med(bbt), "context": med(enc), "sampling": med(smp), "critic": med(crt),
                         "bar": "yes" if float(np.median(ms)) <= 50.0 else "no"})
    table = markdown_table(rows, [("planner", "planner", ""), ("family", "family", ""), ("calls", "calls", "d"),
                                  ("samples", "samples", "d"), ("steps", "DDIM steps", "d"),
                                  ("median", "plan median ms", ".1f"), ("p10", "p10 ms", ".1f"),
                                  ("p90", "p90 ms", ".1f"), ("backbone", "backbone ms", ".1f"),
                                  ("context", "context ms", ".1f"), ("sampling", "sampling ms", ".1f"),
                                  ("critic", "critic ms", ".1f"), ("bar", "<= 50 ms", "")])
    print(table)
    return table


if __name__ == "__main__":
    main()
