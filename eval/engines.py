"""Where experiment jobs run: in this process, a local pool of spawned processes, or Ray.

:func:`run_jobs` is the one loop behind ``logogeo drift`` and ``logogeo navigate``: it runs
``fn`` on every job on the chosen engine, hands each result to a callback as it arrives (so the
caller writes each row at once and an interrupted study resumes), shows one progress bar, and
collects the failures without stopping the grid. :func:`pending` is the resume half: the jobs whose
key is not in the results table yet.

Per-worker state (a planner loaded once, a renderer): ``initializer(*initargs)`` runs once per
worker (in this process, in each spawned process, in each Ray actor) and its return value is
passed to ``fn(state, job)``; a state with a ``close()`` method is closed when an in-process run
ends. Without an initializer ``fn(job)`` is called, and Ray runs one task per job.

Batched (``batched=True``, with an initializer): ``fn(state, jobs)`` takes a list of jobs and yields
``(job, result, exception)`` for each (e.g. :func:`eval.batched.run_batched`, which steps many episodes in
lockstep). In this process it gets all the jobs and its results stream as they come; a pool worker or a
Ray actor gets one share of ``len(jobs) / workers`` jobs (dealt round-robin, so that each share has the
grid's mix; one share per worker keeps its lockstep batches as wide as they can be) and its results
arrive when its share is done.
"""

from __future__ import annotations

import functools
import sys
from collections import deque
from collections.abc import Callable, Collection, Hashable, Iterable, Iterator, Sequence
from typing import Any, TypeVar

from logogeo.config import ConfigError

__all__ = ["ENGINES", "run_jobs", "pending", "import_ray", "check_engine"]

J = TypeVar("J")
Outcome = Iterator[tuple[Any, Any, "BaseException | None"]]

ENGINES = ("local", "ray")


def import_ray() -> Any:
    """The ``ray`` module, or a :class:`~logogeo.config.ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--engine ray needs Ray, which is not installed: pip install ray "
                          "(or pip install 'logogeo[ray]'); or use --engine local") from None
    return ray


def default_workers() -> int:
    """The worker count a study uses unless told: the CPUs this process may run on (at least 1)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def check_engine(engine: str) -> None:
    """ConfigError for an unknown engine, or for ``ray`` where Ray is not installed."""
    if engine not in ENGINES:
        raise ConfigError(f"--engine must be 'local' or 'ray', got {engine!r}")
    if engine == "ray":
        import_ray()


def pending(jobs: Iterable[J], done: Collection[Hashable], key: Callable[[J], Hashable]) -> list[J]:
    """The jobs whose ``key(job)`` is not among the ``done`` keys (the resume rule)."""
    return [j for j in jobs if key(j) not in done]


def run_jobs(
    fn: Callable[..., Any],
    jobs: Sequence[J],
    *,
    engine: str = "local",
    workers: int = 1,
    address: str | None = None,
    initializer: Callable[..., Any] | None = None,
    initargs: tuple[Any, ...] = (),
    on_result: Callable[[J, Any], str | None] | None = None,
    on_failure: Callable[[J, BaseException], None] | None = None,
    report: bool = True,
    label: Callable[[J], str] = str,
    desc: str = "jobs",
    unit: str = "job",
    progress: bool = True,
    batched: bool = False,
    chunk_size: int | None = None,
) -> list[tuple[J, BaseException]]:
    """Run every job; returns the ``(job, exception)`` of the jobs that failed.

    Args:
        fn: ``fn(job)``, or ``fn(state, job)`` with an ``initializer``; it must be picklable (a
            module-level function) for ``workers > 1`` and for Ray.
        jobs: the jobs, run in order in this process, in completion order elsewhere.
        engine: ``"local"`` (in this process when ``workers <= 1``, else ``workers`` spawned
            processes: MuJoCo's EGL contexts and Open3D's threads do not survive a fork) or
            ``"ray"`` (``ray.init(address)``; one actor per worker with an initializer, one task
            per job without).
        initializer, initargs: the per-worker state (see the module docstring).
        on_result: called with each ``(job, result)`` as it arrives; what it returns (if not None)
            is shown beside the progress bar.
        on_failure: called with each ``(job, exception)`` of a failed job as it arrives (e.g. to
            write its failure row at once).
        report: print the failures to stderr after the bar closes (a caller that reports them
            itself, after its summary, passes False).
        label: names a job in the failure report.
        desc, unit, progress: the progress bar (tqdm).
        batched: ``fn(state, jobs)`` runs a list of jobs (see the module docstring); needs an initializer.
        chunk_size: with ``batched`` on a pool or Ray, the jobs go out in consecutive pieces of at most this
            many (each worker takes the next piece when it is done), shrinking towards the end (guided
            self-scheduling: a piece is at most the remaining jobs / (2 x workers)) so that the workers finish
            together; None: one piece per worker.

    Each failure is printed to stderr (``failed: <label>: <Type>: <message>``) after the bar
    closes (unless ``report=False``); a failed job gives no result, only ``on_failure``.
    ConfigError for an unknown engine or a missing Ray.
    """
    check_engine(engine)
    jobs = list(jobs)
    results = _outcomes(fn, jobs, engine, workers, address, initializer, initargs, batched, chunk_size)
    failures = _collect(results, len(jobs), on_result, on_failure, desc, unit, progress)
    if report:
        for job, exc in failures:
            print(f"failed: {label(job)}: {type(exc).__name__}: {exc}", file=sys.stderr)
    return failures


