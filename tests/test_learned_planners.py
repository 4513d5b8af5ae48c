"""The learned planners (``diffusion``, ``logoplanner``): action algebra, schedule, sampling, geometry tokens,
critic negatives, the shipped checkpoints, a planning step, and (slow) training, resuming and a closed loop."""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")
torch.set_num_threads(1)

import planners  # noqa: E402
from planners import _learned as L  # noqa: E402
from planners.base import Plan, PlanStatus  # noqa: E402

CKPT = Path(L.CHECKPOINTS)


def _camera():
    from logogeo.camera import PinholeCamera

    return PinholeCamera.from_fov(160, 120, math.radians(58.0))


def _mount():
    from logogeo.mount import CameraMount

    return CameraMount(height=0.6, pitch=math.radians(10.0))


def _wall_depth(camera, mount, wall_x: float, y_range=(-10.0, 10.0)) -> np.ndarray:
    """Depth of a flat floor plus a wall ``x = wall_x`` (chassis frame) over ``y_range``, 2 m tall."""
    R = mount.R_base_cam
    t = np.array([mount.forward, 0.0, mount.height])
    rays = camera.rays.astype(np.float64) @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = np.where(rays[..., 2] < 0, -t[2] / rays[..., 2], np.inf)
        s_wall = np.where(rays[..., 0] > 0, (wall_x - t[0]) / rays[..., 0], np.inf)
    hit = t + s_wall[..., None] * rays
    ok = (hit[..., 1] >= y_range[0]) & (hit[..., 1] <= y_range[1]) & (hit[..., 2] <= 2.0) & (hit[..., 2] >= 0)
    s = np.minimum(s_floor, np.where(ok, s_wall, np.inf))
    return np.where(np.isfinite(s) & (s < 20), s, 0.0).astype(np.float32)


def _frame_and_estimate(depth, camera, mount, xytheta=(0.0, 0.0, 0.0), index=0):
    from localizers.base import Estimate, Status
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE2, SE3

    T_world_base = SE3.from_planar(SE2.from_xytheta(*xytheta))
    T_world_cam = mount.camera_from_base(T_world_base)
    rng = np.random.default_rng(index)
    rgb = rng.integers(0, 255, depth.shape + (3,), dtype=np.uint8)
    frame = RGBDFrame(timestamp=0.1 * index, rgb=rgb, depth=depth, camera=camera, T_world_cam=T_world_cam, index=index)
    est = Estimate(T_world_cam=T_world_cam, status=Status.TRACKING, seconds=0.0, T_world_base=T_world_base,
                   planar=T_world_base.to_planar(), mount=mount, index=index)
    return frame, est


# ------------------------------------------------------------------------------ actions, negatives, labels
def test_actions_poses_round_trip():
    rng = np.random.default_rng(0)
    a = np.stack([rng.uniform(0, 0.2, 8), rng.uniform(-0.02, 0.02, 8), rng.uniform(-0.2, 0.2, 8)], -1)
    P = L.actions_to_poses(a)
    assert P.shape == (9, 3) and np.allclose(P[0], 0)
    assert np.allclose(L.poses_to_actions(P), a, atol=1e-12)
    # batched and in torch (the critic's chain) the same
    Pt = L._chain(torch.tensor(a[None], dtype=torch.float64))[0].numpy()
    assert np.allclose(Pt[:, :2], P[1:, :2], atol=1e-9)


def test_straight_actions_go_forward_and_turns_stay_in_place():
    P = L.actions_to_poses(np.tile([0.2, 0.0, 0.0], (4, 1)))
    assert np.allclose(P[-1], [0.8, 0.0, 0.0])
    P = L.actions_to_poses(np.tile([0.0, 0.0, 0.2], (4, 1)))
    assert np.allclose(P[-1, :2], 0.0) and math.isclose(P[-1, 2], 0.8)


