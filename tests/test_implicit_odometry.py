"""The implicit model's odometry chain (one copy for the implicit localizer and ``logoplanner``) and the
implicit localizer's handling of the inherited ``planar`` options."""

from __future__ import annotations

import math

import numpy as np
import pytest

from logogeo.config import ConfigError
from logogeo.lie import SE2


# ------------------------------------------------------------------------------ config
@pytest.mark.parametrize("key", ["planar", "planar_with_estimated_mount"])
def test_implicit_rejects_non_planar_options_it_cannot_honour(key: str) -> None:
    from localizers.base import make_config
    from localizers.implicit.localizer import ImplicitConfig

    with pytest.raises(ConfigError, match=f"{key}=False cannot be honoured.*always planar"):
        make_config(ImplicitConfig, {key: False}, {}, owner="implicit")


def test_implicit_defaults_say_what_it_does() -> None:
    from localizers.implicit.localizer import ImplicitConfig

    c = ImplicitConfig()
    c.validate()
    assert c.planar and c.planar_with_estimated_mount  # planar with its estimated mount, by construction
    with pytest.raises(ConfigError, match="estimate_mount=False cannot be honoured"):
        ImplicitConfig(estimate_mount=False).validate()  # inherited; its mount always comes from the model
    assert "estimate_mount" not in ImplicitConfig.__annotations__  # no second, unread copy of the option


# ------------------------------------------------------------------------------ the chain
def test_planar_odometry_chains_inverse_previous_poses_and_coasts() -> None:
    from localizers.implicit.odometry import PlanarOdometry

    rng = np.random.default_rng(0)
    odo = PlanarOdometry(0.2, 0.3)
    ref = SE2.identity()
    for _ in range(20):
        inc = rng.uniform([-0.1, -0.05, -0.2], [0.1, 0.05, 0.2])
        previous = SE2.from_xytheta(inc).inverse().xytheta  # T_k_{k-1}, what the model predicts
        got = odo.increment(previous)
        np.testing.assert_allclose(got, inc, atol=1e-12)
        assert odo.plausible(got)
        odo.advance(got)
        ref = ref @ SE2.from_xytheta(inc)
    np.testing.assert_allclose(odo.pose, ref.xytheta, atol=1e-12)
    goal = np.array([3.0, -1.0])
    np.testing.assert_allclose(odo.goal_in(goal), ref.inverse().act(goal), atol=1e-12)
    assert not odo.plausible(np.array([0.3, 0.0, 0.0])) and not odo.plausible(np.array([0.0, 0.0, 0.4]))
    assert not odo.plausible(np.array([math.nan, 0.0, 0.0]))
    before = odo.pose.copy()
    odo.coast()  # constant velocity: the last increment once more
    np.testing.assert_allclose(odo.pose, (SE2.from_xytheta(before) @ SE2.from_xytheta(odo.velocity)).xytheta)


def test_previous_chassis_from_the_camera_head_matches_the_chassis_head() -> None:
    torch = pytest.importorskip("torch")
    from localizers.implicit.odometry import FrameWindow, previous_chassis
    from logogeo.lie import SE3
    from logogeo.mount import CameraMount

    mount = CameraMount(height=0.5, pitch=0.2)
    chassis = SE2.from_xytheta(np.array([[-0.1, 0.02, -0.05], [0.0, 0.0, 0.0]]))  # frames k-1, k in frame k
    T_L_cam = mount.camera_from_base(SE3.from_planar(chassis)).as_matrix()
    out = {"chassis": torch.tensor(chassis.xytheta[None]), "T_L_cam": torch.tensor(np.asarray(T_L_cam)[None])}
    a = previous_chassis(out, True)[0].numpy()
    b = previous_chassis(out, False)[0].numpy()
    np.testing.assert_allclose(b, a, atol=1e-12)
    w = FrameWindow(3)
    r, d = w.push(np.full((2, 2, 3), 255, np.uint8), np.ones((2, 2), np.float32))
    assert r.shape == (1, 3, 2, 2, 3) and d.shape == (1, 3, 2, 2) and float(r.max()) == 1.0


def test_localizer_and_logoplanner_share_the_chain() -> None:
    import inspect

    import localizers.implicit.localizer as loc
    import localizers.implicit.odometry as odo

    src = inspect.getsource(loc)
    assert "PlanarOdometry" in src and "previous_chassis" in src and "FrameWindow" in src
    pytest.importorskip("torch")
    import planners.logoplanner as lp

    src = inspect.getsource(lp)
    assert "PlanarOdometry" in src and "previous_chassis" in src and "FrameWindow" in src
    assert odo.__all__ == ["FrameWindow", "PlanarOdometry", "previous_chassis"]
