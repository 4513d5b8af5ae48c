"""Benchmark: batched SE3 operations, logogeo vs a numpy 4x4 baseline and peer libraries.

    python bench/geometry.py [--n 1000000 1000] [--repeats 5] [--skip-peers] [--layout]

Single thread throughout (OMP/MKL/OPENBLAS threads = 1 and ``torch.set_num_threads(1)``, set
before numpy or torch is imported). Every implementation of one operation is timed in the same
run, round-robin (so load from other processes on a shared machine hits them alike), after one
warm-up call; the table shows medians in milliseconds and ratios of medians. float64 throughout.

Implementations (whatever is importable):
- ``logogeo`` (numpy arrays) and ``logogeo[torch]`` (CPU tensors, no autograd);
- ``numpy 4x4``: plain ``np.matmul`` of ``(N, 4, 4)`` matrices for compose (the baseline the
  targets refer to), ``R^T`` / ``-R^T t`` for inverse, ``R @ p + t`` for act;
- ``pypose`` (``LieTensor`` SE3: ``*``, ``Inv``, ``Act``, ``se3.Exp``, ``Log``);
- ``pytransform3d`` (``trajectories.concat_many_to_many``, ``invert_transforms``,
  ``batch_dq_prod_vector`` on dual quaternions, ``transforms_from_exponential_coordinates``,
  ``exponential_coordinates_from_transforms``);
- ``jaxlie`` when installed (jitted on CPU).

The last table comes from ``bench/unproject_rows.py`` (depth-image unprojection vs Open3D) when
that module is present.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402

_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(_ROOT))
sys.path.insert(0, str(_ROOT / "bench"))

from unproject_rows import _times_ms  # noqa: E402  (the bench folder is on sys.path)

from logogeo.lie import SE3  # noqa: E402

OPS = ("compose", "inverse", "act", "exp", "log")
BASELINE = "numpy 4x4"


def _time(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time (ms) per function, interleaved round-robin after one warm-up each."""
    return {k: median for k, (median, _) in _times_ms(fns, repeats).items()}


