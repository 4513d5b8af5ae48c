"""eval.engines: the one job loop behind drift and navigate, on this process, a process pool and Ray.

The Ray tests start a local Ray instance (2 CPUs) once for the module and run a tiny drift study and
one short navigation episode on it, asserting the same rows as the local engine.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from eval.engines import check_engine, pending, run_jobs
from logogeo.config import ConfigError

TIMING = ("wall_s", "ms_per_step", "loc_ms_per_step", "loop_ms_per_step", "ms_per_frame", "ms_per_frame_median",
          "realtime_factor")


def _square(x: int) -> int:
    if x == 3:
        raise ValueError("three is refused")
    return x * x


class _Adder:
    """A per-worker state: made once per worker, closed after an in-process run."""

    closed: list[int] = []

    def __init__(self, offset: int) -> None:
        self.offset = offset

    def add(self, x: int) -> int:
        return x + self.offset

    def close(self) -> None:
        _Adder.closed.append(self.offset)


def test_run_jobs_in_process_collects_results_and_failures(capsys: pytest.CaptureFixture[str]) -> None:
    got: dict[int, int] = {}
    failures = run_jobs(_square, [1, 2, 3, 4], on_result=lambda j, r: got.setdefault(j, r) and None,
                        label=lambda j: f"job {j}", progress=False)
    assert got == {1: 1, 2: 4, 4: 16}
    assert [(j, type(e)) for j, e in failures] == [(3, ValueError)]
    assert "failed: job 3: ValueError: three is refused" in capsys.readouterr().err


def test_run_jobs_state_per_worker_and_close() -> None:
    _Adder.closed.clear()
    got: dict[int, int] = {}
    run_jobs(_Adder.add, [1, 2], initializer=_Adder, initargs=(10,), on_result=lambda j, r: got.update({j: r}),
             progress=False)
    assert got == {1: 11, 2: 12} and _Adder.closed == [10]


def test_run_jobs_process_pool_matches_in_process() -> None:
    one: dict[int, int] = {}
    two: dict[int, int] = {}
    run_jobs(_Adder.add, [1, 2, 5], initializer=_Adder, initargs=(3,), on_result=lambda j, r: one.update({j: r}),
             progress=False)
    failures = run_jobs(_Adder.add, [1, 2, 5], workers=2, initializer=_Adder, initargs=(3,),
                        on_result=lambda j, r: two.update({j: r}), progress=False)
    assert one == two == {1: 4, 2: 5, 5: 8} and not failures


def _pieces(state: _Adder, jobs: list[int]):  # a batched engine function: one piece of jobs per call
    import os

    for j in jobs:
        yield j, (j + state.offset, len(jobs), os.getpid()), None


def test_batched_pieces_of_chunk_size_arrive_piece_by_piece() -> None:
    """``chunk_size`` hands the jobs out in consecutive pieces of that many (a worker takes the next when done)."""
    got: dict[int, tuple[int, int, int]] = {}
    failures = run_jobs(_pieces, list(range(20)), workers=2, initializer=_Adder, initargs=(100,), batched=True,
                        chunk_size=4, on_result=lambda j, r: got.update({j: r}), progress=False)
    assert not failures and sorted(got) == list(range(20))
    assert all(got[j][0] == j + 100 for j in got)
    # pieces of 4 while 4 x workers jobs remain, then remaining / (2 x workers): the workers finish together
    sizes = [4] * 8 + [3] * 6 + [2] * 2 + [1] * 4
    assert [got[j][1] for j in range(20)] == sizes


def test_pending_and_engine_errors() -> None:
    assert pending([1, 2, 3], {("k", 2)}, key=lambda j: ("k", j)) == [1, 3]
    with pytest.raises(ConfigError, match="'local' or 'ray'"):
        check_engine("spark")
    with pytest.raises(ConfigError, match="'local' or 'ray'"):
        run_jobs(_square, [1], engine="spark", progress=False)


# ------------------------------------------------------------------------------------ Ray
@pytest.fixture(scope="module")
def ray_local():
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install 'logogeo[dev]' or pip install ray): the Ray engine is untested")
    import ray
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # tests/ is not on the Ray workers' path
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield ray
    ray.shutdown()


def _without_timings(rows: list[dict]) -> list[dict]:
    return sorted(({k: v for k, v in r.items() if k not in TIMING} for r in rows),
                  key=lambda r: (r.get("sequence", ""), r.get("planner", ""), r["localizer"]))


def test_ray_engine_runs_jobs_with_and_without_state(ray_local) -> None:
    got: dict[int, int] = {}
    failures = run_jobs(_square, [1, 2, 3], engine="ray", on_result=lambda j, r: got.update({j: r}), progress=False)
    assert got == {1: 1, 2: 4} and [j for j, _ in failures] == [3]
    got.clear()
    run_jobs(_Adder.add, [1, 2, 5], engine="ray", workers=2, initializer=_Adder, initargs=(3,),
             on_result=lambda j, r: got.update({j: r}), progress=False)
    assert got == {1: 4, 2: 5, 5: 8}


def test_drift_study_on_ray_matches_local(ray_local, tmp_path: Path) -> None:
    from test_eval import _straight_sequence

    from eval.drift import run_study

    seq = _straight_sequence(tmp_path / "straight", n=10)
    local = run_study([seq], ["oracle", "dead-reckoning"], tmp_path / "a", progress=False, plots=False)
    on_ray = run_study([seq], ["oracle", "dead-reckoning"], tmp_path / "b", engine="ray", progress=False,
                       plots=False)
    assert _without_timings(local) == _without_timings(on_ray) and len(local) == 2


def test_navigation_on_ray_matches_local(ray_local, tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from eval.navigate import NavSettings, run_navigation

    settings = NavSettings(max_seconds=1.0)
    kw = dict(families=["home"], scenes=1, pairs=1, settings=settings, gif=False, progress=False)
    local, _ = run_navigation(["astar"], ["oracle"], tmp_path / "a", **kw)
    on_ray, summary = run_navigation(["astar"], ["oracle"], tmp_path / "b", engine="ray", **kw)
    assert _without_timings(local) == _without_timings(on_ray) and len(on_ray) == 1
    assert summary[0]["episodes"] == 1
