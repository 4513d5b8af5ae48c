"""The benchmark's splits (eval.episodes): val and test scene seeds are disjoint from each other and from
every training and evaluation scene seed; test is exactly the held-out scenes the figures were made on.

The training seeds are read from the real data builders (``planners.train_data.build_data``,
``localizers.implicit.data.build_cache``) and the implicit evaluation (``eval.train.eval_sequences``):
``make_scene`` is replaced by a recorder that raises, which the builders skip like a failed layout, so
nothing is rendered.
"""

from __future__ import annotations

import pytest

from eval import episodes as E
from logogeo.config import ConfigError

RUN_SEEDS = range(100)
SCENES = range(1000)


class _Skip(Exception):
    pass


def _recorder(seen: set[int]):
    def make_scene(family, seed, *a, **k):
        seen.add(int(seed))
        raise _Skip(seed)

    return make_scene


def _split_seeds(split: str) -> set[int]:
    return {E.split_scene_seed(split, s, i) for s in RUN_SEEDS for i in SCENES}


def _planner_training_seeds(tmp_path, monkeypatch) -> set[int]:
    pytest.importorskip("torch")
    import logogeo.sim
    from logogeo.sim import scene_seed
    from planners.train_config import TRAIN_SEED, DataConfig
    from planners.train_data import build_data

    seen: set[int] = set()
    monkeypatch.setattr(logogeo.sim, "make_scene", _recorder(seen))
    # the shipped checkpoints' data (80 + 6 scenes, seed 70707) and well beyond it
    for cfg in (DataConfig(), DataConfig(scenes=1000, val_scenes=100)):
        try:
            build_data(tmp_path / f"planner{cfg.scenes}", cfg, progress=False)
        except Exception:  # noqa: BLE001 - nothing was rendered, the end of the builder may fail on empty data
            pass
    assert len(seen) >= 1000 and scene_seed(TRAIN_SEED, 0) in seen and scene_seed(TRAIN_SEED + 1, 99) in seen
    return seen


def _implicit_training_seeds(tmp_path, monkeypatch) -> set[int]:
    import logogeo.sim
    from localizers.implicit.data import TRAIN_SEED, DataConfig, build_cache
    from logogeo.sim import scene_seed

    seen: set[int] = set()
    monkeypatch.setattr(logogeo.sim, "make_scene", _recorder(seen))
    # the shipped checkpoint's data (36 + 4 scenes, seed 50505) and well beyond it
    for cfg in (DataConfig(), DataConfig(scenes=1000, val_scenes=100)):
        try:
            build_cache(tmp_path / f"implicit{cfg.scenes}", cfg, progress=False)
        except Exception:  # noqa: BLE001
            pass
    assert len(seen) >= 1000 and scene_seed(TRAIN_SEED, 0) in seen and scene_seed(TRAIN_SEED + 1, 99) in seen
    return seen


def _implicit_eval_seeds(tmp_path, monkeypatch) -> set[int]:
    """The scenes of ``eval_sequences`` (``logogeo.sim.generate`` runs with ``EVAL_SEED``; 2 scenes per family
    today, 10 here): its calls are recorded; scene ``i`` of a generate run is ``scene_seed(seed, i)``, the
    function generate calls, checked on the real generate's first scene."""
    import logogeo.sim
    import logogeo.sim.dataset as dataset
    from eval import train

    calls: list[dict] = []
    monkeypatch.setattr(logogeo.sim, "generate", lambda folder, **k: calls.append(k) or [])
    train.eval_sequences(tmp_path / "eval", scenes=10)
    assert calls and {c["seed"] for c in calls} == {train.EVAL_SEED}
    first: set[int] = set()
    monkeypatch.setattr(dataset, "make_scene", _recorder(first))
    with pytest.raises(_Skip):
        dataset.generate(tmp_path / "gen", **{**calls[0], "progress": False})
    assert first == {dataset.scene_seed(train.EVAL_SEED, 0)}
    return {dataset.scene_seed(c["seed"], i) for c in calls for i in range(c["scenes"])}


def test_val_test_and_training_scene_seeds_are_pairwise_disjoint(tmp_path, monkeypatch):
    val, test = _split_seeds("val"), _split_seeds("test")
    assert len(val) > 99_000 and len(test) > 99_000
    train = (_planner_training_seeds(tmp_path, monkeypatch) | _implicit_training_seeds(tmp_path, monkeypatch)
             | _implicit_eval_seeds(tmp_path, monkeypatch))
    assert not val & test, sorted(val & test)[:5]
    assert not test & train, f"training / evaluation scenes among the test scenes: {sorted(test & train)[:5]}"
    assert not val & train, sorted(val & train)[:5]
    assert all(s & E.VAL_SCENE_SEED_BIT for s in val)  # disjoint by construction from every 31-bit scene_seed
    assert not any(s & E.VAL_SCENE_SEED_BIT for s in test | train)


def test_test_split_is_todays_heldout_scenes():
    """The test split is the benchmark's held-out scenes as before: same scene seeds, mounts, pairs, noise."""
    for s, i in ((0, 0), (0, 5), (3, 2)):
        assert E.split_scene_seed("test", s, i) == E.heldout_scene_seed(s, i)
    assert E.heldout_scene_seed(0, 0) == 313686689  # pinned: today's home/commercial scene 0 of seed 0
    spec = E.EpisodeSpec("home", 0, 0, 0)
    assert spec.split == "test" and spec == E.EpisodeSpec("home", 0, 0, 0, "test")
    scene, ep, mount = E.make_episode(spec)
    assert scene.seed == 313686689
    assert list(ep.start) == pytest.approx([6.775, 2.775, 2.248981693115193], abs=1e-9)  # pinned
    assert (mount.height, mount.pitch) == pytest.approx((0.887, 0.14126))
    job = E.NavJob("astar", "oracle", spec)
    assert job.stem == "astar__oracle__home_s000_p00" and job.fields()["split"] == "test"


def test_val_split_draws_other_scenes_and_episodes():
    t, v = E.EpisodeSpec("home", 0, 0, 0), E.EpisodeSpec("home", 0, 0, 0, "val")
    sv, ev, mv = E.make_episode(v)
    st, et, mt = E.make_episode(t)
    assert sv.seed == E.split_scene_seed("val", 0, 0) and sv.seed & E.VAL_SCENE_SEED_BIT and sv.seed != st.seed
    assert mv != mt and E.episode_seed(v) != E.episode_seed(t)
    assert E.NavJob("astar", "oracle", v).stem == "astar__oracle__val_home_s000_p00"
    assert E.NavJob("astar", "oracle", v).key != E.NavJob("astar", "oracle", t).key


def test_unknown_split_is_a_config_error():
    with pytest.raises(ConfigError, match="split"):
        E.EpisodeSpec("home", 0, 0, 0, "nope")
    with pytest.raises(ConfigError, match="val, test"):
        E.split_scene_seed("dev", 0, 0)