def _outcomes(fn: Callable[..., Any], jobs: list[Any], engine: str, workers: int, address: str | None,
              initializer: Callable[..., Any] | None, initargs: tuple[Any, ...], batched: bool,
              chunk_size: int | None) -> Outcome:
    """The ``(job, result, exception)`` stream of the chosen engine (lazy: nothing runs until it is read);
    a batched run deals the jobs out in shares or pieces (see :func:`run_jobs`)."""
    if batched:
        if initializer is None:
            raise ValueError("batched=True needs an initializer (the per-worker runner)")
        k = max(1, min(len(jobs), workers)) if (engine == "ray" or workers > 1) else 1
        if chunk_size:  # many short tasks: results (and resume) arrive as they finish, not at the very end
            chunks = _pieces(jobs, int(chunk_size), k)
        else:
            chunks = [jobs[i::k] for i in range(k)] if jobs else []
        if engine == "ray":
            return _unchunk(_ray(functools.partial(_run_chunk, fn), chunks, workers, address, initializer, initargs))
        if workers <= 1:
            return _in_process_batched(fn, jobs, initializer, initargs)
        return _unchunk(_process_pool(functools.partial(_run_chunk, fn), chunks, workers, initializer, initargs))
    if engine == "ray":
        return _ray(fn, jobs, workers, address, initializer, initargs)
    if workers <= 1:
        return _in_process(fn, jobs, initializer, initargs)
    return _process_pool(fn, jobs, workers, initializer, initargs)


def _collect(results: Outcome, total: int, on_result: Callable[[Any, Any], str | None] | None,
             on_failure: Callable[[Any, BaseException], None] | None, desc: str, unit: str,
             progress: bool) -> list[tuple[Any, BaseException]]:
    """Read the outcomes under one progress bar: each result to ``on_result`` (its note beside the bar),
    each failure to ``on_failure``; returns the failures."""
    from tqdm.auto import tqdm

    failures: list[tuple[Any, BaseException]] = []
    bar = tqdm(total=total, desc=desc, unit=unit, disable=not progress or not total)
    try:
        for job, result, exc in results:
            bar.update(1)
            if exc is not None:
                failures.append((job, exc))
                if on_failure is not None:
                    on_failure(job, exc)
                continue
            note = on_result(job, result) if on_result is not None else None
            if note is not None:
                bar.set_postfix_str(note)
    finally:
        bar.close()
    return failures


# ------------------------------------------------------------------------------------ engines
def _call(fn: Callable[..., Any], state: Any, job: Any, stateful: bool) -> Any:
    return fn(state, job) if stateful else fn(job)


def _apply(fn: Callable[[Any], Any], job: Any) -> Any:
    """``fn(job)``: the body of a Ray task (Ray wraps functions, not ``functools.partial`` objects)."""
    return fn(job)