def _implementations(n: int, skip_peers: bool) -> tuple[dict[str, dict[str, Callable[[], object]]], list[str]]:
    """``{op: {impl: fn}}`` on the same random poses, and notes on what was skipped."""
    rng = np.random.default_rng(0)
    a = SE3.sample_uniform(rng, n)
    b = SE3.sample_uniform(rng, n)
    xi = np.concatenate([rng.normal(size=(n, 3)), rng.uniform(-1, 1, size=(n, 3))], axis=-1)
    pts = rng.normal(size=(n, 3))
    Ma, Mb = a.as_matrix(), b.as_matrix()
    Ra, ta = np.ascontiguousarray(Ma[:, :3, :3]), np.ascontiguousarray(Ma[:, :3, 3])
    notes: list[str] = []
    ops: dict[str, dict[str, Callable[[], object]]] = {op: {} for op in OPS}

    ops["compose"]["logogeo"] = lambda: a @ b
    ops["inverse"]["logogeo"] = lambda: a.inverse()
    ops["act"]["logogeo"] = lambda: a @ pts
    ops["exp"]["logogeo"] = lambda: SE3.exp(xi)
    ops["log"]["logogeo"] = lambda: a.log()

    def np_inverse() -> np.ndarray:
        Rt = np.swapaxes(Ra, -1, -2)
        out = np.zeros_like(Ma)
        out[:, :3, :3] = Rt
        out[:, :3, 3] = -(Rt @ ta[..., None])[..., 0]
        out[:, 3, 3] = 1.0
        return out

    ops["compose"][BASELINE] = lambda: Ma @ Mb
    ops["inverse"][BASELINE] = np_inverse
    ops["act"][BASELINE] = lambda: (Ra @ pts[..., None])[..., 0] + ta

    try:
        import torch

        torch.set_num_threads(1)
        at, bt = SE3(torch.from_numpy(np.array(a.parameters))), SE3(torch.from_numpy(np.array(b.parameters)))
        xit, pt = torch.from_numpy(xi), torch.from_numpy(pts)

        def nograd(f: Callable[[], object]) -> Callable[[], object]:
            def g() -> object:
                with torch.no_grad():
                    return f()

            return g

        ops["compose"]["logogeo[torch]"] = nograd(lambda: at @ bt)
        ops["inverse"]["logogeo[torch]"] = nograd(lambda: at.inverse())
        ops["act"]["logogeo[torch]"] = nograd(lambda: at @ pt)
        ops["exp"]["logogeo[torch]"] = nograd(lambda: SE3.exp(xit))
        ops["log"]["logogeo[torch]"] = nograd(lambda: at.log())
    except ImportError:
        torch = None  # type: ignore[assignment]
        notes.append("torch not installed: no logogeo[torch] or pypose columns")

    if skip_peers:
        return ops, notes

    if torch is not None:
        try:
            import pypose as pp

            # pypose stores SE3 as (tx, ty, tz, qx, qy, qz, qw)
            def to_pp(g: SE3) -> object:
                return pp.SE3(torch.from_numpy(np.concatenate([g.translation, g.quat_xyzw], axis=-1)))

            A, B = to_pp(a), to_pp(b)
            X = pp.se3(torch.from_numpy(xi))
            ops["compose"]["pypose"] = nograd(lambda: A * B)
            ops["inverse"]["pypose"] = nograd(lambda: A.Inv())
            ops["act"]["pypose"] = nograd(lambda: A.Act(pt))
            ops["exp"]["pypose"] = nograd(lambda: X.Exp())
            ops["log"]["pypose"] = nograd(lambda: A.Log())
        except ImportError:
            notes.append("pypose not installed")

    try:
        import warnings

        warnings.filterwarnings("ignore")
        import pytransform3d.trajectories as ptr

        dq = ptr.dual_quaternions_from_transforms(Ma)
        S = np.concatenate([xi[:, 3:], xi[:, :3]], axis=-1)  # pytransform3d orders (omega, v)
        ops["compose"]["pytransform3d"] = lambda: ptr.concat_many_to_many(Ma, Mb)
        ops["inverse"]["pytransform3d"] = lambda: ptr.invert_transforms(Ma)
        ops["act"]["pytransform3d"] = lambda: ptr.batch_dq_prod_vector(dq, pts)
        ops["exp"]["pytransform3d"] = lambda: ptr.transforms_from_exponential_coordinates(S)
        ops["log"]["pytransform3d"] = lambda: ptr.exponential_coordinates_from_transforms(Ma)
    except ImportError:
        notes.append("pytransform3d not installed")

    try:
        import jax
        import jax.numpy as jnp
        import jaxlie

        jax.config.update("jax_enable_x64", True)
        Ja = jaxlie.SE3(jnp.asarray(a.parameters))
        Jb = jaxlie.SE3(jnp.asarray(b.parameters))
        Jx, Jp = jnp.asarray(xi), jnp.asarray(pts)
        jc = jax.jit(lambda u, v: (u @ v).wxyz_xyz)
        ji = jax.jit(lambda u: u.inverse().wxyz_xyz)
        ja = jax.jit(lambda u, p: jax.vmap(lambda g, q: g @ q)(u, p))
        je = jax.jit(lambda x: jaxlie.SE3.exp(x).wxyz_xyz)
        jl = jax.jit(lambda u: u.log())
        ops["compose"]["jaxlie"] = lambda: jc(Ja, Jb).block_until_ready()
        ops["inverse"]["jaxlie"] = lambda: ji(Ja).block_until_ready()
        ops["act"]["jaxlie"] = lambda: ja(Ja, Jp).block_until_ready()
        ops["exp"]["jaxlie"] = lambda: je(Jx).block_until_ready()
        ops["log"]["jaxlie"] = lambda: jl(Ja).block_until_ready()
    except ImportError:
        notes.append("jaxlie not installed: no jaxlie column")
    return ops, notes


PEERS = ("pypose", "pytransform3d", "jaxlie")


