"""The benchmark's splits (eval.episodes, split version 2): val, dev and test scene seeds are disjoint from
each other and from every training and evaluation scene seed; dev is exactly the held-out scenes the
earlier figures were made on, test is fresh.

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
    assert calls and {c["seed"] for c in calls} == {train.EVAL_SEED} == {train.EVAL_SPLITS["test"][0]}
    n = len(calls)
    val_seed = train.EVAL_SPLITS["val"][0]  # the three-mount study's val split (`logogeo train mounts --split val`)
    train.eval_sequences(tmp_path / "eval_val", scenes=10, seed=val_seed)
    assert {c["seed"] for c in calls[n:]} == {val_seed}
    test_eval = {dataset.scene_seed(c["seed"], i) for c in calls[:n] for i in range(c["scenes"])}
    val_eval = {dataset.scene_seed(c["seed"], i) for c in calls[n:] for i in range(c["scenes"])}
    assert len(test_eval) == len(val_eval) == 10 and not test_eval & val_eval
    first: set[int] = set()
    monkeypatch.setattr(dataset, "make_scene", _recorder(first))
    with pytest.raises(_Skip):
        dataset.generate(tmp_path / "gen", **{**calls[0], "progress": False})
    assert first == {dataset.scene_seed(train.EVAL_SEED, 0)}
    return {dataset.scene_seed(c["seed"], i) for c in calls for i in range(c["scenes"])}


def test_val_dev_test_and_training_scene_seeds_are_pairwise_disjoint(tmp_path, monkeypatch):
    val, dev, test = _split_seeds("val"), _split_seeds("dev"), _split_seeds("test")
    assert len(val) > 99_000 and len(dev) > 99_000 and len(test) > 99_000
    train = (_planner_training_seeds(tmp_path, monkeypatch) | _implicit_training_seeds(tmp_path, monkeypatch)
             | _implicit_eval_seeds(tmp_path, monkeypatch))
    assert not val & dev and not val & test and not dev & test
    assert not test & train, f"training / evaluation scenes among the test scenes: {sorted(test & train)[:5]}"
    assert not dev & train, f"training / evaluation scenes among the dev scenes: {sorted(dev & train)[:5]}"
    assert not val & train, sorted(val & train)[:5]
    assert all(s & E.VAL_SCENE_SEED_BIT and not s & E.TEST_SCENE_SEED_BIT for s in val)
    assert all(s & E.TEST_SCENE_SEED_BIT for s in test)  # disjoint by construction: bit 32
    assert not any(s & (E.VAL_SCENE_SEED_BIT | E.TEST_SCENE_SEED_BIT) for s in dev | train)


def test_dev_split_is_the_former_test_split():
    """Split version 2 renamed the held-out scenes the figures were made on to dev: same scene seeds,
    mounts, pairs and noise as before; the test split draws fresh scenes and episodes."""
    for s, i in ((0, 0), (0, 5), (3, 2)):
        assert E.split_scene_seed("dev", s, i) == E.heldout_scene_seed(s, i)
    assert E.heldout_scene_seed(0, 0) == 313686689  # pinned: the former test scene 0 of seed 0
    dev = E.EpisodeSpec("home", 0, 0, 0, "dev")
    scene, ep, mount = E.make_episode(dev)
    assert scene.seed == 313686689
    assert list(ep.start) == pytest.approx([6.775, 2.775, 2.248981693115193], abs=1e-9)  # pinned
    assert (mount.height, mount.pitch) == pytest.approx((0.887, 0.14126))
    assert E.NavJob("astar", "oracle", dev).stem == "astar__oracle__dev_home_s000_p00"
    spec = E.EpisodeSpec("home", 0, 0, 0)
    assert spec.split == "test" == E.DEFAULT_SPLIT and E.SPLIT_VERSION == 2
    st, et, mt = E.make_episode(spec)
    assert st.seed == E.split_scene_seed("test", 0, 0) and st.seed & E.TEST_SCENE_SEED_BIT and st.seed != scene.seed
    assert E.episode_seed(spec) != E.episode_seed(dev)
    job = E.NavJob("astar", "oracle", spec)
    assert job.stem == "astar__oracle__home_s000_p00" and job.fields()["split"] == "test"
    assert job.key != E.NavJob("astar", "oracle", dev).key


def test_manifests_record_the_split_version_and_refuse_another(tmp_path):
    import json

    from eval.manifest import manifest_dict, read_manifest
    from eval.results import RESULTS_SCHEMA

    m = manifest_dict(split="test", seed=0, settings={}, records=[], planners=[], localizers=[], configs={})
    assert m["split_version"] == E.SPLIT_VERSION and set(m["scene_seeds"]) == {"val", "dev", "test"}
    old = {**m, "schema": RESULTS_SCHEMA, "split_version": 1, "episodes": [{"family": "home", "scene": 0,
                                                                           "pair": 0, "seed": 0}]}
    (tmp_path / "manifest.json").write_text(json.dumps(old))
    with pytest.raises(ConfigError, match="split version 1.*dev"):
        read_manifest(tmp_path / "manifest.json")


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
    with pytest.raises(ConfigError, match="val, dev, test"):
        E.split_scene_seed("former-test", 0, 0)
