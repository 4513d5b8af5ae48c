"""eval.gym_env: the closed loop as a gymnasium.Env (check_env, episodes on the train split by default, wheel
odometry but no ground truth, the stop action and the success that needs it, vector form, and the same outcome as
the benchmark loop on the same commands)."""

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

SMALL = {"width": 32, "height": 24, "mount": "given"}  # 32x24 has too few floor pixels to estimate a mount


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
        np.testing.assert_allclose(env.action_space.low, [0.0, -lim.w_max, 0.0])
        np.testing.assert_allclose(env.action_space.high, [lim.v_max, lim.w_max, 1.0])
        obs, info = env.reset(seed=1)
        assert set(obs) == {"rgb", "depth", "intrinsics", "goal", "odometry"}
        assert obs["rgb"].shape == (24, 32, 3) and obs["rgb"].dtype == np.uint8
        assert obs["depth"].shape == (24, 32) and obs["depth"].dtype == np.float32 and (obs["depth"] >= 0).all()
        fx, fy, cx, cy = obs["intrinsics"]
        assert fx == fy and (cx, cy) == (15.5, 11.5)
        info_keys = {"outcome", "episode", "steps", "contacts", "stop_reason"}
        assert set(info) == info_keys  # no pose, nothing from the true state
        goal0 = obs["goal"].copy()
        assert np.hypot(*goal0) > 1.0  # start and goal are 4-10 m apart (geodesic)
        for _ in range(3):
            obs, _, _, _, info = env.step(np.array([0.3, 0.2, 0.0], np.float32))
            np.testing.assert_array_equal(obs["goal"], goal0)  # given once, in the start frame
            assert set(info) == info_keys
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
        assert e["split"] == "train"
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
            a = env.action_space.sample()
            _, r, term, trunc, info = env.step(a)
            assert np.isfinite(r)
            if term or trunc:
                break
        assert term or trunc
        assert info["outcome"] in ("collision", "stuck", "timeout", "success", "stopped")
        assert trunc == (info["outcome"] in ("stuck", "timeout")) and term == (not trunc)
        assert info["outcome"] != "timeout" or info["steps"] == 10
        assert (info["stop_reason"] == "reached") == (a[2] >= 0.5)  # a sampled stop ends it (then or never)
        with pytest.raises(RuntimeError):
            env.step(np.zeros(3, np.float32))
    finally:
        env.close()


def test_default_split_is_train_and_val_test_by_split():
    """The env draws the learned planners' training scenes unless told otherwise; val and test by ``split=``."""
    from eval.episodes import split_scene_seed
    from logogeo.sim import scene_seed
    from planners.train_config import TRAIN_SEED

    seeds = {}
    for split in (None, "val", "test"):
        env = _env(families=("home",), scenes=1, pairs=1, **({} if split is None else {"split": split}))
        try:
            _, info = env.reset(seed=0)
            assert info["episode"]["split"] == (split or "train") == env.split
            seeds[split] = int(env._runner._slot.scene.seed)
            _, info = env.reset(options={"episode": {"family": "home", "scene": 0, "pair": 0, "seed": 0}})
            assert info["episode"]["split"] == (split or "train")  # a dict without a split takes the env's
        finally:
            env.close()
    assert seeds[None] == split_scene_seed("train", 0, 0) == scene_seed(TRAIN_SEED, 0)  # planners' build_data
    assert seeds["val"] == split_scene_seed("val", 0, 0) and seeds["test"] == split_scene_seed("test", 0, 0)
    assert len(set(seeds.values())) == 3
    with pytest.raises(ValueError, match="unknown split"):
        _env(split="former-test")


def test_wheel_odometry_is_in_the_observation_as_the_benchmark_frames_carry_it():
    """obs["odometry"]: (0, 0, 0) at reset, then the world's noisy wheel odometry (the benchmark frames'
    RGBDFrame.odometry, seeded per episode as the loop seeds it): close to the driven motion, not exact."""
    from eval.closed_loop import Episode, WorldSlot
    from eval.episodes import EpisodeSpec, NavJob

    spec = EpisodeSpec("commercial", 1, 0, 0, "test")
    env = _env()
    try:
        obs, _ = env.reset(options={"episode": spec})
        assert env.observation_space["odometry"].contains(obs["odometry"])
        np.testing.assert_array_equal(obs["odometry"], np.zeros(3))
        odo = []
        for _ in range(8):
            obs, *_ = env.step(np.array([0.3, 0.1, 0.0], np.float32))
            odo.append(obs["odometry"].copy())
    finally:
        env.close()
    pose = np.zeros(3)
    for _ in range(8):
        pose = unicycle(pose, 0.3, 0.1, 1.0 / Limits().rate)
    assert np.hypot(*(odo[-1][:2] - pose[:2])) < 0.1 and not np.array_equal(odo[-1], pose)  # noisy, close
    # the benchmark loop's frames carry the same readings for the same commands
    settings = NavSettings(**SMALL, max_seconds=3.0)
    slot = WorldSlot(settings)
    try:
        e = Episode(NavJob("x", "oracle", spec), slot, _StraightPlanner(), settings, {}, PurePursuit())
        for k in range(8):
            frame, _ = e.sense()
            if k:
                np.testing.assert_allclose(frame.odometry, odo[k - 1], rtol=0, atol=1e-12)
            e.world.step(*(float(x) for x in np.array([0.3, 0.1], np.float32)))  # what the env applied
    finally:
        slot.close()