def test_rotated_negatives_leave_smoothly_and_turn_by_at_most_60_degrees():
    rng = np.random.default_rng(1)
    expert = np.tile([0.2, 0.0, 0.0], (8, 1))
    neg = L.rotated_negatives(expert, rng, 50)
    assert neg.shape == (50, 8, 3)
    P = L.actions_to_poses(neg)
    end = np.degrees(np.arctan2(P[:, -1, 1], P[:, -1, 0]))
    assert (np.abs(end) <= 60.0 + 1e-6).all() and (np.abs(end) >= 10.0 - 1e-6).all()
    assert (end > 0).any() and (end < 0).any()  # both sides
    assert np.allclose(np.linalg.norm(P[:, -1, :2], axis=1), 1.6, atol=1e-6)  # rotation keeps the distance
    assert np.all(np.abs(P[:, 1, 2]) < math.radians(31))  # the first step bends gently


def test_clearance_label_is_zero_at_contact_and_one_when_clear():
    lab = L.clearance_label(np.array([0.0, 0.25, 0.4, 0.55, 2.0]))
    assert lab[0] == 0 and lab[1] == 0 and 0 < lab[2] < 1 and lab[3] == pytest.approx(1.0) and lab[4] == 1


# ------------------------------------------------------------------------------ schedule and sampling
def test_cosine_schedule_is_monotone_from_clean_to_noise():
    s = L.CosineSchedule(100)
    ab = s.alpha_bar.numpy()
    assert ab.shape == (100,) and ab[0] > 0.99 and ab[-1] < 1e-3 and (np.diff(ab) < 0).all()
    assert s.ddim_levels(10)[0] == 99 and s.ddim_levels(10)[-1] == 0 and len(s.ddim_levels(10)) == 10


def test_ddim_samples_are_clipped_and_the_head_trains():
    torch.manual_seed(0)
    cfg = L.HeadConfig(dim=32, heads=2, horizon=4, diffusion_steps=20, sample_steps=4)
    head = L.PlanningHead(cfg)
    ctx = head.context(torch.randn(2, 5, 32), torch.randn(2, 7, 32), torch.randn(2, 5))
    assert ctx.shape == (2, cfg.n_state + cfg.n_geometry + 1, 32)
    x = head.sample(ctx[:1], 16)
    assert x.shape == (16, 4, 3) and x.abs().max() <= 1.0
    # a fixed target is learnt: the loss falls
    a = torch.full((8, 4, 3), 0.5)
    cands, labels = a[:, None].repeat(1, 2, 1, 1), torch.tensor([[1.0, 0.0]]).repeat(8, 1)
    cands[:, 1] = -0.5
    opt = torch.optim.Adam(head.parameters(), 3e-3)
    mem_s, mem_g, goal = torch.randn(8, 5, 32), torch.randn(8, 7, 32), torch.randn(8, 5)
    first = None
    for _ in range(40):
        los = head.losses(head.context(mem_s, mem_g, goal), a, cands, labels)
        tot = los["diffusion"] + los["critic"]
        first = first if first is not None else float(tot.detach())
        opt.zero_grad()
        tot.backward()
        opt.step()
    assert float(tot.detach()) < 0.5 * first
    with torch.no_grad():
        ctx = head.context(mem_s[:1], mem_g[:1], goal[:1])
        s = head.score(ctx, torch.stack([a[0], cands[0, 1]]))
    assert s[0] > s[1]


# ------------------------------------------------------------------------------ geometry tokens
def test_bev_grid_places_a_wall_ahead_and_floor_around():
    from planners.diffusion import GeometryConfig, bev_grid, frame_points

    cam, mount, g = _camera(), _mount(), GeometryConfig()
    depth = _wall_depth(cam, mount, 2.0)
    obst, floor = frame_points(depth, cam.rays, mount.matrix_base_cam, g)
    assert len(obst) > 10 and np.allclose(obst[:, 0], 2.0, atol=0.05)
    assert len(floor) > 10 and (floor[:, 0] <= 2.0 + 1e-3).all()
    bev = bev_grid([(obst, floor)], np.zeros((1, 3)), g)
    col = int((2.0 - g.x_min) / g.resolution)
    assert bev.shape == (2, 32, 32) and bev[0, :, col].max() > 0.5 and bev[0, :, :col - 1].max() == 0.0
    # the same points seen from a frame 1 m further back land 1 m closer in the current frame
    bev2 = bev_grid([(obst, floor)], np.array([[-1.0, 0.0, 0.0]]), g)
    assert bev2[0, :, int((1.0 - g.x_min) / g.resolution)].max() > 0.5


