"""The shared training loop (logogeo.training) and the config-built command lines."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from logogeo import training  # noqa: E402
from logogeo.dataclass_fields import argument_parser, build, option_fields, parse_args  # noqa: E402


# ------------------------------------------------------------------------------ the old formulas (references)
def _old_implicit_lr(step: int, total: int, lr: float, warmup: int) -> float:
    if step < warmup:
        return lr * (step + 1) / warmup
    t = min(1.0, (step - warmup) / max(1, total - warmup))
    return lr * (0.03 + 0.97 * 0.5 * (1 + math.cos(math.pi * t)))


def _old_planner_lr(s: int, n: int, lr: float, warmup: int) -> float:
    if s < warmup:
        return lr * (s + 1) / warmup
    return lr * 0.5 * (1 + math.cos(math.pi * min(1.0, (s - warmup) / max(n - warmup, 1))))


def _lrs(warmup: int, total: int, floor: float, unknown: int, n: int, lr: float, fix_at: int | None = None,
         fixed: int = 0) -> list[float]:
    p = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.AdamW([p], lr=lr)
    sched = training.warmup_cosine(opt, warmup, total, floor=floor, unknown_total=unknown)
    out = []
    for s in range(n):
        out.append(opt.param_groups[0]["lr"])
        opt.step()
        if fix_at is not None and s + 1 == fix_at:
            sched.lr_lambdas[0].total = fixed
        sched.step()
    return out


@pytest.mark.parametrize("warmup,total", [(100, 400), (2, 6), (200, 1000), (1, 1)])
def test_scheduler_matches_the_old_warmup_cosine_formulas(warmup: int, total: int) -> None:
    n = total + 20  # past the end the rate stays at the floor
    got = _lrs(warmup, total, 0.03, 10**9, n, 1.5e-3)
    ref = [_old_implicit_lr(s, total, 1.5e-3, warmup) for s in range(n)]
    np.testing.assert_allclose(got, ref, rtol=1e-12)
    got = _lrs(warmup, total, 0.0, 10**6, n, 1e-3)
    ref = [_old_planner_lr(s, total, 1e-3, warmup) for s in range(n)]
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-18)


def test_scheduler_follows_a_total_fixed_after_the_first_steps() -> None:
    """A time budget fixes the total after the probe steps; before that the placeholder stands in."""
    got = _lrs(2, 0, 0.03, 10**9, 60, 1.5e-3, fix_at=12, fixed=50)
    ref = [_old_implicit_lr(s, 50 if s >= 12 else 10**9, 1.5e-3, 2) for s in range(60)]
    np.testing.assert_allclose(got, ref, rtol=1e-12)


# ------------------------------------------------------------------------------ device and backend
def test_device_resolution_and_backend() -> None:
    assert training.resolve_device("cpu").type == "cpu"
    assert training.ddp_backend(torch.device("cpu")) == "gloo" and training.ddp_backend("cuda:0") == "nccl"
    with pytest.raises(ValueError, match="device must be auto"):
        training.resolve_device("tpu")
    if not torch.cuda.is_available():
        assert training.resolve_device("auto").type == "cpu"
        with pytest.raises(ValueError, match="no CUDA"):
            training.resolve_device("cuda")


# ------------------------------------------------------------------------------ the loop on a toy problem
def _toy_fit(out: Path, steps: int, minutes: float = 5.0, resume: bool = True, **kw) -> tuple[training.LoopState, list]:
    env = training.setup("cpu")
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 1)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-2)
    sched = training.warmup_cosine(opt, 2, steps)
    exported: list[int] = []
    w = torch.tensor([[1.0, -2.0, 0.5]])

    def sample(rng: np.random.Generator) -> torch.Tensor:
        return torch.from_numpy(rng.normal(size=(8, 3)).astype(np.float32))

    def loss(m, x, rng):
        e = ((m(x) - x @ w.T) ** 2).mean()
        return e, {"mse": e}

    st = training.fit(env=env, model=model, optimizer=opt, scheduler=sched, budget=training.Budget(minutes, steps),
                      seed=0, out=out, sample=sample, loss=loss,
                      validate=lambda: {"w_err": float((model.weight - w).norm().detach())},
                      export=lambda s: exported.append(s.step),
                      plot=lambda s, p: training.plot_curves(s.history, s.vals, p, ("mse",), [("w", ("w_err",), True)]),
                      eval_every=2, progress=False, resume=resume, **kw)
    st.weights = model.weight.detach().clone()  # type: ignore[attr-defined]
    return st, exported


def test_fit_runs_resumes_and_writes_its_files(tmp_path: Path) -> None:
    a, exported = _toy_fit(tmp_path / "a", 3)
    assert a.step == a.total == 3 and exported[-1] == 3
    for f in ("last.pt", "metrics.jsonl", "curves.png"):
        assert (tmp_path / "a" / f).exists(), f
    lines = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert [v["step"] for v in lines] == [2, 3] and "w_err" in lines[-1]
    assert [h["lr"] for h in a.history][:2] == pytest.approx([5e-3, 1e-2])
    b, _ = _toy_fit(tmp_path / "a", 5)  # an explicit step count extends the finished run
    c, _ = _toy_fit(tmp_path / "c", 5)
    assert b.step == 5 and [h["lr"] for h in b.history] == pytest.approx([h["lr"] for h in c.history])
    assert [h["mse"] for h in b.history] == pytest.approx([h["mse"] for h in c.history], rel=1e-5)


def test_minutes_never_cut_a_run_short(tmp_path: Path) -> None:
    lines: list[str] = []
    st, _ = _toy_fit(tmp_path / "t", 30, minutes=1e-6, echo=lines.append)  # the budget is spent at once
    assert st.step == st.total == 30 and st.vals[-1]["step"] == 30 and not st.estimated
    # after the probe steps: the speed, the run's wall time and the steps that fit in --minutes
    assert any("s/step: 30 steps take about" in x and "would fit about" in x for x in lines), lines


def test_minutes_alone_fix_the_step_count_before_the_first_step(tmp_path: Path) -> None:
    lines: list[str] = []
    st, _ = _toy_fit(tmp_path / "m", 0, minutes=0.002, echo=lines.append)
    assert st.estimated and st.total >= 1 and st.step == st.total and st.seconds_per_step > 0
    assert any(f"the run is {st.total} steps" in x for x in lines), lines
    saved = torch.load(tmp_path / "m" / "last.pt", weights_only=True)
    assert saved["total_steps"] == st.total and saved["estimated"]
    # the same run as --steps <that count>: the schedule spans it from step 0, the dry probe changed nothing
    ref, _ = _toy_fit(tmp_path / "ref", st.total)
    assert [h["lr"] for h in st.history] == [h["lr"] for h in ref.history]
    assert torch.equal(st.weights, ref.weights)
    again, _ = _toy_fit(tmp_path / "m", 0, minutes=5.0)  # a resume keeps the recorded count: no new estimate
    assert again.total == st.total and again.step == st.total


def test_a_stopped_run_copied_elsewhere_resumes_to_the_same_weights(tmp_path: Path) -> None:
    import shutil

    sig = {"lr": 1e-2, "model": {"dim": 3}}
    a, _ = _toy_fit(tmp_path / "a", 7, signature=sig, data_digest="d1")
    b, _ = _toy_fit(tmp_path / "b", 7, signature=sig, data_digest="d1", stop_at=3)
    assert b.step == 3 and b.total == 7 and len(b.vals) == 1  # step 2's validation; no final one at the stop
    shutil.copytree(tmp_path / "b", tmp_path / "elsewhere")
    c, _ = _toy_fit(tmp_path / "elsewhere", 7, signature=sig, data_digest="d1")
    assert c.step == 7 and torch.equal(c.weights, a.weights)
    assert [h["lr"] for h in c.history] == [h["lr"] for h in a.history]
    saved = torch.load(tmp_path / "elsewhere" / "last.pt", weights_only=True)
    for k in ("model", "optimizer", "scheduler", "step", "total_steps", "seed", "signature", "data_digest",
              "torch_rng", "commits"):
        assert k in saved, k
    assert len(saved["commits"]) == 1 and len(saved["commits"][0]) in (40, 7)  # a sha1 or "unknown"


def test_a_resume_checks_data_config_and_seed(tmp_path: Path) -> None:
    from logogeo.config import ConfigError

    sig = {"lr": 1e-2, "data": {"scenes": 2}}
    _toy_fit(tmp_path / "r", 3, signature=sig, data_digest="d1", stop_at=2)
    with pytest.raises(ConfigError, match="other data .*d1"):
        _toy_fit(tmp_path / "r", 3, signature=sig, data_digest="d2")
    with pytest.raises(ConfigError, match=r"another config \(data.scenes: 2 -> 3\)"):
        _toy_fit(tmp_path / "r", 3, signature={"lr": 1e-2, "data": {"scenes": 3}}, data_digest="d1")
    st, _ = _toy_fit(tmp_path / "r", 3, signature=sig, data_digest="d1")  # the matching run goes on
    assert st.step == 3
    with pytest.raises(ConfigError, match="--steps N"):
        _toy_fit(tmp_path / "none", 0, minutes=0.0)


def test_git_commit(tmp_path: Path) -> None:
    c = training.git_commit()
    assert c == "unknown" or (len(c) == 40 and int(c, 16) >= 0)
    assert training.git_commit(tmp_path) == "unknown"  # outside a git checkout


# ------------------------------------------------------------------------------ options from dataclasses
@dataclass(frozen=True)
class _Inner:
    scenes: int = field(default=3, metadata={"help": "scenes"})
    hidden: int = 7


@dataclass(frozen=True)
class _Outer:
    lr: float = field(default=0.5, metadata={"help": "rate"})
    points: bool = field(default=True, metadata={"help": "points"})
    model: dict = field(default_factory=dict, metadata={"help": "json"})
    out: Path | None = field(default=None, metadata={"help": "out", "flag": "folder"})
    inner: _Inner = field(default_factory=_Inner)


def test_options_are_the_fields_with_help() -> None:
    names = [o.name for o in option_fields(_Outer)]
    assert names == ["lr", "points", "model", "folder", "scenes"]
    (cfg,) = parse_args("p", "d", (_Outer,), ["--lr", "2", "--no-points", "--scenes", "5", "--model", '{"dim": 8}',
                                             "--folder", "x"])
    assert cfg == _Outer(lr=2.0, points=False, model={"dim": 8}, out=Path("x"), inner=_Inner(scenes=5))
    assert "--no-points" in argument_parser("p", "d", _Outer).format_help()
    with pytest.raises(ValueError, match="unknown option"):
        build([_Outer], {"hidden": 1})


def test_train_commands_list_their_options_with_defaults() -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    r = CliRunner().invoke(app, ["train", "localizer", "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0
    for opt in ("--steps", "17000", "--minutes", "--stop-at", "--device", "--no-odometry", "--scenes", "108",
                "--sensor", "kinect-v1", "--sensor-spread", "--data", "--model", "--ship"):
        assert opt in r.output, opt
    r = CliRunner().invoke(app, ["train", "planner", "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0
    for opt in ("--variant", "--steps", "8000", "--minutes", "--stop-at", "--device", "--stage1-steps",
                "--stage1-minutes", "--sensor-spread", "--no-goal", "--backbone"):
        assert opt in r.output, opt
    r = CliRunner().invoke(app, ["train", "reconstruction", "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0 and "implicit_points.png" in r.output and "--checkpoint" in r.output


def test_train_planner_rejects_stage1_options_for_diffusion(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    r = CliRunner().invoke(app, ["train", "planner", "--no-odometry", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "apply to" in r.output
    r = CliRunner().invoke(app, ["train", "planner", "--variant", "nope", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "variant must be one of" in r.output


def test_reconstruction_command_checks_its_cache(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    r = CliRunner().invoke(app, ["train", "reconstruction", "--data", str(tmp_path), "--out", str(tmp_path / "f.png")])
    assert r.exit_code != 0 and "not a window cache" in r.output


def test_mounts_command_takes_one_pose_head(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from eval.cli import app

    r = CliRunner().invoke(app, ["train", "mounts", "--out", str(tmp_path), "--checkpoint", "a.safetensors",
                                 "--solver-weights", "b.safetensors"], env={"COLUMNS": "200"})
    assert r.exit_code != 0 and "give one" in r.output
    assert not (tmp_path / "rows.json").exists()