def test_stop_action_ends_the_episode_and_success_needs_it():
    """Driving into the region is no success; the stop action ends the episode there as one (the oracle-stop
    rule: success on entering); a stop far from the goal ends it as "stopped", a failure."""
    spec = EpisodeSpec("commercial", 1, 0, 0, "dev")
    settings = NavSettings(**SMALL, max_seconds=20.0)
    env = gym_env.NavEnv(settings=settings)
    try:
        _, _ = env.reset(options={"episode": spec})
        obs, r, term, trunc, info = env.step(np.array([0.3, 0.0, 1.0], np.float32))  # stop at once
        assert term and not trunc and info["outcome"] == "stopped" and info["stop_reason"] == "reached"
        assert r < 5.0  # no success bonus
        info, _ = _drive_env(env, spec, settings, stop_within=None, until_region=True)  # into the region, no stop
        assert info["outcome"] == "running" and info["stop_reason"] is None
        _, r, term, trunc, info = env.step(np.array([0.5, 0.5, 0.7], np.float32))  # stop (>= 0.5): the rest ignored
        assert term and info["outcome"] == "success" and info["stop_reason"] == "reached" and r > 5.0
    finally:
        env.close()
    old = gym_env.NavEnv(settings=NavSettings(**SMALL, max_seconds=20.0, success_rule="oracle-stop"))
    try:
        info, _ = _drive_env(old, spec, settings, stop_within=None)
        assert info["outcome"] == "success" and info["stop_reason"] == "oracle"  # on entering the region
    finally:
        old.close()


def _straight_line_waypoints(goal_current: np.ndarray) -> np.ndarray:
    """A straight plan from the robot to the goal (current chassis frame)."""
    t = np.linspace(0.0, 1.0, 20)[:, None]
    xy = t * goal_current[None, :]
    th = np.full((20, 1), np.arctan2(goal_current[1], goal_current[0]))
    return np.hstack([xy, th])


STOP_WITHIN = 0.25  # the planners' goal tolerance: REACHED


class _StraightPlanner:
    """A test planner for EpisodeRunner: the straight line to the goal, placed with the estimate; REACHED (the
    planner's stop) within STOP_WITHIN of it."""

    def reset(self, camera, mount, goal_start):
        self.goal_start = np.asarray(goal_start, float)

    def plan(self, frame, est):
        from planners.base import Plan, PlanStatus

        goal = xytheta_act_inverse(np.asarray(est.planar.xytheta, float), self.goal_start)
        if np.hypot(*goal) <= STOP_WITHIN:
            return Plan(np.zeros((1, 3)), goal=goal, status=PlanStatus.REACHED)
        return Plan(waypoints=_straight_line_waypoints(goal), goal=goal)


def _drive_env(env: gym_env.NavEnv, spec: EpisodeSpec, settings: NavSettings, stop_within: float | None = STOP_WITHIN,
               until_region: bool = False):
    """Turn toward the goal and drive, with obs["goal"] and dead reckoning of the env's own commands only; the stop
    action within ``stop_within`` of the goal (None: never). ``until_region``: return on entering the success
    radius (dead-reckoned), the episode still running."""
    obs, _ = env.reset(options={"episode": spec})
    ctrl = PurePursuit(settings.controller)
    pose = np.zeros(3)  # dead-reckoned, in the start frame
    rewards: list[float] = []
    info: dict = {}
    while True:
        goal = xytheta_act_inverse(pose, obs["goal"].astype(float))
        d = float(np.hypot(*goal))
        if until_region and d < 0.9 * settings.success_radius:
            return info, rewards
        stop = stop_within is not None and d <= stop_within
        v, w = (0.0, 0.0) if stop else ctrl.command(_straight_line_waypoints(goal))
        obs, r, term, trunc, info = env.step(np.array([v, w, float(stop)], np.float32))
        rewards.append(r)
        v, w = np.clip([v, w], env.action_space.low[:2], env.action_space.high[:2])  # what the env applied
        pose = unicycle(pose, float(v), float(w), 1.0 / Limits().rate)
        if term or trunc:
            return info, rewards


@pytest.mark.parametrize(("spec", "allow_contacts", "expected"), [
    (EpisodeSpec("commercial", 1, 0, 0, "dev"), False, "success"),  # dev: the scenes these outcomes were read on
    (EpisodeSpec("home", 0, 0, 0, "dev"), False, "collision"),
    (EpisodeSpec("home", 0, 0, 0, "dev"), True, "stuck"),  # pushes against the wall: contacts counted, then stuck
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
    assert info["stop_reason"] == row["stop_reason"]
    if info["outcome"] == "success":
        assert rewards[-1] > 5.0  # the success bonus
        assert row["stop_reason"] == "reached" and row["ne_m"] <= STOP_WITHIN + 0.05  # the stop, near the goal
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
            obs, r, term, trunc, info = venv.step(np.tile(np.array([0.2, 0.1, 0.0], np.float32), (2, 1)))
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