# ------------------------------------------------------------------------------ shipped checkpoints
@pytest.mark.parametrize("variant", ["diffusion", "logoplanner"])
def test_shipped_checkpoint_is_small_safetensors_with_config(variant):
    path = CKPT / f"{variant}.safetensors"
    assert path.exists(), f"{path} missing: train with `logogeo train planner --variant {variant} --ship`"
    assert path.stat().st_size <= 10 * 2**20
    meta = L.read_metadata(path)
    assert meta["format"] == L.FORMAT and meta["variant"] == variant
    assert meta["head"]["horizon"] >= 8 and meta["summary"]["train_seconds"] <= 30 * 60


def test_registry_creates_both_learned_planners():
    assert {"diffusion", "logoplanner"} <= set(planners.available())
    with pytest.raises(planners.ConfigError):
        planners.create("diffusion", no_such_key=1)
    with pytest.raises(ValueError, match="planner checkpoint"):
        planners.create("diffusion", checkpoint=str(CKPT / "logoplanner.safetensors"))


def _run_steps(name: str, steps: int = 6, wall_x: float = 3.0, goal=(5.0, 0.0)):
    cam, mount = _camera(), _mount()
    p = planners.create(name, seed=0)
    p.reset(cam, mount, np.asarray(goal))
    depth = _wall_depth(cam, mount, wall_x, (-0.6, 0.6))
    plans, ms = [], []
    for k in range(steps):
        f, e = _frame_and_estimate(depth, cam, mount, index=k)
        t0 = time.perf_counter()
        plans.append(p.plan(f, e))
        ms.append((time.perf_counter() - t0) * 1e3)
    return p, plans, ms


@pytest.mark.parametrize("name", ["diffusion", "logoplanner"])
def test_a_planning_step_gives_16_ranked_candidates(name):
    p, plans, ms = _run_steps(name)
    pl = plans[-1]
    assert isinstance(pl, Plan) and pl.status in (PlanStatus.OK, PlanStatus.NO_PATH)
    hc = p.model.head.cfg
    assert pl.candidates.shape == (16, hc.horizon + 1, 3) and pl.scores.shape == (16,)
    assert ((pl.scores >= 0) & (pl.scores <= 1)).all()
    assert np.allclose(pl.candidates[:, 0], 0.0)  # every candidate starts at the robot
    assert np.isfinite(pl.waypoints).all() and np.allclose(pl.waypoints[0], 0.0)
    if pl.status == PlanStatus.OK:  # the chosen plan is a candidate (possibly trimmed at the goal)
        assert any(np.allclose(pl.waypoints, c[: len(pl.waypoints)]) for c in pl.candidates)
    # steps are plausible unicycle motions: at most the top speed over a token
    step = np.linalg.norm(np.diff(pl.candidates[..., :2], axis=1), axis=-1)
    assert step.max() <= hc.action_scale[0] * math.sqrt(2) + 1e-6
    assert statistics.median(ms[1:]) < 250  # the 50 ms bar is measured by bench/learned_planners.py


def test_planning_is_seeded_and_reset_restores_the_noise():
    _, a, _ = _run_steps("diffusion", steps=2)
    _, b, _ = _run_steps("diffusion", steps=2)
    assert np.allclose(a[-1].candidates, b[-1].candidates)


def test_low_critic_scores_turn_in_place():
    p = planners.create("diffusion", min_score=1.01)  # nothing passes: turn in place towards the goal
    cam, mount = _camera(), _mount()
    p.reset(cam, mount, np.array([0.0, 4.0]))
    f, e = _frame_and_estimate(_wall_depth(cam, mount, 3.0), cam, mount)
    pl = p.plan(f, e)
    assert pl.status == PlanStatus.NO_PATH and np.allclose(pl.waypoints[:, :2], 0) and pl.waypoints[-1, 2] > 0


