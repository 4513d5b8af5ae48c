"""eval.gym_env: the closed loop as a gymnasium.Env (check_env, episodes, no ground truth, vector form, and the
same outcome as the benchmark loop on the same commands)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("mujoco")
gymnasium = pytest.importorskip("gymnasium")

from eval import gym_env  # noqa: E402
from eval.closed_loop import EpisodeRunner, NavSettings  # noqa: E402
from eval.controller import PurePursuit  # noqa: E402
from eval.episodes import EpisodeSpec, NavJob  # noqa: E402
from logogeo.lie.matrix import xytheta_act_inverse  # noqa: E402
from logogeo.sim import unicycle  # noqa: E402
from logogeo.sim.config import Limits  # noqa: E402

SMALL = {"width": 32, "height": 24}


def _env(**kw):
    return gym_env.NavEnv(**{**SMALL, "max_seconds": 3.0, **kw})


def test_check_env_passes():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(gym_env.ENV_ID, render_mode="rgb_array", **SMALL, max_seconds=2.0)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unbounded Box spaces (depth, goal): a warning, by design
            check_env(env.unwrapped)
        assert env.unwrapped.render().shape == (24, 32, 3)
    finally:
        env.close()


def test_spaces_limits_and_no_ground_truth():
    env = _env()
    try:
        lim = Limits()
        np.testing.assert_allclose(env.action_space.low, [0.0, -lim.w_max])
        np.testing.assert_allclose(env.action_space.high, [lim.v_max, lim.w_max])
        obs, info = env.reset(seed=1)
        assert set(obs) == {"rgb", "depth", "intrinsics", "goal"}
        assert obs["rgb"].shape == (24, 32, 3) and obs["rgb"].dtype == np.uint8
        assert obs["depth"].shape == (24, 32) and obs["depth"].dtype == np.float32 and (obs["depth"] >= 0).all()
        fx, fy, cx, cy = obs["intrinsics"]
        assert fx == fy and (cx, cy) == (15.5, 11.5)
        assert set(info) == {"outcome", "episode", "steps", "contacts"}  # no pose, nothing from the true state
        goal0 = obs["goal"].copy()
        assert np.hypot(*goal0) > 1.0  # start and goal are 4-10 m apart (geodesic)
        for _ in range(3):
            obs, _, _, _, info = env.step(np.array([0.3, 0.2], np.float32))
            np.testing.assert_array_equal(obs["goal"], goal0)  # given once, in the start frame
            assert set(info) == {"outcome", "episode", "steps", "contacts"}
    finally:
        env.close()


def test_seeding_matches_the_benchmark_specs():
    env = _env(families=("home",), scenes=2, pairs=3, run_seed=5)
    try:
        _, a = env.reset(seed=11)
        _, b = env.reset(seed=11)
        assert a["episode"] == b["episode"]
        e = a["episode"]
        assert e["family"] == "home" and e["scene"] in (0, 1) and e["pair"] in (0, 1, 2) and e["seed"] == 5
        spec = EpisodeSpec("commercial", 1, 0, 0)
        obs, info = env.reset(options={"episode": spec})
        assert {k: info["episode"][k] for k in ("family", "scene", "pair", "seed")} == \
            {"family": "commercial", "scene": 1, "pair": 0, "seed": 0}
        from eval.episodes import make_episode

        _, ep, _ = make_episode(spec)
        np.testing.assert_allclose(obs["goal"], ep.to_start_frame(ep.goal), atol=1e-5)
    finally:
        env.close()


def test_random_steps_end_by_timeout_or_earlier():
    env = _env(max_seconds=1.0)
    try:
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(10):
            _, r, term, trunc, info = env.step(env.action_space.sample())
            assert np.isfinite(r)
            if term or trunc:
                break
        assert term or trunc
        assert info["outcome"] in ("collision", "stuck", "timeout", "success")
        assert trunc == (info["outcome"] in ("stuck", "timeout")) and term == (not trunc)
        assert info["outcome"] != "timeout" or info["steps"] == 10
        with pytest.raises(RuntimeError):
            env.step(np.zeros(2, np.float32))
    finally:
        env.close()


def _straight_line_waypoints(goal_current: np.ndarray) -> np.ndarray:
    """A straight plan from the robot to the goal (current chassis frame)."""
    t = np.linspace(0.0, 1.0, 20)[:, None]
    xy = t * goal_current[None, :]
    th = np.full((20, 1), np.arctan2(goal_current[1], goal_current[0]))
    return np.hstack([xy, th])


class _StraightPlanner:
    """A test planner for EpisodeRunner: the straight line to the goal, placed with the estimate."""

    def reset(self, camera, mount, goal_start):
        self.goal_start = np.asarray(goal_start, float)

    def plan(self, frame, est):
        from planners.base import Plan

        goal = xytheta_act_inverse(np.asarray(est.planar.xytheta, float), self.goal_start)
        return Plan(waypoints=_straight_line_waypoints(goal), goal=goal)


def _drive_env(env: gym_env.NavEnv, spec: EpisodeSpec, settings: NavSettings):
    """Turn toward the goal and drive, with obs["goal"] and dead reckoning of the env's own commands only."""
    obs, _ = env.reset(options={"episode": spec})
    ctrl = PurePursuit(settings.controller)
    pose = np.zeros(3)  # dead-reckoned, in the start frame
    rewards = []
    while True:
        goal = xytheta_act_inverse(pose, obs["goal"].astype(float))
        v, w = ctrl.command(_straight_line_waypoints(goal))
        obs, r, term, trunc, info = env.step(np.array([v, w], np.float32))
        rewards.append(r)
        v, w = np.clip([v, w], env.action_space.low, env.action_space.high)  # what the env applied
        pose = unicycle(pose, float(v), float(w), 1.0 / Limits().rate)
        if term or trunc:
            return info, rewards


