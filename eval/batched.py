"""Episodes in lockstep: ``B`` closed loops in one process, the learned planners planned in one forward.

:class:`BatchedRunner` holds ``B`` slots, each with its own world (:class:`eval.closed_loop.WorldSlot`)
and its own planner instances (a planner holds one episode's state: its history, its sampling
generator). One lockstep step, for every episode still running:

1. :meth:`Episode.sense <eval.closed_loop.Episode.sense>`: render, sensor model, localize (per-episode
   CPU work: nothing to share);
2. plan: the episodes whose planner is a :class:`planners._learned.LearnedPlanner` go through
   :meth:`LearnedPlanner.plan_batch <planners._learned.LearnedPlanner.plan_batch>`: each builds its own
   planning context, then one DDIM sampling and one critic forward over ``B_model x samples`` rows per
   model (diffusion, logoplanner), each episode's noise from its own generator; the other planners
   (astar) plan one by one;
3. :meth:`Episode.act <eval.closed_loop.Episode.act>`: pure pursuit, ``world.step``, the stop and the judge
   (:mod:`eval.stop_rule`: each episode counts its own standstill).

An episode that ends leaves its slot, and the next job joins there at the next step, so the batch stays
full while jobs remain. Rows are those of :class:`~eval.closed_loop.EpisodeRunner` (the same
:class:`~eval.closed_loop.Episode` code); the timing columns count each episode's own work plus its
share of a batched forward. Outcomes agree with the one-at-a-time loop up to float32 rounding of the
batched matrix products (see :meth:`planners._heads.PlanningHead.sample`); ``bench/navigate.py``
measures how many differ.

:func:`run_batched` is the engine function (``eval.engines.run_jobs`` with ``batched=True``): a
worker process or Ray actor runs one BatchedRunner over its share of the jobs.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

from eval.closed_loop import Episode, NavSettings, WorldSlot
from eval.controller import PurePursuit
from eval.episodes import NavJob

__all__ = ["BatchedRunner", "run_batched", "run_episodes", "DEFAULT_BATCH"]

DEFAULT_BATCH = 8
"""``logogeo navigate --batch``: episodes in lockstep per worker (measured best in ``bench/navigate.py``)."""


class BatchedRunner:
    """Runs jobs ``batch`` at a time in lockstep (see the module docstring).

    Args:
        planner_names: planners to make up front (others are made on first use); each slot makes its own
            instances on first use, the learned ones sharing the first instance's model.
        settings, configs, out: as :class:`~eval.closed_loop.EpisodeRunner`.
        batch: episodes stepped together (``B``). 8.
    """

    def __init__(self, planner_names: Sequence[str], settings: NavSettings | None = None,
                 configs: dict[str, dict[str, Any]] | None = None, out: Path | None = None, batch: int = 8) -> None:
        if int(batch) < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.settings = settings = settings if settings is not None else NavSettings()
        self.configs = dict(configs or {})
        self.out = Path(out) if out is not None else None
        self.batch = int(batch)
        self.controller = PurePursuit(settings.controller)
        self._slots = [WorldSlot(settings) for _ in range(self.batch)]
        self._planners: list[dict[str, Any]] = [{} for _ in range(self.batch)]
        for name in planner_names:  # the first slot's up front (a bad checkpoint fails here); the others on use
            self._planner(0, name)

    def close(self) -> None:
        """Free the renderers."""
        for s in self._slots:
            s.close()

    def _planner(self, slot: int, name: str) -> Any:
        """Slot ``slot``'s instance of planner ``name``; learned planners of one name share one model."""
        held = self._planners[slot]
        if name not in held:
            import planners

            p = planners.create(name, **self.configs.get(name, {}))
            other = next((h[name] for h in self._planners if name in h), None)
            if other is not None and hasattr(other, "model"):
                p.model = other.model  # one set of weights for every slot (inference only)
            held[name] = p
        return held[name]

    def run(self, job: NavJob) -> dict[str, Any]:
        """One job alone (the :class:`~eval.closed_loop.EpisodeRunner` interface); raises its exception."""
        for _, row, exc in self.run_many([job]):
            if exc is not None:
                raise exc
            return row
        raise RuntimeError("no result")  # pragma: no cover

    def run_many(self, jobs: Iterable[NavJob]) -> Iterator[tuple[NavJob, Any, BaseException | None]]:
        """Run every job, ``batch`` in lockstep; yields ``(job, row, None)`` or ``(job, None, exception)`` as
        each episode ends (a job that raises fails alone; the others go on). The jobs start grouped by
        planner (in their order otherwise), so that the learned planners' forwards are as wide as they can be."""
        from planners._learned import LearnedPlanner

        # grouped by planner (stable): a batch of one learned planner's episodes shares one forward
        todo = deque(sorted(jobs, key=lambda j: j.planner))
        active: list[Episode | None] = [None] * self.batch

        def fill() -> Iterator[tuple[NavJob, Any, BaseException | None]]:
            for i in range(self.batch):
                while active[i] is None and todo:
                    job = todo.popleft()
                    try:
                        e = Episode(job, self._slots[i], self._planner(i, job.planner), self.settings, self.configs,
                                    self.controller)
                    except Exception as exc:
                        yield job, None, exc
                        continue
                    if e.done:  # e.g. the start is already a success (oracle-stop), or a zero step limit
                        yield from self._finish(e)
                    else:
                        active[i] = e

        yield from fill()
        while any(e is not None for e in active):
            sensed: list[tuple[int, Episode, Any, Any]] = []
            for i, e in enumerate(active):
                if e is None:
                    continue
                try:
                    frame, est = e.sense()
                except Exception as exc:
                    active[i] = None
                    yield e.job, None, exc
                    continue
                sensed.append((i, e, frame, est))
            learned = [t for t in sensed if isinstance(t[1].planner, LearnedPlanner)]
            plans: dict[int, Any] = {}
            if learned:
                out = LearnedPlanner.plan_batch([t[1].planner for t in learned], [t[2] for t in learned],
                                                [t[3] for t in learned])
                plans.update({t[0]: p for t, p in zip(learned, out)})
            for i, e, frame, est in sensed:
                try:
                    plan = plans[i] if i in plans else e.planner.plan(frame, est)
                    if isinstance(plan, BaseException):
                        raise plan
                    done = e.act(plan, est)
                except Exception as exc:
                    active[i] = None
                    yield e.job, None, exc
                    continue
                if done:
                    active[i] = None
                    yield from self._finish(e)
            yield from fill()

    def _finish(self, e: Episode) -> Iterator[tuple[NavJob, Any, BaseException | None]]:
        try:
            row = e.row(self.out)
        except Exception as exc:
            yield e.job, None, exc
            return
        yield e.job, row, None