def _in_process(fn: Callable[..., Any], jobs: list[Any], initializer: Callable[..., Any] | None,
                initargs: tuple[Any, ...]) -> Outcome:
    state = initializer(*initargs) if initializer is not None else None
    try:
        for j in jobs:
            try:
                yield j, _call(fn, state, j, initializer is not None), None
            except Exception as exc:  # the failure is reported, the grid goes on
                yield j, None, exc
    finally:
        if hasattr(state, "close"):
            state.close()


def _in_process_batched(fn: Callable[..., Any], jobs: list[Any], initializer: Callable[..., Any],
                        initargs: tuple[Any, ...]) -> Outcome:
    state = initializer(*initargs)
    try:
        yield from fn(state, jobs)
    finally:
        if hasattr(state, "close"):
            state.close()


def _pieces(jobs: list[Any], size: int, workers: int) -> list[list[Any]]:
    """Consecutive pieces of ``jobs``: ``size`` each, then ``ceil(remaining / (2 workers))`` near the end."""
    out, i = [], 0
    while i < len(jobs):
        n = max(1, min(size, -(-(len(jobs) - i) // (2 * max(1, workers)))))
        out.append(jobs[i:i + n])
        i += n
    return out


def _run_chunk(fn: Callable[..., Any], state: Any, jobs: list[Any]) -> list[tuple[Any, Any, Any]]:
    """A share of a batched run in a worker: ``fn(state, jobs)`` to the end (exceptions travel as values)."""
    return list(fn(state, jobs))


def _unchunk(results: Outcome) -> Outcome:
    """The per-job outcomes of the per-share ones (a share that raised fails each of its jobs)."""
    for chunk, out, exc in results:
        if exc is not None:
            for j in chunk:
                yield j, None, exc
        else:
            yield from out


_STATE: Any = None  # the per-process state of a pool worker


def _pool_init(initializer: Callable[..., Any], initargs: tuple[Any, ...]) -> None:
    global _STATE
    _STATE = initializer(*initargs)


def _pool_call(fn: Callable[..., Any], job: Any) -> Any:
    return fn(_STATE, job)


def _process_pool(fn: Callable[..., Any], jobs: list[Any], workers: int, initializer: Callable[..., Any] | None,
                  initargs: tuple[Any, ...]) -> Outcome:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    call = fn if initializer is None else functools.partial(_pool_call, fn)
    init = None if initializer is None else functools.partial(_pool_init, initializer, initargs)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=init) as pool:
        futures = {pool.submit(call, j): j for j in jobs}
        for fut in as_completed(futures):
            j = futures[fut]
            try:
                yield j, fut.result(), None
            except Exception as exc:  # the failure is reported, the grid goes on
                yield j, None, exc


class _RayWorker:
    """The body of a Ray actor: holds one worker's state and runs jobs on it."""

    def __init__(self, fn: Callable[..., Any], initializer: Callable[..., Any], initargs: tuple[Any, ...]) -> None:
        self.fn = fn
        self.state = initializer(*initargs)

    def run(self, job: Any) -> Any:
        return self.fn(self.state, job)


def _ray(fn: Callable[..., Any], jobs: list[Any], workers: int, address: str | None,
         initializer: Callable[..., Any] | None, initargs: tuple[Any, ...]) -> Outcome:
    """With an initializer, ``workers`` actors each run one job at a time; without, one task per job
    (Ray schedules them over the cluster's CPUs)."""
    ray = import_ray()
    ray.init(address=address, ignore_reinit_error=True, include_dashboard=False, log_to_driver=False)
    if initializer is None:
        task = ray.remote(_apply)
        slots: list[Callable[[Any], Any]] = [functools.partial(task.remote, fn)] * len(jobs)
    else:
        actor = ray.remote(_RayWorker)
        slots = [actor.remote(fn, initializer, initargs).run.remote
                 for _ in range(max(1, min(workers, len(jobs))))]
    todo = deque(jobs)
    running: dict[Any, tuple[Any, Callable[[Any], Any]]] = {}

    def launch(slot: Callable[[Any], Any]) -> None:
        if todo:
            j = todo.popleft()
            running[slot(j)] = (j, slot)

    for slot in slots:
        launch(slot)
    while running:
        ready, _ = ray.wait(list(running), num_returns=1)
        for ref in ready:
            j, slot = running.pop(ref)
            try:
                yield j, ray.get(ref), None
            except Exception as exc:  # the failure is reported, the grid goes on
                yield j, None, exc
            launch(slot)