def run(ns: list[int], repeats: int, skip_peers: bool) -> str:
    lines: list[str] = []
    all_notes: list[str] = []
    for n in ns:
        ops, notes = _implementations(n, skip_peers)
        all_notes += [x for x in notes if x not in all_notes]
        results = {op: _time(fns, repeats) for op, fns in ops.items()}
        impls = [i for i in ("logogeo", "logogeo[torch]", BASELINE, *PEERS) if any(i in r for r in results.values())]
        base = results["compose"][BASELINE]
        lines.append(f"\n### N = {n:,} SE3 poses (median of {repeats}, ms; single thread, float64)\n")
        lines.append("| op | " + " | ".join(impls) + " | logogeo / 4x4 compose | logogeo / best peer |")
        lines.append("|---" * (len(impls) + 3) + "|")
        for op in OPS:
            r = results[op]
            cells = [f"{r[i]:.3g}" if i in r else "–" for i in impls]
            peers = [r[p] for p in PEERS if p in r]
            best = f"{r['logogeo'] / min(peers):.2f}" if peers else "–"
            lines.append(f"| {op} | " + " | ".join(cells) + f" | {r['logogeo'] / base:.2f} | {best} |")
    try:
        from unproject_rows import rows as unproject_rows

        urows = unproject_rows(repeats)
        lines.append(f"\n### Depth unprojection (from bench/unproject_rows.py, median of {repeats}, ms)\n")
        lines.append("| op | impl | median ms | ratio vs Open3D |")
        lines.append("|---|---|---|---|")
        for row in urows:
            ratio = row.get("ratio_vs_open3d")
            lines.append(f"| {row.get('op', '')} | {row.get('impl', '')} | {row.get('median_ms', float('nan')):.3g} | "
                         f"{'–' if ratio is None else f'{ratio:.2f}'} |")
    except ImportError as exc:
        all_notes.append(f"bench/unproject_rows.py not importable ({exc}): no unprojection rows")
    if all_notes:
        lines.append("\nNotes: " + "; ".join(all_notes) + ".")
    return "\n".join(lines)


def layout_study(n: int, repeats: int) -> str:
    """Why the storage is component-first and the numpy kernels are blocked: the same logogeo
    kernels (SO3 quaternion product, SE3 compose, SE3 log) run on three layouts."""
    import logogeo.lie._base as base
    from logogeo.lie import SO3

    rng = np.random.default_rng(0)
    a, b = SE3.sample_uniform(rng, n), SE3.sample_uniform(rng, n)
    last_a, last_b = np.ascontiguousarray(a.parameters), np.ascontiguousarray(b.parameters)  # (N, 7)
    first_a, first_b = a._data, b._data  # (7, N)

    def on_last(kernel: Callable[..., list], *arrays: np.ndarray) -> np.ndarray:
        return np.stack(kernel(np, *[[x[:, i] for i in range(x.shape[1])] for x in arrays]), axis=-1)

    def on_first(kernel: Callable[..., list], *arrays: np.ndarray) -> np.ndarray:
        return np.stack(kernel(np, *[list(x) for x in arrays]), axis=0)

    def blocked(kernel: Callable[..., list], n_out: int, first_out: bool, *arrays: np.ndarray) -> np.ndarray:
        return base.run_kernel(np, lambda *c: kernel(np, *c), [(x, True) for x in arrays], n_out, first_out)

    cases = {
        "SO3 quaternion product": (SO3._k_compose, 4, True, 4),
        "SE3 compose": (SE3._k_compose, 7, True, 7),
        "SE3 log": (SE3._k_log, 6, False, 7),
    }
    lines = [f"\n### Storage layout study, N = {n:,} (median of {repeats}, ms)\n",
             f"| kernel | (N, P) batch-last | (P, N) component-first | (P, N) blocked by {base.CHUNK:d} |",
             "|---|---|---|---|"]
    for name, (kernel, n_out, first_out, p) in cases.items():
        two = kernel.__name__ == "_k_compose"
        la = [last_a[:, :p]] + ([last_b[:, :p]] if two else [])
        fa = [first_a[:p]] + ([first_b[:p]] if two else [])
        la = [np.ascontiguousarray(x) for x in la]
        fa = [np.ascontiguousarray(x) for x in fa]
        t = _time(
            {
                "last": lambda: on_last(kernel, *la),
                "first": lambda: on_first(kernel, *fa),
                "blocked": lambda: blocked(kernel, n_out, first_out, *fa),
            },
            repeats,
        )
        lines.append(f"| {name} | {t['last']:.3g} | {t['first']:.3g} | {t['blocked']:.3g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1_000_000, 1_000], help="batch sizes")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-peers", action="store_true", help="only logogeo and the numpy baseline")
    parser.add_argument("--layout", action="store_true", help="also print the storage layout study")
    args = parser.parse_args(argv)
    import platform

    print(f"bench/geometry.py  numpy {np.__version__}  python {platform.python_version()}  "
          f"{platform.processor() or platform.machine()}")
    print(run(args.n, args.repeats, args.skip_peers))
    if args.layout:
        print(layout_study(max(args.n), args.repeats))


if __name__ == "__main__":
    main()
