"""logogeo.registry.Registry on a tiny registered class: create, config_class, the error messages for
an unknown name, a missing module and a missing dependency; and the module functions of
``localizers`` / ``planners`` that are bound methods of their registries."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

import localizers
import planners
from logogeo.config import ConfigError, make_config
from logogeo.registry import Registry

HERE = __name__  # this test module, importable by name (pytest puts tests/ on sys.path)


@dataclass
class DummyConfig:
    gain: float = 1.0
    label: str = "a"

    def validate(self) -> None:
        if self.gain < 0:
            raise ConfigError(f"gain must be >= 0, got {self.gain}")


class Dummy:
    Config = DummyConfig

    def __init__(self, config: DummyConfig | dict[str, Any] | None = None, **overrides: Any) -> None:
        self.config = make_config(DummyConfig, config, overrides, owner="dummy")


class EndToEnd(Dummy):
    uses_localizer = False  # a planner that ignores the localizer's estimate


class NoConfig:
    def __init__(self, config: Any = None, **overrides: Any) -> None:
        pass


@pytest.fixture
def reg() -> Registry:
    return Registry("widget", {"dummy": (f"{HERE}:Dummy", ())})


def test_create_builds_the_config(reg: Registry) -> None:
    d = reg.create("dummy")
    assert isinstance(d, Dummy) and d.config == DummyConfig()
    assert reg.create("dummy", gain=2).config.gain == 2.0  # ints are accepted for floats
    assert reg.create("dummy", {"label": "b"}, gain=3.0).config == DummyConfig(3.0, "b")
    assert reg.create("dummy", DummyConfig(gain=4.0), label="c").config == DummyConfig(4.0, "c")


def test_create_config_errors(reg: Registry) -> None:
    unknown = r"unknown config key\(s\) 'gian' for 'dummy' \(DummyConfig\); valid keys: gain, label"
    with pytest.raises(ConfigError, match=unknown):
        reg.create("dummy", gian=1.0)
    with pytest.raises(ConfigError, match="DummyConfig.gain must be a number"):
        reg.create("dummy", gain="high")
    with pytest.raises(ConfigError, match="gain must be >= 0"):
        reg.create("dummy", gain=-1.0)


def test_config_class(reg: Registry) -> None:
    assert reg.config_class("dummy") is DummyConfig
    reg.register("bare", f"{HERE}:NoConfig")
    with pytest.raises(TypeError, match="widget 'bare' .*has no Config"):
        reg.config_class("bare")


def test_unknown_name_lists_the_registered_ones(reg: Registry) -> None:
    reg.register("other", f"{HERE}:Dummy")
    for call in (reg.create, reg.config_class, reg.resolve):
        with pytest.raises(KeyError, match=r"unknown widget 'nope'; registered: dummy, other"):
            call("nope")


def test_missing_module_and_missing_dependency(reg: Registry) -> None:
    reg.register("ghost", "no_such_module_for_logogeo:Ghost")
    with pytest.raises(ImportError, match=r"widget 'ghost' is registered as .* does not exist .*available: dummy"):
        reg.create("ghost")
    reg.register("needy", f"{HERE}:Dummy", requires=("numpy", "no_such_dep_xyz"))
    needs = r"widget 'needy' needs no_such_dep_xyz: pip install 'logogeo\[no-such-dep-xyz\]'"
    with pytest.raises(ImportError, match=needs):
        reg.create("needy")
    assert reg.registered() == ["dummy", "ghost", "needy"]
    assert reg.available() == ["dummy"]


def test_register_unregister_and_bad_target(reg: Registry) -> None:
    reg.register("copy", f"{HERE}:Dummy")
    assert isinstance(reg.create("copy"), Dummy)
    reg.unregister("copy")
    reg.unregister("copy")  # no error when absent
    assert reg.registered() == ["dummy"]
    with pytest.raises(ValueError, match="module:Class"):
        reg.register("bad", "no_colon")


def test_weights_digest_of_a_class_without_weights(reg: Registry) -> None:
    assert reg.weights_digest("dummy") is None


@pytest.mark.parametrize("pkg", [localizers, planners])
def test_module_functions_are_the_registry_methods(pkg: Any) -> None:
    from importlib import import_module

    base = import_module(f"{pkg.__name__}.base")
    R = base.REGISTRY
    for fn in ("register", "create", "config_class", "weights_digest", "registered", "available"):
        assert getattr(pkg, fn) == getattr(R, fn), fn
    pkg.register("dummy-widget", f"{HERE}:Dummy")
    try:
        assert "dummy-widget" in pkg.available() and "dummy-widget" in pkg.registered()
        assert pkg.create("dummy-widget", gain=5.0).config.gain == 5.0
        assert pkg.config_class("dummy-widget") is DummyConfig
    finally:
        R.unregister("dummy-widget")
    assert "dummy-widget" not in pkg.registered()


def test_planners_uses_localizer() -> None:
    planners.register("e2e-dummy", f"{HERE}:EndToEnd")
    planners.register("plain-dummy", f"{HERE}:Dummy")
    try:
        assert planners.uses_localizer("e2e-dummy") is False
        assert planners.uses_localizer("plain-dummy") is True  # no attribute: it reads the estimate
        assert planners.uses_localizer("astar") is True
    finally:
        planners.REGISTRY.unregister("e2e-dummy")
        planners.REGISTRY.unregister("plain-dummy")
    with pytest.raises(KeyError, match="unknown planner"):
        planners.uses_localizer("nope")


def test_real_localizer_made_by_name_runs() -> None:
    """A registry-made localizer is a working one: the oracle follows ground truth."""
    from logogeo.camera import PinholeCamera
    from logogeo.io import RGBDFrame
    from logogeo.lie import SE3

    cam = PinholeCamera.from_fov(32, 24, 1.0)
    depth = np.full((24, 32), 2.0, np.float32)
    rgb = np.zeros((24, 32, 3), np.uint8)
    poses = [SE3.from_translation(np.array([0.1 * i, 0.0, 0.0])) for i in range(3)]
    loc = localizers.create("oracle", estimate_mount=False)
    loc.reset(cam, None)
    ests = [loc.update(RGBDFrame(0.1 * i, rgb, depth, cam, p, i)) for i, p in enumerate(poses)]
    np.testing.assert_allclose(ests[-1].T_world_cam.translation, [0.2, 0.0, 0.0], atol=1e-12)
