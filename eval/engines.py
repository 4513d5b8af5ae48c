"""Where experiment jobs run: in this process, a local process pool, or a Ray cluster.

Each engine is a generator of ``(job, result, exception)`` triples in completion order, so the
caller writes each result as it arrives (and a failure is reported without stopping the grid).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

import typer

__all__ = ["process_pool", "import_ray"]

J = TypeVar("J")


def process_pool(fn: Callable[[J], Any], jobs: Iterable[J], workers: int,
                 initializer: Callable[..., None] | None = None,
                 initargs: tuple[Any, ...] = ()) -> Iterator[tuple[J, Any, BaseException | None]]:
    """Run ``fn(job)`` for every job in ``workers`` spawned processes (spawn: MuJoCo's EGL
    contexts and Open3D's threads do not survive a fork)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=initializer, initargs=initargs) as pool:
        futures = {pool.submit(fn, j): j for j in jobs}
        for fut in as_completed(futures):
            j = futures[fut]
            try:
                yield j, fut.result(), None
            except Exception as exc:  # the failure is reported, the grid goes on
                yield j, None, exc


def import_ray() -> Any:
    """The ``ray`` module, or a clear error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise typer.BadParameter("--engine ray needs Ray, which is not installed: pip install ray "
                                 "(or pip install 'logogeo[ray]'); or use --engine local") from None
    return ray