def test_diffusion_follows_the_localizer_goal_and_logoplanner_ignores_it():
    cam, mount = _camera(), _mount()
    depth = _wall_depth(cam, mount, 6.0)
    for name in ("diffusion", "logoplanner"):
        p = planners.create(name)
        p.reset(cam, mount, np.array([3.0, 0.0]))
        f, e = _frame_and_estimate(depth, cam, mount, xytheta=(0.0, 0.0, math.pi / 2))
        pl = p.plan(f, e)
        if name == "diffusion":  # the estimate says we face +y: the goal is to the right
            assert np.allclose(pl.goal, [0.0, -3.0], atol=1e-9)
        else:  # its own odometry starts at the start frame: the goal is ahead, whatever the estimate
            assert np.allclose(pl.goal, [3.0, 0.0], atol=1e-9)
        pl = p.plan(f, None) if name == "logoplanner" else pl
        assert np.isfinite(pl.waypoints).all()


def test_diffusion_reaches_and_stops():
    cam, mount = _camera(), _mount()
    p = planners.create("diffusion")
    p.reset(cam, mount, np.array([0.1, 0.0]))
    f, e = _frame_and_estimate(_wall_depth(cam, mount, 3.0), cam, mount)
    assert p.plan(f, e).status == PlanStatus.REACHED


def test_the_policy_stops_when_its_plan_collapses_near_the_goal():
    """arrive_radius: a plan of a few centimetres with the goal within the radius is the policy's stop
    (REACHED); a longer plan, a goal beyond the radius, or the rule switched off keeps planning."""
    torch = pytest.importorskip("torch")
    hc_steps = planners.create("diffusion").model.head.cfg.horizon
    still = torch.zeros((4, hc_steps, 3))
    ahead = torch.zeros((4, hc_steps, 3))
    ahead[..., 0] = 1.0  # every token at the top speed: about 2 m of plan
    scores = torch.full((4,), 0.9)
    cases = [(0.5, still, (0.4, 0.0), PlanStatus.REACHED), (0.0, still, (0.4, 0.0), PlanStatus.OK),
             (0.5, still, (0.8, 0.0), PlanStatus.OK), (0.5, ahead, (0.0, 0.45), PlanStatus.OK)]
    for radius, acts, goal, want in cases:
        p = planners.create("diffusion", arrive_radius=radius)
        pl = p._rank(acts, scores, np.array(goal), {})
        assert pl.status == want, (radius, goal, pl.status)
        if want == PlanStatus.REACHED:
            assert np.allclose(pl.waypoints, 0.0) and "arrived" in pl.info["reason"]
    with pytest.raises(Exception, match="arrive_radius"):
        planners.create("diffusion", arrive_radius=-1.0)


# ------------------------------------------------------------------------------ training (slow)
@pytest.mark.slow
def test_tiny_training_run_resumes_and_loads_into_the_planner(tmp_path):
    from planners.train import DataConfig, TrainConfig, train

    data = DataConfig(scenes=1, val_scenes=1, episodes=1, sample_every=8)
    cfg = TrainConfig(variant="diffusion", steps=4, eval_every=4, batch=8, warmup=2, data=data)
    r = train(cfg, tmp_path / "run", tmp_path / "data", progress=False)
    assert r["step"] == 4 and (tmp_path / "run" / "model.safetensors").exists()
    assert (tmp_path / "run" / "curves.png").exists() and (tmp_path / "run" / "metrics.jsonl").exists()
    cfg2 = TrainConfig(variant="diffusion", steps=6, eval_every=100, batch=8, warmup=2, data=data)
    r2 = train(cfg2, tmp_path / "run", tmp_path / "data", progress=False)  # resumes from last.pt
    assert r2["step"] == 6
    p = planners.create("diffusion", checkpoint=str(tmp_path / "run" / "model.safetensors"))
    cam, mount = _camera(), _mount()
    p.reset(cam, mount, np.array([4.0, 0.0]))
    f, e = _frame_and_estimate(_wall_depth(cam, mount, 3.0), cam, mount)
    assert p.plan(f, e).candidates.shape[0] == 16


