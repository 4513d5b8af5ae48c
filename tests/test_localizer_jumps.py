"""A localizer must flag a frame it cannot register (issue 11, item 8), and a broken model must not
make every frame LOST in silence.

The jump is the issue's own case: 7-Scenes frame 400 fed right after frames 0-14 (the camera is
1.2 m away, looking at another part of the room). Before the fitness / overlap / consistency
checks, open3d-rgbd (fitness 0.057 passed ``min_fitness=0.05``), kiss-icp, pose-graph and the
implicit localizer all reported it TRACKING with a few centimetres of motion. A normal pair (the
one with the lowest open3d fitness on frames 0-499) must stay TRACKING.

These tests read ``../shared/data/7scenes_500`` (full 640x480 frames: the very pair) and skip
with a message where it is absent.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import localizers
from localizers import Status
from localizers.base import RegistrationFailed
from logogeo.camera import PinholeCamera
from logogeo.io import RGBDFrame

from _shared import require

NAMES = ["open3d-rgbd", "kiss-icp", "pose-graph", "implicit:regression", "implicit:solver"]
SOLVER_WARMUP = 2  # the solver head's mount needs 3 agreeing floor fits: its first 2 frames are LOST ("no mount yet")
AVAILABLE = set(localizers.available())


def _skip_missing(name: str) -> None:
    if name.split(":")[0] not in AVAILABLE:
        pytest.skip(f"{name}: its optional dependencies are not installed")


@pytest.fixture(scope="module")
def seven() -> Any:
    from logogeo.io import read_sequence

    return read_sequence(require("7scenes_500"))


@pytest.fixture(scope="module")
def frames(seven: Any) -> dict[int, Any]:
    return {i: seven[i] for i in [*range(15), 380, 381, 382, 383, 400]}


def _run(name: str, camera: PinholeCamera, seq: list[Any], **cfg: Any) -> list[Any]:
    """``name`` is a registry name, or ``implicit:HEAD`` for the implicit localizer with ``pose_head=HEAD``."""
    base, _, head = name.partition(":")
    loc = localizers.create(base, **cfg, **({"pose_head": head} if head else {}))
    loc.reset(camera, None)
    return [loc.update(f) for f in seq]


@pytest.mark.data
@pytest.mark.parametrize("name", NAMES)
def test_jump_from_frame_14_to_400_is_lost(name: str, seven: Any, frames: dict[int, Any]) -> None:
    _skip_missing(name)
    ests = _run(name, seven.camera, [frames[i] for i in range(15)] + [frames[400]])
    warm = SOLVER_WARMUP if name == "implicit:solver" else 0
    assert all("no mount yet" in e.info.get("reason", "") for e in ests[:warm])
    assert all(e.ok for e in ests[warm:15]), [(e.index, e.status, e.info.get("reason")) for e in ests[:15]]
    jump = ests[15]
    assert jump.status is Status.LOST and not jump.ok, (jump.status, {k: v for k, v in jump.info.items()
                                                                      if np.isscalar(v)})
    assert "reason" in jump.info
    # LOST: the pose is the constant-velocity prediction, a few millimetres from frame 14's
    step = np.linalg.norm(jump.T_world_cam.translation - ests[14].T_world_cam.translation)
    assert step < 0.05, step


@pytest.mark.data
@pytest.mark.parametrize("name", NAMES)
def test_normal_consecutive_pair_is_not_flagged(name: str, seven: Any, frames: dict[int, Any]) -> None:
    _skip_missing(name)
    if name == "implicit:solver":  # its mount is confirmed at 382 (fits from 380 on): 382 -> 383 is the pair
        ests = _run(name, seven.camera, [frames[380], frames[381], frames[382], frames[383]])
        assert ests[-2].ok and ests[-1].status is Status.TRACKING, ests[-1].info.get("reason")
        return
    ests = _run(name, seven.camera, [frames[382], frames[383]])
    assert [e.status for e in ests] == [Status.TRACKING, Status.TRACKING], ests[1].info.get("reason")


@pytest.mark.data
def test_open3d_rejected_frame_does_not_become_the_reference(seven: Any, frames: dict[int, Any]) -> None:
    """A frame that ``_track`` registered but the skeleton rejected (the jump check) must not be the
    next frame's reference: the reference is replaced in ``_accept`` only."""
    _skip_missing("open3d-rgbd")
    loc = localizers.create("open3d-rgbd", keyframe_translation=0.0, keyframe_rotation=0.0)  # frame to frame
    loc.reset(seven.camera, None)
    assert loc.update(frames[0]).ok
    ref, T_ref = loc._ref, loc._T_odom_ref.copy()

    def reject(predicted: np.ndarray, T: np.ndarray) -> None:
        raise RegistrationFailed("rejected by the test")

    loc._check_step = reject  # the skeleton rejects frame 1 after _track registered it
    assert loc.update(frames[1]).status is Status.LOST
    assert loc._ref is ref
    np.testing.assert_array_equal(loc._T_odom_ref, T_ref)
    del loc._check_step
    est = loc.update(frames[2])
    assert est.status is Status.RECOVERED and loc._ref is not ref


# ------------------------------------------------------------------------------ implicit model outputs
SMALL = PinholeCamera.from_fov(160, 120, math.radians(58.0))


def _synthetic_frame(index: int) -> RGBDFrame:
    rng = np.random.default_rng(index)
    rgb = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    depth = np.full((120, 160), 2.0, np.float32) + rng.uniform(0, 0.1, (120, 160)).astype(np.float32)
    return RGBDFrame(timestamp=index / 10, rgb=rgb, depth=depth, camera=SMALL, index=index)


def test_implicit_model_with_non_finite_outputs_raises_on_the_first_frame() -> None:
    _skip_missing("implicit")
    from localizers.implicit.localizer import DEFAULT_CHECKPOINT, ModelOutputError

    loc = localizers.create("implicit", pose_head="regression")
    forward = loc.model.forward

    def nan_forward(*args: Any, **kw: Any) -> dict[str, Any]:
        out = forward(*args, **kw)
        return {k: v * math.nan if v.is_floating_point() else v for k, v in out.items()}

    loc.model.forward = nan_forward  # as a model with NaN weights computes
    loc.reset(SMALL, None)
    with pytest.raises(ModelOutputError, match=DEFAULT_CHECKPOINT.name):
        loc.update(_synthetic_frame(0))


def test_implicit_bad_first_frame_is_still_lost_not_an_error() -> None:
    """Only the model's outputs raise: a frame without depth stays a LOST frame."""
    _skip_missing("implicit")
    loc = localizers.create("implicit", pose_head="regression")
    loc.reset(SMALL, None)
    bad = _synthetic_frame(0)
    bad = RGBDFrame(timestamp=0.0, rgb=bad.rgb, depth=np.zeros_like(bad.depth), camera=SMALL, index=0)
    assert loc.update(bad).status is Status.LOST
    assert loc.update(_synthetic_frame(1)).ok
