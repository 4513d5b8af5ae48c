"""The benchmark's statistics (eval/nav_stats.py): the cluster bootstrap by scene against the episode bootstrap
(correlated and independent outcomes), its independence of the row order and its degenerate cases, Holm's
adjusted p-values, and the note on nested runs."""

import math
import warnings

import numpy as np
import pytest

from eval import nav_stats as ns


def _width(b):
    return b.hi - b.lo


def _scenes(S=20, P=4):
    return np.repeat(np.arange(S), P)


def test_cluster_interval_is_wider_when_outcomes_are_perfectly_correlated_within_scenes():
    """Every episode of a scene has its scene's outcome: 20 scenes of 4 episodes carry the information of 20
    episodes, so the scene interval is about sqrt(4) = 2 times the episode bootstrap's."""
    rng = np.random.default_rng(0)
    scene_ok = rng.random(20) < 0.5
    v = np.repeat(scene_ok, 4).astype(float)
    cl = ns.cluster_bootstrap(v, _scenes())
    naive = ns.cluster_bootstrap(v, np.arange(len(v)))  # every episode its own cluster: the episode bootstrap
    lo, hi = ns.bootstrap_ci(v)  # scipy's BCa episode bootstrap
    assert cl.clusters == 20 and naive.clusters == 80
    assert cl.mean == pytest.approx(v.mean()) and cl.lo < v.mean() < cl.hi
    assert _width(cl) > 1.6 * _width(naive) and _width(cl) > 1.6 * (hi - lo)
    assert _width(cl) < 2.5 * _width(naive)


def test_cluster_interval_is_about_the_episode_interval_when_outcomes_are_independent():
    """Independent outcomes: the scene interval matches the episode bootstrap's up to the sample's own chance
    correlation within scenes (small with 200 scenes of 2; on 20 scenes of 4 one sample's ratio ranges 0.6-1.1)."""
    ratios = []
    for seed in range(5):
        v = (np.random.default_rng(seed).random(400) < 0.6).astype(float)
        cl = ns.cluster_bootstrap(v, _scenes(200, 2))
        lo, hi = ns.bootstrap_ci(v)
        ratios.append(_width(cl) / (hi - lo))
        assert 0.8 < ratios[-1] < 1.25
    assert 0.9 < float(np.mean(ratios)) < 1.1


def test_cluster_bootstrap_does_not_depend_on_the_order_of_the_rows():
    rng = np.random.default_rng(3)
    v = rng.normal(0.5, 0.3, 60)
    scenes = [("home", "test", 0, int(s)) for s in _scenes(15, 4)]
    b = ns.cluster_bootstrap(v, scenes)
    for k in range(3):
        perm = np.random.default_rng(10 + k).permutation(len(v))
        assert ns.cluster_bootstrap(v[perm], [scenes[i] for i in perm]) == b
    assert ns.cluster_bootstrap(v, scenes, seed=1) != b  # seeded: another seed, other resamples
    # the scene labels matter: the same values in other clusters give another interval
    assert ns.cluster_bootstrap(v, [scenes[i] for i in rng.permutation(len(v))]) != b


def test_cluster_p_value_and_degenerate_samples():
    v = np.repeat(np.random.default_rng(1).normal(1.0, 0.5, 20), 2)  # far from 0 on every scene
    b = ns.cluster_bootstrap(v, _scenes(20, 2), n=1999)
    assert b.p == pytest.approx(2 / 2000) and b.lo > 0  # no resample at or below 0: the +1 correction's floor
    null = ns.cluster_bootstrap(np.random.default_rng(2).normal(0.0, 1.0, 40), _scenes(20, 2))
    assert null.lo < 0 < null.hi and null.p > 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ns.cluster_bootstrap([0.0] * 6, _scenes(3, 2)) == (0.0, 0.0, 0.0, 1.0, 3)  # no difference at all
        one = ns.cluster_bootstrap([0.0, 1.0, 1.0], [7, 7, 7])  # one scene: no spread between scenes to see
        assert one.mean == pytest.approx(2 / 3) and math.isnan(one.lo) and math.isnan(one.p)
        empty = ns.cluster_bootstrap([], [])
        assert empty.clusters == 0 and math.isnan(empty.mean)
        assert ns.cluster_bootstrap([math.nan, 0.5, 0.5], [0, 1, 2])[:3] == (0.5, 0.5, 0.5)  # nan left out
    with pytest.raises(ValueError):
        ns.cluster_bootstrap([1.0, 2.0], [0])


def test_strata_resample_scenes_within_their_family():
    """Two families of 10 scenes each: resampling within the family keeps 10 of each, so the family means'
    difference does not enter the spread (the interval is narrower than without strata)."""
    v = np.r_[np.full(20, 0.9), np.full(20, 0.1)] + np.tile([0.01, -0.01], 20)
    scenes = [("home" if i < 20 else "commercial", i // 2) for i in range(40)]
    fams = [s[0] for s in scenes]
    within = ns.cluster_bootstrap(v, scenes, strata=fams)
    pooled = ns.cluster_bootstrap(v, scenes)
    assert within.mean == pytest.approx(0.5) and _width(within) < 0.2 * _width(pooled)


def test_holm_matches_a_hand_computed_example_and_is_monotone():
    assert ns.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert ns.holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])
    assert ns.holm([0.6, 0.9]) == pytest.approx([1.0, 1.0])  # capped at 1 and kept monotone
    p = np.random.default_rng(4).random(15) ** 3
    adj = np.array(ns.holm(p))
    order = np.argsort(p)
    assert np.all(np.diff(adj[order]) >= -1e-15)  # monotone in p
    assert np.all(adj >= p) and np.all(adj <= 1.0)
    assert adj[order[0]] == pytest.approx(min(1.0, 15 * p[order[0]]))  # the smallest: Bonferroni
    out = ns.holm([0.01, None, math.nan])  # missing tests count in the family
    assert out[0] == pytest.approx(0.03) and math.isnan(out[1]) and math.isnan(out[2])
    assert ns.holm([]) == []


def _run(n_scenes, pairs=2, localizers=("oracle",)):
    return [{"planner": "astar", "localizer": loc, "family": fam, "scene": s, "pair": q, "seed": 0, "split": "test",
             "success": True} for loc in localizers for fam in ("home", "commercial") for s in range(n_scenes)
            for q in range(pairs)]


def test_nesting_note_detects_a_contained_run():
    small, big = _run(10), _run(20)  # 40 episodes, then 80 that repeat them
    note = ns.nesting_note(small, big)
    assert "contains all 40 episodes" in note and "80-episode" in note and "40 new episodes" in note
    new = ns.new_episodes(small, big)
    assert len(new) == 40 and all(r["scene"] >= 10 for r in new)
    other = [{**r, "seed": 1} for r in _run(10)]  # another run seed: other scenes
    assert "shares no episode" in ns.nesting_note(small, other)
    part = _run(10)[:30] + [{**r, "seed": 1} for r in _run(10)[30:]]
    assert "shares 30 of the 40" in ns.nesting_note(small, part)
    assert ns.nesting_note([], big) == ""
    # the episode's key includes planner and localizer: a run of another localizer is not nested
    assert "shares no episode" in ns.nesting_note(_run(10, localizers=("oracle",)), _run(10, localizers=("dpvo",)))