@pytest.mark.slow
def test_planner_data_is_rendered_through_per_scene_sensor_draws_and_resumes_elsewhere(tmp_path):
    import json
    import shutil

    from planners.train import DataConfig, TrainConfig, train
    from planners.train_data import data_digest, scene_profile

    data = DataConfig(scenes=1, val_scenes=1, episodes=1, sample_every=8)
    from planners.train_config import DATA_FORMAT

    # policy negatives redrawn at steps 2 and 4 (planners.train_policy): the resume below reads the bank back
    cfg = TrainConfig(variant="diffusion", steps=5, eval_every=100, batch=8, warmup=2, data=data,
                      policy_start=2, policy_every=2, policy_refresh=16)
    a = train(cfg, tmp_path / "a", tmp_path / "data", progress=False)
    bank = np.load(tmp_path / "a" / "policy_bank.npz")
    assert int(bank["step"]) == 4 and 0 < bank["have"].sum() <= 32
    assert ((bank["labels"] >= 0) & (bank["labels"] <= 1)).all() and np.abs(bank["cands"][bank["have"]]).sum() > 0
    meta = json.loads((tmp_path / "data" / "meta.json").read_text())
    assert meta["format"] == DATA_FORMAT and meta["sensor"] == {"base": "kinect-v1", "spread": 0.5, "per": "scene"}
    assert [(m["split"], m["index"]) for m in meta["scenes"]] == [(0, 0), (1, 0)]
    for m in meta["scenes"]:
        assert m["sensor"] == scene_profile(data, m["split"], m["index"]).to_dict()
        assert m["sensor"]["name"].startswith("kinect-v1~")
    # stopped at step 3, the out folder and the data copied elsewhere, resumed to 5: the same weights
    b = train(cfg, tmp_path / "b", tmp_path / "data", progress=False, stop_at=3)
    assert b["step"] == 3 and b["total_steps"] == 5
    shutil.copytree(tmp_path / "b", tmp_path / "moved" / "run")
    shutil.copytree(tmp_path / "data", tmp_path / "moved" / "data")
    c = train(cfg, tmp_path / "moved" / "run", tmp_path / "moved" / "data", progress=False)
    assert c["step"] == 5 and c["data_digest"] == a["data_digest"] == data_digest({"geometry": tmp_path / "data" /
                                                                                   "geometry.npz"})
    from safetensors.torch import load_file

    ta = load_file(tmp_path / "a" / "model.safetensors")
    tc = load_file(tmp_path / "moved" / "run" / "model.safetensors")
    assert ta.keys() == tc.keys() and all(torch.equal(ta[k], tc[k]) for k in ta)
    m = L.read_metadata(tmp_path / "moved" / "run" / "model.safetensors")
    assert m["sensor"]["base"] == "kinect-v1" and m["data_digest"] == a["data_digest"]
    assert (m["commit"] == "unknown" or len(m["commit"]) == 40) and m["run"]["total_steps"] == 5
    from logogeo.config import ConfigError

    with pytest.raises(ConfigError, match="another config"):  # resuming with another recipe is refused
        train(TrainConfig(variant="diffusion", steps=5, batch=16, warmup=2, data=data), tmp_path / "moved" / "run",
              tmp_path / "moved" / "data", progress=False)


