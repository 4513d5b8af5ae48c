"""Episodes in lockstep (eval.batched): the same rows as the one-episode loop, episodes leaving and joining."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("torch")

from eval.batched import BatchedRunner, run_episodes  # noqa: E402
from eval.closed_loop import EpisodeRunner, NavSettings  # noqa: E402
from eval.episodes import EpisodeSpec, NavJob  # noqa: E402

TIMING = {"wall_s", "ms_per_step", "loc_ms_per_step", "loop_ms_per_step"}
TINY = NavSettings(max_seconds=2.0, width=64, height=48)


def _strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING}


def _jobs() -> list[NavJob]:
    return [NavJob(p, "oracle", EpisodeSpec(fam, 0, pair, 0, "test"))
            for p in ("astar", "diffusion") for fam, pair in (("home", 0), ("home", 1), ("commercial", 0))]


def test_batched_rows_equal_the_one_episode_loop():
    jobs = _jobs()
    serial = EpisodeRunner(["astar", "diffusion"], TINY)
    try:
        want = {j.key: _strip(serial.run(j)) for j in jobs}
    finally:
        serial.close()
    runner = BatchedRunner(["astar", "diffusion"], TINY, batch=4)
    try:
        got = {}
        for job, row, exc in runner.run_many(jobs):
            assert exc is None, exc
            got[job.key] = _strip(row)
    finally:
        runner.close()
    assert got.keys() == want.keys()
    for j in jobs:
        assert got[j.key]["outcome"] == want[j.key]["outcome"], j
        assert got[j.key] == want[j.key], j


def test_an_episode_that_ends_early_leaves_the_others_stepping():
    """One episode times out after 0.3 s, the others run 2 s; a job that raises fails alone."""
    short = NavSettings(max_seconds=0.3, width=64, height=48)
    jobs = _jobs()[3:]  # diffusion: one batched forward for all of them
    runner = BatchedRunner(["diffusion"], TINY, batch=3)
    seen = []
    # the first job ends early: a runner-wide setting cannot differ per job, so cut its episode's step limit
    orig = runner.run_many
    import eval.batched as batched

    real_episode = batched.Episode

    class ShortFirst(real_episode):  # type: ignore[misc,valid-type]
        def __init__(self, job, *a, **k):  # type: ignore[no-untyped-def]
            super().__init__(job, *a, **k)
            if job is jobs[0]:
                self.max_steps = int(round(short.max_seconds * self.world.limits.rate))

    batched.Episode = ShortFirst  # type: ignore[misc]
    try:
        for job, row, exc in orig(jobs + [NavJob("nope", "oracle", jobs[0].episode)]):
            seen.append((job, row, exc))
    finally:
        batched.Episode = real_episode  # type: ignore[misc]
        runner.close()
    assert seen[0][0] is jobs[0] and seen[0][1]["steps"] == 3  # ended first, after 3 steps
    done = {j.key: r for j, r, e in seen if e is None}
    assert all(done[j.key]["steps"] > 3 for j in jobs[1:])  # the others went on
    failed = [(j, e) for j, r, e in seen if e is not None]
    assert len(failed) == 1 and failed[0][0].planner == "nope"


def test_run_episodes_batched_on_a_pool_equals_one_at_a_time():
    jobs = _jobs()[:2] + _jobs()[3:5]
    rows: dict = {}

    def collect(store):  # noqa: ANN001
        return lambda job, row: store.__setitem__(job.key, _strip(row))

    one: dict = {}
    run_episodes(jobs, ["astar", "diffusion"], TINY, {}, None, batch=1, on_result=collect(one), progress=False)
    run_episodes(jobs, ["astar", "diffusion"], TINY, {}, None, batch=2, workers=2, on_result=collect(rows),
                 progress=False)
    assert rows == one