def run_batched(runner: BatchedRunner, jobs: Sequence[NavJob]) -> Iterator[tuple[NavJob, Any, BaseException | None]]:
    """The engine function of a batched run: ``runner.run_many(jobs)``."""
    return runner.run_many(jobs)


def run_episodes(jobs: Sequence[NavJob], planner_names: list[str], settings: NavSettings,
                 configs: dict[str, dict[str, Any]], out: Path | None, *, batch: int = DEFAULT_BATCH,
                 engine: str = "local", workers: int = 1, address: str | None = None,
                 on_result: Callable[[NavJob, Any], str | None] | None = None,
                 on_failure: Callable[[NavJob, BaseException], None] | None = None,
                 progress: bool = True) -> list[tuple[NavJob, BaseException]]:
    """Run navigation jobs on an engine (:func:`eval.engines.run_jobs`): ``batch`` 1 runs one
    :class:`~eval.closed_loop.EpisodeRunner` per worker, one episode at a time; ``batch > 1`` one
    :class:`BatchedRunner` per worker over its share of the jobs. The batch is at most the jobs per worker
    (a worker with one job to run runs the one-episode loop: the same rows, nothing to batch)."""
    from eval.closed_loop import EpisodeRunner
    from eval.engines import run_jobs

    workers = max(1, min(int(workers), len(jobs)))  # no idle processes (and one job runs in this process)
    common = dict(engine=engine, workers=workers, address=address, on_result=on_result, on_failure=on_failure,
                  report=False, label=lambda j: str(j.key), desc="navigate", unit="ep", progress=progress)
    batch = min(int(batch), -(-len(jobs) // workers))
    if batch <= 1:
        return run_jobs(EpisodeRunner.run, jobs, initializer=EpisodeRunner,
                        initargs=(planner_names, settings, configs, out), **common)  # type: ignore[arg-type]
    # grouped by planner, then handed out one batch at a time: a worker's lockstep batch is one planner's
    # episodes (one wide forward), rows are written (and resumable) as each piece ends, and the run's tail
    # (one worker finishing the last piece alone) is one batch
    jobs = sorted(jobs, key=lambda j: j.planner)
    return run_jobs(run_batched, jobs, initializer=BatchedRunner,
                    initargs=(planner_names, settings, configs, out, batch), batched=True,
                    chunk_size=batch, **common)  # type: ignore[arg-type]
