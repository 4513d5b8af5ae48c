"""Options rendered from config dataclasses (``eval/dataclass_cli.py``): ``logogeo drift``, ``generate`` and
``ablate`` list one option per field, with its default and help; a field added to a config is an option; a
value out of a field's range is the config's ``validate()`` error (exit code 2); the values typed reach the
command as the config objects (the command-line defaults are the fields' defaults)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
from _cli import run_cli, usage_error
from test_eval import _straight_sequence
from typer.testing import CliRunner

from eval.dataclass_cli import dataclass_command
from eval.drift_config import DriftConfig
from eval.generate import GenerateOptions
from logogeo.config import ConfigError
from logogeo.dataclass_fields import build, check_options, option, option_fields, parse_args
from logogeo.sim.generate_config import GenerateConfig


def _ablate_classes() -> tuple[type, ...]:
    from eval.ablate import Evaluation, Recipe

    return Evaluation, Recipe


COMMANDS = {("drift",): lambda: (DriftConfig,), ("generate",): lambda: (GenerateConfig, GenerateOptions),
            ("ablate", "auxiliary"): _ablate_classes, ("ablate", "backbone"): _ablate_classes}


def _help(*command: str) -> str:
    from eval.cli import app

    res = CliRunner().invoke(app, [*command, "--help"], env={"COLUMNS": "250"})
    assert res.exit_code == 0, res.output
    return " ".join(res.output.replace("│", " ").split())


@pytest.mark.parametrize("command", list(COMMANDS), ids=" ".join)
def test_help_lists_every_field_with_its_default_and_help(command: tuple[str, ...]) -> None:
    text = _help(*command)
    for o in option_fields(*COMMANDS[command]()):
        if o.meta.get("hidden"):
            assert o.flag not in text
            continue
        assert o.flag in text and " ".join(o.help.split()[:4]) in text, o.flag
        if o.meta.get("short"):
            assert o.meta["short"] in text
        shown = o.meta.get("show_default", True)
        if o.default not in (None, (), {}) and shown is True and not o.meta.get("switch") and o.name != "out":
            default = ",".join(o.default) if isinstance(o.default, tuple) else o.default
            default = ("" if o.default else "no-") + o.name.replace("_", "-") if o.type is bool else default
            if o.meta.get("off") and not o.default:
                default = o.meta["off"]
            assert f"[default: {default}]" in text, (o.flag, default)
        elif isinstance(shown, str):
            assert f"[default: ({shown})]" in text


def test_a_field_added_to_the_config_is_an_option_checked_by_validate(tmp_path: Path) -> None:
    @dataclass(frozen=True)
    class Wider(DriftConfig):
        knob: int = option(7, "A knob added to the drift config.", min=1)

    seen: list[Wider] = []
    app = typer.Typer()
    app.command()(dataclass_command(lambda cfg: seen.append(cfg), Wider))
    runner = CliRunner()
    res = runner.invoke(app, ["--help"], env={"COLUMNS": "250"})
    assert "--knob" in res.output and "A knob added to the drift config." in res.output and "[default: 7]" in res.output
    seq = _straight_sequence(tmp_path / "s", n=4)
    assert runner.invoke(app, ["-d", str(seq), "--knob", "3"]).exit_code == 0 and seen[-1].knob == 3
    bad = runner.invoke(app, ["-d", str(seq), "--knob", "0"])
    assert bad.exit_code == 2 and "--knob must be >= 1, got 0" in bad.output


@pytest.mark.parametrize(("args", "message"), [
    (("drift", "--workers", "0"), "--workers must be >= 1, got 0"),
    (("drift", "--max-frames", "0"), "--max-frames must be >= 1, got 0"),
    (("drift", "--start-frame", "-2"), "--start-frame must be >= 0, got -2"),
    (("drift", "--bad-frames", "skip"), "--bad-frames must be one of raise, lost, got 'skip'"),
    (("drift", "--mount", "free"), "--mount must be one of given, estimated, got 'free'"),
    (("drift", "--sensor", "lidar"), "--sensor must be one of"),
    (("drift", "-l", ",", "-d", "."), "--localizers is empty"),
    (("generate", "--width", "4"), "--width must be >= 8, got 4"),
    (("generate", "--family", "garden"), "--family must be one of home, commercial, got 'garden'"),
    (("generate", "--fovy", "180"), "--fovy (fovy_deg) must be in (0, 180) degrees, got 180.0"),
    (("ablate", "auxiliary", "--planner-steps", "0"), "--planner-steps must be >= 1, got 0"),
    (("ablate", "backbone", "--workers", "0"), "--workers must be >= 1, got 0"),
    (("ablate", "backbone", "--device", "tpu"), "--device must be one of auto, cpu, cuda, got 'tpu'"),
    (("ablate", "backbone", "--families", ""), "--families is empty"),
], ids=lambda a: " ".join(a) if isinstance(a, tuple) else None)
def test_a_bad_value_is_the_validate_error(capsys: pytest.CaptureFixture[str], tmp_path: Path, args: tuple[str, ...],
                                           message: str) -> None:
    usage_error(capsys, *args, "--out", tmp_path / "o", match=message)
    assert not (tmp_path / "o").exists()


def test_drift_options_reach_the_study_as_one_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import eval.drift

    seen: list[DriftConfig] = []
    monkeypatch.setattr(eval.drift, "study", lambda cfg: seen.append(cfg) or [])
    a, b = _straight_sequence(tmp_path / "a", n=4), _straight_sequence(tmp_path / "b", n=4)
    code, _, err = run_cli(capsys, "drift", "-d", a, "-d", b, "-l", "oracle, dead-reckoning", "-o", tmp_path / "o",
                           "--no-plots", "--retry-failed", "--max-frames", "3", "--workers", "2", "--mount",
                           "estimated", "--config", '{"oracle": {"estimate_mount": true}}')
    assert code == 0, err
    assert seen[-1] == DriftConfig(dataset=(a, b), localizers=("oracle", "dead-reckoning"), out=tmp_path / "o",
                                   plots=False, retry_failed=True, max_frames=3, workers=2, mount="estimated",
                                   configs={"oracle": {"estimate_mount": True}})
    assert run_cli(capsys, "drift")[0] == 0 and seen[-1] == DriftConfig()  # the options' defaults are the fields'


def test_ablate_options_reach_the_run_as_the_configs(monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    import eval.ablate
    from eval.ablate import Evaluation, Recipe

    seen: list[tuple] = []
    monkeypatch.setattr(eval.ablate, "ablate", lambda *a, **k: seen.append(a) or {"table": "", "files": {}})
    assert run_cli(capsys, "ablate", "backbone")[0] == 0
    assert seen[-1] == ("backbone", Evaluation(out=Path("out/ablate/backbone")), Recipe())
    code, _, err = run_cli(capsys, "ablate", "auxiliary", "-n", "2", "--seeds", "1", "--families", "home",
                           "--backbone-model", '{"dim": 32}', "--planner-scenes", "3", "--device", "cpu",
                           "--max-seconds", "30", "--workers", "1", "--quiet", "-o", "x")
    assert code == 0, err
    assert seen[-1] == ("auxiliary", Evaluation(out=Path("x"), seeds=1, episodes=2, families=("home",),
                                                max_seconds=30.0, workers=1, quiet=True),
                        Recipe(planner_scenes=3, backbone_model={"dim": 32}, device="cpu"))


def test_generate_options_reach_the_library_as_its_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    import logogeo.sim
    from logogeo.sim.config import Limits
    from logogeo.sim.sensor import get_profile

    seen: list[tuple] = []
    monkeypatch.setattr(logogeo.sim, "generate", lambda out, cfg, **k: seen.append((out, cfg, k)) or [])
    code, _, err = run_cli(capsys, "generate", "-o", tmp_path / "g", "--family", "commercial", "--layout", "office",
                           "--low-texture", "--no-previews", "--rate", "5", "--fovy", "70", "--sensor", "clean",
                           "--overwrite")
    assert code == 0, err
    out, cfg, kw = seen[-1]
    assert out == tmp_path / "g" and kw == {"overwrite": True, "progress": True}
    assert cfg == GenerateConfig(family="commercial", layout="office", low_texture=True, previews=False,
                                 limits=Limits(rate=5.0), fovy_deg=70.0, sensor=get_profile("clean"))


# ------------------------------------------------------------------------------ the machinery
@dataclass(frozen=True)
class _Options:
    names: tuple[str, ...] = option(("a", "b"), "Names.")
    paths: tuple[Path, ...] = option((), "Paths.", short="-p")
    plots: bool = option(True, "No plots.", flag="no_plots", switch=True)
    dark: bool = option(False, "Dark.", off="light")
    size: int = option(2, "Size.", min=1)
    mode: str = option("x", "Mode.", choices=("x", "y"))
    text: dict = option(help="Parsed.", default_factory=dict, parse=lambda t: {"len": len(t)})
    hidden_int: int = 3

    def __post_init__(self) -> None:
        check_options(self)


def test_switches_lists_choices_and_parsers_in_both_front_ends() -> None:
    want = _Options(names=("c", "d"), paths=(Path("p1"), Path("p2")), plots=False, dark=True, size=3, mode="y",
                    text={"len": 3})
    argv = ["--names", "c, d,", "-p", "p1", "--paths", "p2", "--no-plots", "--dark", "--size", "3", "--mode", "y",
            "--text", "abc"]
    assert parse_args("p", "d", (_Options,), argv) == [want]
    assert parse_args("p", "d", (_Options,), ["--light"]) == [_Options()]
    seen: list[_Options] = []
    app = typer.Typer()
    app.command()(dataclass_command(lambda o: seen.append(o), _Options))
    assert CliRunner().invoke(app, argv).exit_code == 0 and seen[-1] == want
    assert CliRunner().invoke(app, []).exit_code == 0 and seen[-1] == _Options()
    with pytest.raises(ConfigError, match="--size must be >= 1, got 0"):
        build([_Options], {"size": 0})
    with pytest.raises(ConfigError, match="--mode must be one of x, y, got 'z'"):
        dataclasses.replace(_Options(), mode="z")
    with pytest.raises(TypeError, match="does not have"):
        dataclass_command(lambda o: None, _Options, defaults={"nothing": 1})


def test_localizer_configs_are_parsed_once_into_their_objects() -> None:
    import localizers
    from eval.options import check_configs, load_name_configs

    given = load_name_configs('{"open3d-rgbd": {"keyframe_translation": 0}}')
    named = check_configs(localizers, given, ["oracle", "open3d-rgbd"])
    assert list(named) == ["open3d-rgbd"] and named["open3d-rgbd"].given == {"keyframe_translation": 0}
    assert isinstance(named["open3d-rgbd"].config, localizers.config_class("open3d-rgbd"))
    assert named["open3d-rgbd"].config.keyframe_translation == 0.0
    with pytest.raises(ConfigError, match="no_such_key"):
        check_configs(localizers, {"oracle": {"no_such_key": 1}}, ["oracle"])
