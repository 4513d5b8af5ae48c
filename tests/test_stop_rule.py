"""The stop and the success rule that needs it (eval.stop_rule, eval.nav_metrics.judge, eval.closed_loop): a success
is a stop (the planner's REACHED, or a standstill) within the radius with the goal in sight; NE at the stop;
``oracle-stop`` keeps the old rule; SR at 0.5 m at the same stop; every table names the rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eval import nav_metrics as nm
from eval.closed_loop import NavSettings
from eval.stop_rule import SR_05_RADIUS, StopRule, plan_horizon, rule_caption, settings_caption, stop_fields
from logogeo.config import ConfigError


# ---------------------------------------------------------------------------------------------- units
def test_standstill_needs_the_consecutive_steps_and_a_declared_stop_is_immediate():
    s = NavSettings()
    assert (s.standstill_v, s.standstill_w, s.standstill_steps, s.success_rule) == (0.02, 0.05, 10, "stop")
    rule = StopRule(s)
    assert [rule.update(0.0, 0.0) for _ in range(9)] == [None] * 9
    assert rule.update(0.01, -0.04) == "standstill"  # the 10th step under both thresholds
    rule = StopRule(s)
    for _ in range(9):
        rule.update(0.0, 0.0)
    assert rule.update(0.02, 0.0) is None  # |v| = 0.02 is not under 0.02: the count restarts
    assert [rule.update(0.0, 0.049) for _ in range(10)][-1] == "standstill"
    rule = StopRule(s)
    assert rule.update(0.0, 0.06) is None and rule.still == 0  # turning on the spot is not a standstill
    assert StopRule(s).update(0.4, 0.3, declared=True) == "reached"
    short = StopRule(NavSettings(standstill_steps=3, standstill_v=0.1))
    assert [short.update(0.05, 0.0) for _ in range(3)] == [None, None, "standstill"]


@pytest.mark.parametrize(("field", "value"), [("success_rule", "oracle"), ("success_rule", None),
                                              ("standstill_v", 0.0), ("standstill_w", -1.0),
                                              ("standstill_w", math.nan), ("standstill_steps", 0),
                                              ("standstill_steps", 2.5), ("standstill_steps", True)])
def test_settings_validate_the_stop_fields(field, value):
    with pytest.raises(ConfigError, match=field):
        NavSettings(**{field: value})
    s = NavSettings(success_rule="oracle-stop", standstill_steps=4)
    assert NavSettings.from_dict(s.to_dict()) == s


def test_start_in_the_region_is_a_success_only_under_the_old_rule():
    goal = np.array([0.5, 0.0])
    assert nm.start_outcome(np.zeros(3), goal, NavSettings(), None) is None  # it must stop there
    assert nm.start_outcome(np.zeros(3), goal, NavSettings(success_rule="oracle-stop"), None) == "success"
    assert nm.start_outcome(np.array([3.0, 0, 0]), goal, NavSettings(success_rule="oracle-stop"), None) is None


def test_stop_fields_and_plan_horizon():
    s, goal = NavSettings(), np.array([1.0, 0.0])
    f = stop_fields("success", "reached", np.array([0.7, 0.0, 0.0]), 42, goal, s)
    assert f == {"stopped": True, "stop_reason": "reached", "stop_x": 0.7, "stop_y": 0.0, "stop_step": 42,
                 "success_05": True}
    f = stop_fields("success", "standstill", np.array([0.2, 0.0, 0.0]), 9, goal, s)
    assert f["success_05"] is False and f["stopped"]  # a success at 0.8 m: not within 0.5 m
    f = stop_fields("stopped", "standstill", np.array([-3.0, 0.0, 0.0]), 10, goal, s)
    assert f["stopped"] and f["stop_reason"] == "standstill" and not f["success_05"]
    f = stop_fields("timeout", None, np.array([0.9, 0.0, 0.0]), 99, goal, s)
    assert f == {"stopped": False, "stop_reason": None, "stop_x": None, "stop_y": None, "stop_step": None,
                 "success_05": False}
    f = stop_fields("success", None, np.array([0.9, 0.0, 0.0]), 5, goal, NavSettings(success_rule="oracle-stop"))
    assert f["stop_reason"] == "oracle" and f["stop_step"] == 5
    assert plan_horizon(np.zeros((1, 3))) == 0.0
    line = np.array([[0.4, 0.0, 0.0], [0.8, 0.0, 0.0], [0.8, 0.3, 0.0]])
    assert plan_horizon(line) == pytest.approx(0.4 + 0.4 + 0.3)


def _row(pair, success, near, rule="stop"):
    return {"planner": "astar", "localizer": "oracle", "family": "home", "scene": 0, "pair": pair, "seed": 0,
            "split": "test", "success": success, "success_05": success and near, "stopped": success,
            "success_rule": rule, "spl": 0.5 if success else 0.0, "outcome": "success" if success else "stopped",
            "ne_m": 0.3 if near else 0.8, "pe_m": 0.3, "plan_horizon_m": 1.6, "steps": 10}


def test_sr_at_half_a_metre_is_at_most_sr_and_tables_carry_the_rule():
    rows = [_row(0, True, True), _row(1, True, False), _row(2, False, False), _row(3, True, False)]
    [r] = nm.summarize(rows)
    assert r["sr"] == 0.75 and r["sr_05"] == 0.25 and r["sr_05"] <= r["sr"]
    assert (r["sr_05_lo"], r["sr_05_hi"]) == pytest.approx(nm.proportion_ci(1, 4))  # exact, like SR's
    assert r["plan_horizon_m"] == pytest.approx(1.6) and r["success_rule"] == "stop" and r["stopped"] == 3
    for markdown in (False, True):
        text = "\n".join(nm.report_tables([r], [], markdown=markdown))
        assert text.count("success rule `stop`") == 3, text  # Table I, all metrics, paired differences
        assert "oracle-stop" not in text and "SR@0.5m" in text
    [o] = nm.summarize([_row(i, True, False, "oracle-stop") for i in range(2)])
    assert "success rule `oracle-stop`" in rule_caption([o]) and "`stop`" not in rule_caption([o])
    assert "10 steps" in settings_caption(NavSettings()) and "1 m" in settings_caption(NavSettings())
    assert "oracle-stop" in settings_caption(NavSettings(success_rule="oracle-stop"))
    assert SR_05_RADIUS == 0.5


# ---------------------------------------------------------------------------------------------- the closed loop
mujoco = pytest.importorskip("mujoco")

SPEC = ("commercial", 1, 0)  # a straight drive reaches its goal region without a collision (tests/test_gym_env.py)


class _Fake:
    """Straight at the goal (the oracle's pose); ``mode`` says what it does within ``within`` m of the goal:
    ``"reached"`` returns REACHED, ``"stay"`` a stand-still plan (status ok), ``"never"`` drives on through it;
    ``"stay-all"`` never moves."""

    def __init__(self, mode: str, within: float) -> None:
        self.mode, self.within = mode, within

    def reset(self, camera, mount, goal_start):  # noqa: ANN001
        self.goal_start = np.asarray(goal_start, float)

    def plan(self, frame, est):  # noqa: ANN001
        from logogeo.lie.matrix import xytheta_act_inverse
        from planners.base import Plan, PlanStatus

        goal = xytheta_act_inverse(np.asarray(est.planar.xytheta, float), self.goal_start)
        near = float(np.hypot(*goal)) <= self.within
        if self.mode == "stay-all" or (near and self.mode == "stay"):
            return Plan(np.zeros((1, 3)), goal=goal)
        if near and self.mode == "reached":
            return Plan(np.zeros((1, 3)), goal=goal, status=PlanStatus.REACHED)
        end = np.array([1.5, 0.0]) if near else goal  # "never": straight on, 1.5 m ahead
        t = np.linspace(0.05, 1.0, 20)[:, None]
        return Plan(np.hstack([t * end[None, :], np.full((20, 1), math.atan2(end[1], end[0]))]), goal=goal)


def _run(mode: str, within: float, spec: tuple = SPEC, **settings):  # noqa: ANN003
    from eval.closed_loop import EpisodeRunner
    from eval.episodes import EpisodeSpec, NavJob

    s = NavSettings(**{"width": 32, "height": 24, "max_seconds": 25.0, "mount": "given", **settings})  # 32x24: too
    # few floor pixels to estimate a mount
    runner = EpisodeRunner([], s)
    runner.planners["fake"] = _Fake(mode, within)
    try:
        e = runner.start(NavJob("fake", "oracle", EpisodeSpec(*spec, 0, "dev")))  # as EpisodeRunner.run does
        while not e.done:
            frame, est = e.sense()
            e.act(e.planner.plan(frame, est), est)
        row = e.row()
        row["_start"], row["_goal"] = np.asarray(e.ep.start, float), np.asarray(e.ep.goal, float)
        return row
    finally:
        runner.close()


def test_driving_through_the_region_without_a_stop_is_no_success():
    old = _run("never", 0.3, success_rule="oracle-stop")
    assert old["outcome"] == "success" and old["success"] and old["success_rule"] == "oracle-stop"
    assert old["stop_reason"] == "oracle" and old["ne_m"] <= 1.0  # the benchmark stopped it at the region's edge
    new = _run("never", 0.3)
    assert new["success_rule"] == "stop"
    assert not new["success"] and new["outcome"] in ("timeout", "collision", "stuck"), new["outcome"]
    assert not new["stopped"] and new["stop_reason"] is None and new["stop_x"] is None
    assert new["steps"] > old["steps"]  # the same drive went on past the region (it was in it at old's end)
    assert not new["success_05"]


def test_reached_inside_the_region_is_a_success_with_ne_at_the_stop():
    row = _run("reached", 0.25)
    assert row["outcome"] == "success" and row["success"] and row["stopped"] and row["stop_reason"] == "reached"
    stop = np.array([row["stop_x"], row["stop_y"]])
    assert row["ne_m"] == pytest.approx(float(np.hypot(*(stop - row["_goal"]))))
    assert row["ne_m"] <= 0.25 + 0.05 and row["success_05"]  # REACHED at the planner's 0.25 m tolerance
    assert row["stop_step"] == row["steps"]
    # PE and its horizon come from the last plan that goes somewhere (the stop's plan covers nothing): the fake's
    # plans end at the goal it is given, which the oracle's true pose places on the true goal
    assert row["plan_horizon_m"] > 0.0 and row["pe_m"] < 0.02 < row["ne_m"]


def test_standstill_inside_the_region_is_a_stop():
    row = _run("stay", 0.8)
    assert row["outcome"] == "success" and row["stop_reason"] == "standstill"
    assert 0.5 < row["ne_m"] <= 0.85 and not row["success_05"]  # a success at 1 m, not at 0.5 m
    short = _run("stay", 0.8, standstill_steps=3)
    assert short["steps"] == row["steps"] - 7  # the standstill_steps setting counts the steps of the stop


def test_standstill_outside_is_a_failure_with_ne_recorded():
    row = _run("stay-all", 0.0)
    assert row["outcome"] == "stopped" and not row["success"] and row["spl"] == 0.0
    assert row["stopped"] and row["stop_reason"] == "standstill" and row["steps"] == row["stop_step"] == 10
    start = row["_start"]
    assert (row["stop_x"], row["stop_y"]) == pytest.approx(tuple(start[:2]), abs=1e-6)
    assert row["ne_m"] == pytest.approx(float(np.hypot(*(start[:2] - row["_goal"])))) and row["ne_m"] > 1.0
    old = _run("stay-all", 0.0, success_rule="oracle-stop", max_seconds=5.0)  # the old rule: a stop ends nothing
    assert old["outcome"] == "stuck" and not old["stopped"]


def test_an_episode_that_starts_in_the_region_must_stop_there(monkeypatch):
    """With a success radius that holds the start (7.6 m: its goal is 7.5 m away, in sight), the old rule ends the
    episode as a success before any step; the stop rule runs it until the robot stops (a standstill of 10 steps)."""
    monkeypatch.setattr("eval.closed_loop.shortest_to_region", lambda *a, **k: 1.0)  # SPL's path: not under test
    old = _run("stay-all", 0.0, success_radius=7.6, success_rule="oracle-stop")
    assert nm.succeeded(old["_start"], old["_goal"], 7.6, None) and old["euclidean_m"] < 7.6
    assert old["success"] and old["steps"] == 0 and old["stop_reason"] == "oracle"
    new = _run("stay-all", 0.0, success_radius=7.6)
    assert new["success"] and new["steps"] == 10 and new["stop_reason"] == "standstill"  # not before its stop
