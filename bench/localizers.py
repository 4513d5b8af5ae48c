"""Benchmark the localizers: per-frame cost (and, with ``--ate``, accuracy) as markdown tables.

Usage (from the repository root)::

    .venv/bin/python bench/localizers.py                        # cost on 7-Scenes 160x120 and 640x480
    .venv/bin/python bench/localizers.py --frames 60 --sizes 160x120
    .venv/bin/python bench/localizers.py --ate --frames 500 --sizes 640x480   # ATE on 0-299 and 0-499
    .venv/bin/python bench/localizers.py --only "open3d-rgbd:method=hybrid" "kiss-icp:voxel_size=0.06"
    .venv/bin/python bench/localizers.py --sequence PATH        # any sequence read_sequence opens
    .venv/bin/python bench/localizers.py --sim                  # also an embedded (logogeo.sim) sequence
    .venv/bin/python bench/localizers.py --ranges 0:250,250:500,0:500 --sizes 640x480 --only open3d-rgbd pose-graph

On 7-Scenes each localizer runs with the sequence's platform defaults merged under its spec
(``Config.platform_defaults`` for ``seq.meta["platform"]``, hand-held: as ``logogeo drift`` does
without ``--config``), so a bare ``open3d-rgbd`` is the hand-held default; ``--class-defaults``
turns that off. ``--ranges a:b,...`` runs each localizer afresh on each frame range (frame ``a``
is its first frame) and reports the ATE of each range; the cost columns are those of the first range.

A localizer is given as ``name[:key=value,...]``; for the pose graph ``fe.key=value`` goes into
``front_end_config``. Columns: median milliseconds per frame (``Estimate.seconds``, reading the
images excluded), the mean, the median CPU time (``time.process_time``, all threads: less
sensitive to a loaded machine than wall time), the real-time factor at 10 Hz (``100 ms / median``), LOST
frames and, with
``--ate``, the ATE RMSE (SE3 Umeyama alignment, ``logogeo.metrics.ate``) of the online estimates
over frames 0-299 and over all frames, and for the pose graph also of its final smoothed
trajectory. 7-Scenes is resolved as ``../shared/data/7scenes_500`` (``LOGOGEO_SHARED_DATA``
overrides ``../shared/data``); it is a hand-held camera, so localizers run without a mount
(``estimate_mount=False``) there.
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import localizers  # noqa: E402

DEFAULT_SPECS = [
    "oracle",
    "open3d-rgbd",  # the platform default (on 7-Scenes: hand-held, frame to frame)
    "dead-reckoning",
    "open3d-rgbd:method=intensity",
    "open3d-rgbd:method=hybrid",
    "open3d-rgbd:method=hybrid,keyframe_translation=0,keyframe_rotation=0",
    "open3d-rgbd:method=point-to-plane",
    "open3d-rgbd:method=legacy-color",
    "open3d-rgbd:method=legacy-hybrid",
    "kiss-icp",
    "pose-graph:front_end=kiss-icp",
    "pose-graph",
]


def shared_data() -> Path:
    env = os.environ.get("LOGOGEO_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    name, _, rest = spec.partition(":")
    cfg: dict[str, Any] = {}
    fe: dict[str, Any] = {}
    items, depth, cur = [], 0, ""
    for ch in rest:  # split on commas outside brackets: "iterations=(6,3,2),depth_max=4"
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    items.append(cur)
    for item in filter(None, items):
        k, _, v = item.partition("=")
        try:
            val = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            val = v
        (fe if k.startswith("fe.") else cfg)[k.removeprefix("fe.")] = val
    if fe:
        cfg["front_end_config"] = fe
    return name, cfg


def downscale(frame: Any, factor: int, camera: Any) -> Any:
    """A frame ``factor`` times smaller: block-mean colour, depth sampled at block centres."""
    import dataclasses

    if factor == 1:
        return frame
    h, w = frame.rgb.shape[:2]
    H, W = h // factor, w // factor
    rgb = frame.rgb[: H * factor, : W * factor].reshape(H, factor, W, factor, 3).mean(axis=(1, 3))
    o = factor // 2
    depth = np.ascontiguousarray(frame.depth[o::factor, o::factor][:H, :W])
    return dataclasses.replace(frame, rgb=np.round(rgb).astype(np.uint8), depth=depth, camera=camera)


def with_platform(name: str, cfg: dict[str, Any], platform: str | None) -> dict[str, Any]:
    """``cfg`` over the platform defaults of ``name`` (a dict option is merged key by key)."""
    out = localizers.config_class(name).platform_defaults(platform, cfg)
    for k, v in cfg.items():
        out[k] = {**out[k], **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def run(spec: str, seq: Any, n: int, factor: int, mount: Any, estimate_mount: bool,
        platform: str | None = None, start: int = 0) -> dict[str, Any]:
    name, cfg = parse_spec(spec)
    cfg = with_platform(name, cfg, platform)
    if not estimate_mount and name != "implicit":  # the implicit one reads its mount off its camera head
        cfg.setdefault("estimate_mount", False)
    loc = localizers.create(name, **cfg)
    cam = seq.camera if factor == 1 else seq.camera.resized(seq.camera.width // factor, seq.camera.height // factor)
    loc.reset(cam, mount)
    secs, cpu, est, gt, lost = [], [], [], [], 0
    for i in range(start, start + n):
        f = downscale(seq[i], factor, cam)
        c0 = time.process_time()
        e = localizers.feed(loc, f)  # ground truth reaches only the oracle, as in the studies
        cpu.append(time.process_time() - c0)
        secs.append(e.seconds)
        est.append(e.T_world_cam)
        gt.append(f.T_world_cam)
        lost += e.status is localizers.Status.LOST
    out = {"spec": spec, "ms": 1000 * float(np.median(secs)), "mean_ms": 1000 * float(np.mean(secs)),
           "cpu_ms": 1000 * float(np.median(cpu)),
           "lost": lost, "n": n, "est": est, "gt": gt}
    if hasattr(loc, "trajectory"):
        out["smoothed"] = list(loc.trajectory())
        out["loops"] = len(getattr(loc, "loops", ()))  # a smoother of its warm-up only (implicit) closes no loops
    return out


def ate(gt: list, est: list, n: int) -> float:
    from logogeo import metrics
    from logogeo.lie import SE3
    from logogeo.trajectory import Trajectory

    pairs = [(g, e) for g, e in zip(gt[:n], est[:n]) if g is not None]
    if len(pairs) < 3:
        return float("nan")
    t = np.arange(len(pairs), dtype=float)
    ref = Trajectory(t, SE3.stack([p[0] for p in pairs]))
    es = Trajectory(t, SE3.stack([p[1] for p in pairs]))
    return float(metrics.ate(ref, es).rmse)


def drift(gt: list, est: list) -> float:
    from logogeo import metrics
    from logogeo.lie import SE3
    from logogeo.trajectory import Trajectory

    t = np.arange(len(gt), dtype=float)
    try:
        return float(metrics.drift(Trajectory(t, SE3.stack(gt)), Trajectory(t, SE3.stack(est))).trans_pct)
    except Exception:  # too short a path for 1 m segments
        return float("nan")


def sim_sequence(tmp: Path) -> tuple[Any, str]:
    from logogeo.io import read_sequence
    from logogeo.sim import generate

    generate(tmp, family="home", scenes=1, episodes=1, seed=1, loop=True, max_frames=600, previews=False,
             progress=False)
    dirs = sorted(p.parent for p in tmp.rglob("logogeo.json"))
    if not dirs:
        raise RuntimeError(f"logogeo.sim.generate wrote no sequence under {tmp}")
    return read_sequence(dirs[0]), dirs[0].name


def range_table(title: str, specs: list[str], runs: dict[str, list[dict[str, Any]]],
                ranges: list[tuple[int, int]], hz: float) -> str:
    """One row per spec: cost of its first range, then the ATE of each range (run afresh)."""
    cols = " | ".join(f"ATE {a}-{b - 1} (m)" for a, b in ranges)
    head = f"| localizer | median ms/frame | median CPU ms | real-time x at {hz:g} Hz (CPU) | LOST | {cols} |"
    lines = [f"### {title}", "", head,
             "|---|---:|---:|---:|---:|" + "---:|" * len(ranges)]
    for spec in specs:
        rs = runs[spec]
        if any("error" in r for r in rs):
            lines.append(f"| `{spec}` | failed: {next(r['error'] for r in rs if 'error' in r)} |")
            continue
        key = "smoothed" if "smoothed" in rs[0] else "est"
        a = " | ".join(f"{ate(r['gt'], r[key], r['n']):.4f}" for r in rs)
        r0 = rs[0]
        rt = 1000.0 / hz / max(r0["cpu_ms"], 1e-6)
        lines.append(f"| `{spec}` | {r0['ms']:.1f} | {r0['cpu_ms']:.1f} | {rt:.1f} | "
                     f"{sum(r['lost'] for r in rs)}/{sum(r['n'] for r in rs)} | {a} |")
    lines.append("")
    lines.append("(ATE of the pose graph: its final smoothed trajectory, as `logogeo drift` reports it.)")
    return "\n".join(lines)


def table(title: str, rows: list[dict[str, Any]], with_ate: bool, hz: float, with_drift: bool = False) -> str:
    head = f"| localizer | median ms/frame | mean ms | median CPU ms | real-time x at {hz:g} Hz | LOST |"
    sep = "|---|---:|---:|---:|---:|---:|"
    if with_ate:
        head += " ATE 0-299 (m) | ATE all (m) | smoothed ATE all (m) |"
        sep += "---:|---:|---:|"
    if with_drift:
        head += " drift (%) |"
        sep += "---:|"
    lines = [f"### {title}", "", head, sep]
    for r in rows:
        if "error" in r:
            lines.append(f"| `{r['spec']}` | failed: {r['error']} |")
            continue
        line = (f"| `{r['spec']}` | {r['ms']:.1f} | {r['mean_ms']:.1f} | {r['cpu_ms']:.1f} | "
                f"{1000.0 / hz / max(r['ms'], 1e-6):.1f} | {r['lost']}/{r['n']} |")
        if with_ate:
            sm = f"{ate(r['gt'], r['smoothed'], r['n']):.4f} ({r['loops']} loops)" if "smoothed" in r else ""
            a300 = ate(r["gt"], r["est"], min(300, r["n"]))
            line += f" {a300:.4f} | {ate(r['gt'], r['est'], r['n']):.4f} | {sm} |"
        if with_drift:
            line += f" {drift(r['gt'], r['est']):.2f} |"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=60, help="frames per run (7-Scenes has 500)")
    p.add_argument("--sizes", default="160x120,640x480", help="7-Scenes sizes (640x480 divided by an integer)")
    p.add_argument("--only", nargs="*", help="localizer specs (default: all, see DEFAULT_SPECS)")
    p.add_argument("--ate", action="store_true", help="also report ATE (0-299, all)")
    p.add_argument("--sequence", help="benchmark this sequence instead of 7-Scenes")
    p.add_argument("--sim", action="store_true", help="also an embedded logogeo.sim sequence (generated)")
    p.add_argument("--hz", type=float, default=10.0, help="rate for the real-time factor")
    p.add_argument("--ranges", help="7-Scenes frame ranges a:b,... each run afresh (ATE per range)")
    p.add_argument("--class-defaults", action="store_true", help="ignore the sequence's platform defaults")
    args = p.parse_args(argv)
    specs = args.only or DEFAULT_SPECS
    print(f"available localizers: {', '.join(localizers.available())}\n")

    if args.sequence:
        from logogeo.io import read_sequence

        seq = read_sequence(args.sequence)
        n = min(args.frames, len(seq))
        rows = [_safe(run, s, seq, n, 1, seq.mount, True) for s in specs]
        print(table(f"{seq.name} {seq.camera.width}x{seq.camera.height}, {n} frames, mount "
                    f"{'given' if seq.mount is not None else 'estimated'}", rows, True, args.hz, True))
    else:
        root = shared_data() / "7scenes_500"
        if not root.is_dir():
            print(f"7-Scenes not found at {root} (set LOGOGEO_SHARED_DATA): skipped")
        else:
            from logogeo.io import read_sequence

            seq = read_sequence(root)
            platform = None if args.class_defaults else seq.meta.get("platform")
            n = min(args.frames, len(seq))
            for size in args.sizes.split(","):
                w, h = map(int, size.lower().split("x"))
                factor = seq.camera.width // w
                if args.ranges:
                    ranges = [tuple(int(x) for x in r.split(":")) for r in args.ranges.split(",")]
                    runs = {s: [_safe(run, s, seq, b - a, factor, None, False, platform, a) for a, b in ranges]
                            for s in specs}
                    print(range_table(f"7-Scenes {w}x{h}, {platform or 'class'} defaults, runs on frames "
                                      + ", ".join(f"{a}-{b - 1}" for a, b in ranges), specs, runs, ranges, args.hz))
                    print()
                    continue
                rows = [_safe(run, s, seq, n, factor, None, False, platform) for s in specs]
                print(table(f"7-Scenes {w}x{h}, frames 0-{n - 1}, no mount, {platform or 'class'} defaults",
                            rows, args.ate, args.hz))
                print()
    if args.sim:
        try:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                seq, name = sim_sequence(Path(tmp))
                print(f"(generated {name}: {len(seq)} frames in {time.perf_counter() - t0:.0f} s)")
                n = min(args.frames, len(seq)) if args.frames else len(seq)
                rows = [_safe(run, s, seq, n, 1, seq.mount, True) for s in specs]
                print(table(f"embedded {name} {seq.camera.width}x{seq.camera.height}, {n} frames, mount given",
                            rows, True, args.hz, True))
        except Exception as exc:  # mujoco missing, generator changed...
            print(f"embedded sequence skipped: {type(exc).__name__}: {exc}")
    return 0


def _safe(fn: Any, spec: str, *a: Any) -> dict[str, Any]:
    try:
        return fn(spec, *a)
    except Exception as exc:
        return {"spec": spec, "error": f"{type(exc).__name__}: {exc}"}


if __name__ == "__main__":
    raise SystemExit(main())