@pytest.mark.slow
def test_a_stopped_data_render_goes_on_at_the_next_scene_and_gives_the_same_arrays(tmp_path, monkeypatch):
    from planners import train_data as TD
    from planners.train import DataConfig

    data = DataConfig(scenes=2, val_scenes=1, episodes=1, sample_every=8)
    ref = TD.build_data(tmp_path / "ref", data, progress=False)
    assert not (tmp_path / "ref" / "parts").exists()  # the parts go once the arrays are written
    real, calls = TD._render_scene, []

    def stop_at_the_third(run, cam, split, i):  # type: ignore[no-untyped-def]
        calls.append((split, i))
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(run, cam, split, i)

    monkeypatch.setattr(TD, "_render_scene", stop_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        TD.build_data(tmp_path / "d", data, progress=False)
    assert sorted(p.name for p in (tmp_path / "d" / "parts").iterdir()) == ["0_0.pkl", "0_1.pkl"]
    calls.clear()
    files = TD.build_data(tmp_path / "d", data, progress=False)
    assert calls == [(1, 0)]  # only the scene the stopped build had not finished is rendered
    with np.load(ref["geometry"]) as a, np.load(files["geometry"]) as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    assert TD.data_digest(files) == TD.data_digest(ref)
    assert not (tmp_path / "d" / "parts").exists()


@pytest.mark.slow
def test_sharded_renders_with_a_backbone_give_the_geometry_of_one_render_without(tmp_path):
    """Two shards render their scenes into the parts; the last call writes the arrays. The geometry equals
    a build without a backbone (the backbone changes no frame and no draw)."""
    from localizers.implicit.checkpoint import DEFAULT_CHECKPOINT
    from planners import train_data as TD
    from planners.train import DataConfig

    data = DataConfig(scenes=2, val_scenes=1, episodes=1, sample_every=8)
    ref = TD.build_data(tmp_path / "ref", data, progress=False)
    for k in range(2):
        TD.build_data(tmp_path / "d", data, str(DEFAULT_CHECKPOINT), progress=False, shard=(k, 2))
    assert not (tmp_path / "d" / "geometry.npz").exists()
    assert len(list((tmp_path / "d" / "parts").iterdir())) == 3
    files = TD.build_data(tmp_path / "d", data, str(DEFAULT_CHECKPOINT), progress=False)
    with np.load(ref["geometry"]) as a, np.load(files["geometry"]) as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    with np.load(files["backbone"]) as z, np.load(files["geometry"]) as g:
        assert len(z["split"]) == len(g["split"])
        err = np.linalg.norm(z["goal_own"] - g["goal"], axis=1)
        assert np.all(err[z["travelled"] == 0] < 1e-5)  # at an episode's start the own goal is the true one
        assert 0 < np.median(err[z["travelled"] > 2]) < 1.0  # then the own odometry drifts, boundedly
    import json

    err = json.loads((tmp_path / "d" / "backbone.json").read_text())["odometry_error"]
    assert 0 < err["per_metre_median"] < 0.2


@pytest.mark.slow
def test_tiny_logoplanner_stage2_bundles_the_backbone(tmp_path):
    from planners.train import DataConfig, TrainConfig, train

    data = DataConfig(scenes=1, val_scenes=1, episodes=1, sample_every=8)
    cfg = TrainConfig(variant="logoplanner", steps=3, eval_every=3, batch=8, warmup=2, data=data)
    train(cfg, tmp_path / "run", tmp_path / "data", progress=False)
    meta = L.read_metadata(tmp_path / "run" / "model.safetensors")
    assert meta["variant"] == "logoplanner" and meta["backbone_config"]["window"] == 4
    assert meta["memory"] == [0, 4, 8]
    z = np.load(tmp_path / "data" / "backbone.npz")
    assert z["point_features"].shape[1:3] == (3, 48) and z["patch_points"].shape[1:] == (3, 48, 5)
    assert z["goal_own"].shape == (len(z["split"]), 2) and (z["travelled"] >= 0).all()
    assert meta["patch_channels"] == 5 and meta["summary"]["goal_noise_per_metre"] > 0
    p = planners.create("logoplanner", checkpoint=str(tmp_path / "run" / "model.safetensors"))
    cam, mount = _camera(), _mount()
    p.reset(cam, mount, np.array([4.0, 0.0]))
    f, e = _frame_and_estimate(_wall_depth(cam, mount, 3.0), cam, mount)
    for _ in range(3):
        assert p.plan(f, e).candidates.shape[0] == 16
    pf, xyz = p._geometry_memory()
    assert pf.shape == (1, 3, 48, 128) and xyz.shape == (1, 3, 48, 5)
    bb = p.model.backbone.state_dict()
    from localizers.implicit.checkpoint import load_model

    ref, _ = load_model(tmp_path / "data" / "backbone.safetensors")
    assert all(torch.equal(bb[k], v) for k, v in ref.state_dict().items())  # stage 2 leaves the backbone frozen
    # a DAgger round: the policy drives on a training scene, the expert labels its states, stage 2 goes on
    from dataclasses import replace

    from eval.dagger import collect
    from eval.nav_settings import NavSettings

    ckpt = str(tmp_path / "run" / "model.safetensors")
    summ = collect(tmp_path / "r1", episodes=1, checkpoint=ckpt, progress=False, echo=lambda s: None,
                   settings=NavSettings(max_seconds=2.0))
    r1 = np.load(tmp_path / "r1" / "backbone.npz")
    assert summ["samples"] == len(r1["split"]) > 0 and r1["patch_points"].shape[1:] == (3, 48, 5)
    assert (np.load(tmp_path / "r1" / "geometry.npz")["split"] == 0).all()
    before = meta["summary"]["samples"]
    res = train(replace(cfg, dagger=str(tmp_path / "r1"), init=ckpt, steps=2, eval_every=2),
                tmp_path / "run_r1", tmp_path / "data", progress=False)
    assert res["samples"] == before + summ["samples"] and res["data_digest"] != meta["summary"]["data_digest"]


@pytest.mark.slow
def test_diffusion_closed_loop_episode_runs():
    from eval.navigate import EpisodeRunner, EpisodeSpec, NavJob, NavSettings

    r = EpisodeRunner(["diffusion"], NavSettings(max_seconds=6.0))
    row = r.run(NavJob("diffusion", "oracle", EpisodeSpec("home", 0, 0)))
    r.close()
    assert row["outcome"] in ("success", "timeout", "collision", "stuck") and row["steps"] > 0
    assert row["path_length_m"] > 0.2  # it moves


def test_geometry_memory_moves_points_with_the_own_odometry():
    """A memory window's patch points reach the current chassis frame through the planner's own pose."""
    from logogeo.lie import SE2
    from planners.logoplanner import move_planar

    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(size=(2, 3, 5, 3)), rng.uniform(0, 1, (2, 3, 5, 1)),
                          rng.uniform(0.3, 4, (2, 3, 5, 1))], -1)
    pts[0, 1, 2] = 0.0  # a patch without valid depth: no point to move
    rel = rng.uniform(-1, 1, size=(2, 3, 3))
    got = move_planar(pts, rel)
    for i in range(2):
        for m in range(3):
            T = SE2.from_xytheta(rel[i, m])
            want = np.where(pts[i, m, :, 3:4] > 0, T.act(pts[i, m, :, :2]), 0.0)
            np.testing.assert_allclose(got[i, m, :, :2], want, atol=1e-12)
            np.testing.assert_allclose(got[i, m, :, 2:], pts[i, m, :, 2:])
    np.testing.assert_array_equal(got[0, 1, 2], 0.0)
    p = planners.create("logoplanner")
    cam, mount = _camera(), _mount()
    p.reset(cam, mount, np.array([4.0, 0.0]))
    f = torch.zeros(48, 128)
    xyz = np.array([[1.0, 0.0, 0.5, 1.0, 1.2]] * 48)
    p._memory.append((f, xyz, np.array([0.0, 0.0, 0.0])))
    p.pose = np.array([1.0, 0.0, math.pi / 2])  # moved 1 m forward, turned left
    _, moved = p._geometry_memory()
    np.testing.assert_allclose(moved[0, 0].numpy(), [[0.0, 0.0, 0.5, 1.0, 1.2]] * 48, atol=1e-6)