@pytest.mark.parametrize(("spec", "allow_contacts", "expected"), [
    (EpisodeSpec("commercial", 1, 0, 0), False, "success"),
    (EpisodeSpec("home", 0, 0, 0), False, "collision"),
    (EpisodeSpec("home", 0, 0, 0), True, "stuck"),  # pushes against the wall: contacts counted, then stuck
])
def test_same_outcome_as_the_benchmark_loop(spec, allow_contacts, expected):
    """The same commands give the same outcome, step count and contacts in the env as in EpisodeRunner."""
    settings = NavSettings(**SMALL, max_seconds=20.0, allow_contacts=allow_contacts)
    runner = EpisodeRunner([], settings)
    runner.planners["straight"] = _StraightPlanner()
    try:
        row = runner.run(NavJob("straight", "oracle", spec))
    finally:
        runner.close()
    env = gym_env.NavEnv(settings=settings)
    try:
        info, rewards = _drive_env(env, spec, settings)
    finally:
        env.close()
    assert row["outcome"] == expected
    assert info["outcome"] == row["outcome"]
    assert info["steps"] == row["steps"]
    assert info["contacts"] == row["collisions"]
    if info["outcome"] == "success":
        assert rewards[-1] > 5.0  # the success bonus
    if info["outcome"] == "collision":
        assert rewards[-1] < -5.0  # the collision penalty


def test_vector_env_steps_two():
    venv = gym_env.make_vector_env(2, **SMALL, max_seconds=0.5)
    try:
        obs, info = venv.reset(seed=0)
        assert obs["rgb"].shape == (2, 24, 32, 3) and obs["goal"].shape == (2, 2)
        assert "pose" not in info
        ended = np.zeros(2, bool)
        for _ in range(6):
            obs, r, term, trunc, info = venv.step(np.tile(np.array([0.2, 0.1], np.float32), (2, 1)))
            assert r.shape == (2,) and obs["depth"].shape == (2, 24, 32)
            ended |= term | trunc
        assert ended.all()  # 5 steps of timeout each (or earlier)
    finally:
        venv.close()


def test_registered_id():
    env = gymnasium.make("logogeo/Nav-v0", **SMALL)
    try:
        assert isinstance(env.unwrapped, gym_env.NavEnv)
    finally:
        env.close()