def test_a_patch_without_depth_is_no_point_and_tokens_carry_validity():
    """patch_points: the mean over valid pixels, their fraction and the smallest depth; a patch with no
    valid pixel is all zeros (no phantom point at the chassis origin)."""
    from planners.logoplanner import patch_points

    rng = np.random.default_rng(1)
    wp = torch.from_numpy(rng.normal(size=(1, 4, 8, 3)))
    depth = torch.from_numpy(rng.uniform(0.5, 3.0, (1, 4, 8)))
    depth[0, :, 4:] = 0.0  # the right patch has no depth
    depth[0, 0, 0] = 0.0  # one hole in the left one
    got = patch_points(wp, depth, 4)[0].numpy()
    assert got.shape == (2, 5)
    ok = depth[0, :, :4].numpy() > 0
    np.testing.assert_allclose(got[0, :3], wp[0, :, :4].numpy()[ok].mean(0), atol=1e-12)
    np.testing.assert_allclose(got[0, 3], 15 / 16)
    np.testing.assert_allclose(got[0, 4], depth[0, :, :4].numpy()[ok].min())
    np.testing.assert_array_equal(got[1], 0.0)


def test_the_own_chain_follows_the_backbone_and_coasts_over_an_implausible_step():
    """EpisodeChain.own_trajectory chains the backbone's previous-frame poses with the planner's rule: an
    increment beyond the step limits is replaced by the last good one."""
    from logogeo.lie import SE2
    from planners.train_backbone import EpisodeChain

    inc = [np.array([0.1, 0.0, 0.05]), np.array([0.12, 0.01, -0.02]), np.array([5.0, 0.0, 0.0])]
    prev = np.stack([np.zeros(3)] + [SE2.from_xytheta(i).inverse().xytheta for i in inc])
    chain = EpisodeChain(None, (0,), np.zeros((4, 3)), np.zeros(2))  # type: ignore[arg-type]
    est = chain.own_trajectory(prev)
    want = [SE2.from_xytheta(np.zeros(3))]
    for i in [inc[0], inc[1], inc[1]]:  # the 5 m step is implausible: the velocity repeats
        want.append(want[-1] @ SE2.from_xytheta(i))
    np.testing.assert_allclose(est, np.stack([w.xytheta for w in want]), atol=1e-12)


def test_policy_negatives_replace_the_last_rotated_negatives_only_where_drawn():
    from planners.train_policy import PolicyNegatives

    class _Data:
        arrays = {"actions": torch.zeros(4, 8, 3), "pose_world": torch.zeros(4, 3)}
        train_idx = np.arange(4)

    bank = PolicyNegatives(_Data(), 0, 2, every=10, start=20, refresh=4)
    assert not bank.due(10) and bank.due(20) and bank.due(30) and not bank.due(25)
    bank.cands[1] = 7.0
    bank.labels[1] = 0.25
    bank.have[1] = True
    b = {"cands": torch.zeros(2, 6, 8, 3), "labels": torch.ones(2, 6)}
    got = bank.apply(b, np.array([0, 1]))
    assert torch.equal(got["cands"][0], b["cands"][0]) and torch.equal(got["labels"][0], b["labels"][0])
    assert (got["cands"][1, 4:] == 7.0).all() and (got["cands"][1, :4] == 0.0).all()
    assert torch.equal(got["labels"][1], torch.tensor([1, 1, 1, 1, 0.25, 0.25]))
    assert (b["cands"] == 0).all()  # the cached batch is not changed in place


def test_the_own_odometry_error_is_per_metre_travelled():
    from planners.train_backbone import odometry_error

    own = np.array([[1.0, 0.0], [2.0, 0.3], [0.0, 0.0]])
    true = np.array([[1.0, 0.1], [2.0, 0.0], [0.0, 0.5]])
    e = odometry_error(own, true, np.array([2.0, 3.0, 0.2]))
    assert e["samples"] == 2  # the sample 0.2 m into its episode is left out
    np.testing.assert_allclose(e["per_metre_median"], 0.075)
    np.testing.assert_allclose(e["per_metre_rms"], np.sqrt((0.05 ** 2 + 0.1 ** 2) / 2))


def test_a_damaged_planner_checkpoint_is_refused_naming_its_path(tmp_path: Path) -> None:
    from logogeo.checkpoint import CheckpointError

    data = bytearray((CKPT / "diffusion.safetensors").read_bytes())
    data[-100] ^= 0xFF  # one flipped byte in the last tensor: the digest no longer matches
    bad = tmp_path / "diffusion.safetensors"
    bad.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=str(bad)):
        L.load_checkpoint(bad, "diffusion")
