"""Issue 11, the core's part: bad input never gives a silent wrong result (one test per case).

Each test reproduces a defect that was there before the fix: non-finite matrices, NaN points and
non-positive mount heights accepted; truncated images decoded grey; file intrinsics for another
image size kept; a latin-1 byte raising a bare UnicodeDecodeError; outputs written 0600 / 0700;
damaged or NaN checkpoints loaded without complaint.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import stat
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from logogeo.camera import PinholeCamera
from logogeo.lie import SE2, SE3, SO3
from logogeo.mount import CameraMount

ROOT = Path(__file__).resolve().parents[1]


# ====================================================================================== item 7: geometry
@pytest.mark.parametrize("value", [math.inf, -math.inf])
def test_se3_from_matrix_rejects_inf_translation(value: float) -> None:
    M = np.eye(4)
    M[1, 3] = value
    with pytest.raises(ValueError, match=r"SE3\.from_matrix: input contains inf"):
        SE3.from_matrix(M)


def test_se2_and_so3_from_matrix_reject_inf() -> None:
    M = np.eye(3)
    M[0, 2] = math.inf
    with pytest.raises(ValueError, match=r"SE2\.from_matrix: input contains inf"):
        SE2.from_matrix(M)
    R = np.eye(3)
    R[0, 0] = math.inf
    with pytest.raises(ValueError, match=r"SO3\.from_matrix: input contains inf"):
        SO3.from_matrix(R, project=True)


def test_se3_translation_and_quaternion_reject_inf() -> None:
    with pytest.raises(ValueError, match="SE3 translation: input contains inf"):
        SE3.from_quat_xyzw([0.0, 0.0, 0.0, 1.0], [0.0, math.inf, 0.0])
    with pytest.raises(ValueError, match="from_quat_xyzw: input contains inf"):
        SO3.from_quat_xyzw([0.0, 0.0, math.inf, 1.0])
    with pytest.raises(ValueError, match=r"SE2\.from_xytheta\(theta\): input contains inf"):
        SE2.from_xytheta(0.0, 0.0, math.inf)


def test_se3_from_matrix_inf_in_a_batch_of_torch_tensors() -> None:
    torch = pytest.importorskip("torch")
    M = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    M[2, 0, 3] = float("inf")
    with pytest.raises(ValueError, match="contains inf"):
        SE3.from_matrix(M)
    assert SE3.from_matrix(M[:2]).shape == (2,)


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 2.0), (0.0, math.nan, 2.0), (0.0, 0.0, math.nan),
                                 (math.inf, 0.0, 2.0), (0.0, 0.0, math.inf)])
def test_project_of_a_non_finite_point_is_invalid(bad: tuple[float, float, float]) -> None:
    cam = PinholeCamera(100.0, 100.0, 31.5, 23.5, 64, 48)
    pts = np.array([[0.1, -0.1, 2.0], bad])
    for within in (False, True):
        uv, valid = cam.project(pts, within_image=within)
        assert valid.tolist() == [True, False]
        assert np.isfinite(uv[0]).all() and np.isnan(uv[1]).all()
    uv32, valid32 = cam.project(pts.astype(np.float32))
    assert valid32.tolist() == [True, False] and uv32.dtype == np.float32


@pytest.mark.parametrize("height", [0.0, -0.3, -0.0])
def test_mount_rejects_a_non_positive_height(height: float) -> None:
    with pytest.raises(ValueError, match=r"height must be > 0 .*got -?0\.0|height must be > 0 .*got -0\.3"):
        CameraMount(height=height, pitch=0.1)


def test_mount_rejects_non_finite_height_and_pitch() -> None:
    with pytest.raises(ValueError, match="height must be finite"):
        CameraMount(height=math.inf, pitch=0.1)
    with pytest.raises(ValueError, match="pitch must be finite"):
        CameraMount(height=0.5, pitch=math.nan)


def test_decompose_of_cameras_below_the_ground_names_the_height() -> None:
    from logogeo.mount import decompose

    T = CameraMount(0.5, 0.2).camera_from_base(SE2.from_xytheta(1.0, 2.0, 0.3))
    M = np.asarray(T.as_matrix()).copy()
    M[2, 3] = -0.4
    with pytest.raises(ValueError, match=r"median camera height is -0\.4 m"):
        decompose(SE3.from_matrix(M))


# ====================================================================================== item 2: truncated images
def _texture(w: int, h: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 4 + 1, w // 4 + 1, 3), dtype=np.uint8)
    return np.ascontiguousarray(np.repeat(np.repeat(small, 4, 0), 4, 1)[:h, :w])


def _seven_scenes(folder: Path, n: int = 3, size: tuple[int, int] = (64, 48), intrinsics: str | None = None) -> Path:
    """A 7-Scenes folder: JPEG colour, a textured wall at 1.5-2 m as depth (mm), poses."""
    from PIL import Image

    from logogeo.io._images import write_depth_png

    w, h = size
    folder.mkdir(parents=True)
    for i in range(n):
        Image.fromarray(_texture(w, h, i)).save(folder / f"frame-{i:06d}.color.jpg", quality=90)
        depth = (1500 + 500 * np.linspace(0, 1, w)[None, :] + np.zeros((h, 1))).astype(np.uint16)
        write_depth_png(folder / f"frame-{i:06d}.depth.png", depth)
        pose = np.eye(4)
        pose[0, 3] = 0.01 * i
        np.savetxt(folder / f"frame-{i:06d}.pose.txt", pose)
    if intrinsics is not None:
        (folder / "camera-intrinsics.txt").write_text(intrinsics)
    return folder


def _truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


@pytest.fixture(params=["cv2", "pil"])
def image_backend(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    if request.param == "cv2":
        pytest.importorskip("cv2")
    monkeypatch.setenv("LOGOGEO_IMAGE_BACKEND", request.param)
    yield request.param


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.99])
def test_truncated_jpeg_raises_naming_the_file(tmp_path: Path, image_backend: str, keep: float) -> None:
    from PIL import Image

    from logogeo.io import ImageReadError
    from logogeo.io._images import read_rgb

    path = tmp_path / "frame.jpg"
    Image.fromarray(_texture(64, 48)).save(path, quality=90)
    assert read_rgb(path).shape == (48, 64, 3)
    _truncate(path, keep)
    with pytest.raises(ImageReadError, match=re.escape(str(path))) as info:
        read_rgb(path)
    assert "truncated" in str(info.value) and isinstance(info.value, ValueError)


def test_truncated_png_raises_naming_the_file(tmp_path: Path, image_backend: str) -> None:
    from logogeo.io import ImageReadError
    from logogeo.io._images import read_depth_raw, read_rgb, write_depth_png, write_rgb_png

    depth = tmp_path / "d.png"
    write_depth_png(depth, np.arange(64 * 48, dtype=np.uint16).reshape(48, 64))
    rgb = tmp_path / "c.png"
    write_rgb_png(rgb, _texture(64, 48))
    for path, read in ((depth, read_depth_raw), (rgb, read_rgb)):
        _truncate(path, 0.7)
        with pytest.raises(ImageReadError, match=re.escape(str(path)) + ".*cut short"):
            read(path)


def test_random_bytes_after_a_jpeg_header_raise_naming_the_file(tmp_path: Path, image_backend: str) -> None:
    from logogeo.io import ImageReadError
    from logogeo.io._images import read_rgb

    path = tmp_path / "noise.jpg"
    path.write_bytes(b"\xff\xd8\xff" + np.random.default_rng(0).bytes(4096))
    with pytest.raises(ImageReadError, match=re.escape(str(path))):
        read_rgb(path)
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    with pytest.raises(ImageReadError, match="empty"):
        read_rgb(empty)


def test_an_image_path_that_is_a_folder_says_so(tmp_path: Path) -> None:
    from logogeo.io._images import read_rgb

    with pytest.raises(IsADirectoryError, match="is a folder"):
        read_rgb(tmp_path)


def test_sequence_with_a_truncated_jpeg_raises_naming_the_file(tmp_path: Path) -> None:
    from logogeo.io import ImageReadError, read_sequence

    folder = _seven_scenes(tmp_path / "seq")
    bad = folder / "frame-000001.color.jpg"
    _truncate(bad)
    seq = read_sequence(folder)
    assert seq.bad_frames == "raise"
    seq[0]
    with pytest.raises(ImageReadError, match=re.escape(str(bad))):
        seq[1]
    with pytest.raises(ImageReadError, match=re.escape(str(bad))):
        list(seq[1:])


def test_sequence_in_lost_mode_gives_a_lost_frame_for_a_truncated_jpeg(tmp_path: Path) -> None:
    import localizers
    from localizers.base import Status
    from logogeo.io import read_sequence

    folder = _seven_scenes(tmp_path / "seq")
    bad = folder / "frame-000001.color.jpg"
    _truncate(bad)
    seq = read_sequence(folder, bad_frames="lost")
    frames = list(seq)
    assert [f.read_error is None for f in frames] == [True, False, True]
    assert str(bad) in frames[1].read_error and "truncated" in frames[1].read_error
    assert frames[1].index == 1 and frames[1].timestamp == seq.timestamps[1]
    assert not frames[1].rgb.any() and not frames[1].depth.any()
    assert frames[1].T_world_cam is not None  # the ground truth is still there for the evaluation
    assert seq[1:].bad_frames == "lost" and seq[1:][0].read_error == frames[1].read_error

    loc = localizers.create("open3d-rgbd")
    loc.reset(seq.camera, None)
    statuses = [loc.update(f) for f in frames]
    assert statuses[1].status == Status.LOST
    assert "valid depth" in statuses[1].info["reason"]


def test_bad_frames_option_is_checked(tmp_path: Path) -> None:
    from logogeo.io import read_sequence

    folder = _seven_scenes(tmp_path / "seq", n=1)
    with pytest.raises(ValueError, match=r"bad_frames must be one of \('raise', 'lost'\), got 'skip'"):
        read_sequence(folder, bad_frames="skip")


# ===================================================================================== item 3: intrinsics vs image size
K_640 = "585 0 320\n0 585 240\n0 0 1\n"


def test_seven_scenes_half_size_images_rescale_the_file_intrinsics(tmp_path: Path) -> None:
    from logogeo.io import read_sequence

    seq = read_sequence(_seven_scenes(tmp_path / "s", n=1, size=(320, 240), intrinsics=K_640))
    assert seq.meta["camera_source"] == "file"
    assert seq.camera == PinholeCamera(585.0, 585.0, 320.0, 240.0, 640, 480).resized(320, 240)
    assert seq.camera.cx == pytest.approx(159.75) and seq.camera.fx == pytest.approx(292.5)
    full = read_sequence(_seven_scenes(tmp_path / "f", n=1, size=(640, 480), intrinsics=K_640))
    assert (full.camera.cx, full.camera.cy, full.camera.width) == (320.0, 240.0, 640)


def test_seven_scenes_file_intrinsics_for_another_aspect_are_rejected_with_both_sizes(tmp_path: Path) -> None:
    from logogeo.io import SequenceError, read_sequence

    folder = _seven_scenes(tmp_path / "s", n=1, size=(320, 200), intrinsics=K_640)
    with pytest.raises(SequenceError, match=r"camera-intrinsics\.txt: intrinsics for 640x480 images do not fit "
                                            r"the 320x200 images"):
        read_sequence(folder)


def test_seven_scenes_default_intrinsics_for_another_aspect_are_rejected(tmp_path: Path) -> None:
    from logogeo.io import SequenceError, read_sequence

    with pytest.raises(SequenceError, match=r"default 7-Scenes intrinsics: intrinsics for 640x480 images do not fit "
                                            r"the 320x200 images"):
        read_sequence(_seven_scenes(tmp_path / "s", n=1, size=(320, 200)))


def test_project_sidecar_intrinsics_for_a_larger_size_are_rescaled_or_rejected(tmp_path: Path) -> None:
    import json

    from logogeo.io import InMemorySequence, RGBDFrame, SequenceError, read_sequence, write_sequence

    cam = PinholeCamera(50.0, 50.0, 31.5, 23.5, 64, 48)
    frames = [RGBDFrame(0.1 * i, _texture(64, 48, i), np.full((48, 64), 1.5, np.float32), cam, index=i)
              for i in range(2)]
    folder = tmp_path / "p"
    write_sequence(folder, InMemorySequence(frames))
    side = folder / "logogeo.json"
    data = json.loads(side.read_text())
    data["camera"] = {"fx": 100.0, "fy": 100.0, "cx": 63.5, "cy": 47.5, "width": 128, "height": 96}
    side.write_text(json.dumps(data))
    assert read_sequence(folder).camera == cam
    data["camera"].update(height=80)
    side.write_text(json.dumps(data))
    with pytest.raises(SequenceError, match="intrinsics for 128x80 images do not fit the 64x48 images"):
        read_sequence(folder)


def test_interndata_matrix_with_an_off_image_principal_point_is_rejected() -> None:
    from logogeo.io import SequenceError
    from logogeo.io._util import camera_from_intrinsics

    with pytest.raises(SequenceError, match=r"principal point \(320, 240\) is far from the centre of the 64x48"):
        camera_from_intrinsics([[585, 0, 320], [0, 585, 240], [0, 0, 1]], 64, 48, "data.json: camera_intrinsic")


# ====================================================================================== item 4: latin-1 bytes
def test_tum_file_with_a_latin1_byte_names_the_file_and_line(tmp_path: Path) -> None:
    from logogeo.tum_file import TUMFormatError, read_tum

    path = tmp_path / "traj.txt"
    path.write_bytes(b"# poses\n0.0 0 0 0 0 0 0 1\n# caf\xe9\n1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(TUMFormatError, match=re.escape(f"{path}:3: not UTF-8 text (byte 0xe9 at column 6)")):
        read_tum(path)


def test_tum_file_path_that_is_a_folder_says_so(tmp_path: Path) -> None:
    from logogeo.tum_file import read_tum

    with pytest.raises(IsADirectoryError, match="is a folder"):
        read_tum(tmp_path)
    with pytest.raises(FileNotFoundError, match=re.escape(str(tmp_path / "nope.txt"))):
        read_tum(tmp_path / "nope.txt")


def test_tum_rgbd_list_file_with_a_latin1_byte_names_the_file_and_line(tmp_path: Path) -> None:
    from logogeo.io import SequenceError, read_sequence

    (tmp_path / "rgb.txt").write_bytes(b"# colour\n# \xb5s\n")
    (tmp_path / "depth.txt").write_text("# depth\n")
    with pytest.raises(SequenceError, match=re.escape(f"{tmp_path / 'rgb.txt'}:2: not UTF-8 text (byte 0xb5")):
        read_sequence(tmp_path)


def test_seven_scenes_pose_file_with_a_latin1_byte_names_the_file(tmp_path: Path) -> None:
    from logogeo.io import SequenceError, read_sequence

    folder = _seven_scenes(tmp_path / "s", n=2)
    pose = folder / "frame-000001.pose.txt"
    pose.write_bytes(pose.read_bytes() + b"# \xe9\n")
    with pytest.raises(SequenceError, match=re.escape(f"{pose}:5: not UTF-8 text")):
        read_sequence(folder)


# ====================================================================================== item 5: file modes
@pytest.fixture
def umask_022() -> Iterator[None]:
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_atomic_write_gives_the_umask_mode(tmp_path: Path, umask_022: None) -> None:
    from logogeo.atomic import atomic_write

    assert _mode(atomic_write(tmp_path / "a" / "results.json", "{}")) == 0o644
    os.umask(0o027)
    assert _mode(atomic_write(tmp_path / "b.json", b"{}")) == 0o640


def test_atomic_directory_gives_the_umask_mode(tmp_path: Path, umask_022: None) -> None:
    from logogeo.atomic import atomic_directory

    with atomic_directory(tmp_path / "out") as tmp:
        (tmp / "x.txt").write_text("x")
    assert _mode(tmp_path / "out") == 0o755


def test_written_tum_file_and_sequence_have_the_umask_modes(tmp_path: Path, umask_022: None) -> None:
    from logogeo.io import InMemorySequence, RGBDFrame, write_sequence
    from logogeo.trajectory import Trajectory, write_tum

    write_tum(tmp_path / "t.txt", Trajectory(np.array([0.0, 1.0]), SE3.identity((2,))))
    assert _mode(tmp_path / "t.txt") == 0o644
    cam = PinholeCamera(50.0, 50.0, 7.5, 5.5, 16, 12)
    frame = RGBDFrame(0.0, _texture(16, 12), np.ones((12, 16), np.float32), cam)
    write_sequence(tmp_path / "seq", InMemorySequence([frame]))
    assert _mode(tmp_path / "seq") == 0o755
    assert _mode(tmp_path / "seq" / "logogeo.json") == 0o644


# ====================================================================================== item 6: checkpoints
IMPLICIT = ROOT / "localizers" / "implicit" / "default.safetensors"
SHIPPED = [IMPLICIT, ROOT / "planners" / "checkpoints" / "diffusion.safetensors",
           ROOT / "planners" / "checkpoints" / "logoplanner.safetensors"]


def _tiny(tmp_path: Path) -> Path:
    torch = pytest.importorskip("torch")
    from logogeo.checkpoint import save_state_dict

    torch.manual_seed(0)
    return save_state_dict(torch.nn.Linear(4, 3), tmp_path / "tiny.safetensors", {"format": "test/1", "n": 3})


def test_checkpoint_digest_is_written_and_verified(tmp_path: Path) -> None:
    from logogeo.checkpoint import DIGEST_KEY, load_state_dict, read_metadata, tensor_digest

    path = _tiny(tmp_path)
    meta = read_metadata(path)
    assert meta["n"] == 3 and meta[DIGEST_KEY].startswith("sha256:")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tensors, meta2 = load_state_dict(path)
    assert meta2 == meta and set(tensors) == {"weight", "bias"}
    assert tensor_digest(tensors) == meta[DIGEST_KEY]


def test_implicit_checkpoint_with_4kb_of_random_bytes_raises_naming_the_path(tmp_path: Path) -> None:
    from localizers.implicit.checkpoint import load_model

    rng = np.random.default_rng(0)
    for offset in (IMPLICIT.stat().st_size // 2, 0):  # inside the tensors, then over the header
        path = tmp_path / f"damaged{offset}.safetensors"
        shutil.copyfile(IMPLICIT, path)
        with open(path, "r+b") as fh:
            fh.seek(offset)
            fh.write(rng.bytes(4096))
        with pytest.raises(ValueError, match=re.escape(str(path))):
            load_model(path)


def test_checkpoint_of_random_bytes_raises_naming_the_path_not_a_safetensor_error(tmp_path: Path) -> None:
    from localizers.implicit.checkpoint import load_model
    from logogeo.checkpoint import CheckpointError, load_state_dict, read_metadata

    path = tmp_path / "noise.safetensors"
    path.write_bytes(np.random.default_rng(1).bytes(4096))
    for fn in (load_state_dict, read_metadata, load_model):
        with pytest.raises(CheckpointError, match=re.escape(str(path)) + ".*not a safetensors checkpoint"):
            fn(path)


def test_checkpoint_with_all_nan_weights_raises_naming_the_tensor(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from localizers.implicit.checkpoint import load_model
    from logogeo.checkpoint import CheckpointError, load_state_dict, save_state_dict

    model, _ = load_model(IMPLICIT)
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(float("nan"))
    meta = {k: v for k, v in load_state_dict(IMPLICIT)[1].items() if k != "tensor_digest"}
    path = save_state_dict(model, tmp_path / "nan.safetensors", meta)
    first = sorted(n for n, t in model.state_dict().items() if t.is_floating_point() and t.isnan().any())[0]
    with pytest.raises(CheckpointError, match=re.escape(f"checkpoint {path}: tensor {first!r}") + ".*non-finite"):
        load_model(path)


def test_checkpoint_path_that_is_a_folder_says_so(tmp_path: Path) -> None:
    from localizers.implicit.checkpoint import load_model
    from logogeo.checkpoint import file_digest, load_state_dict, read_metadata

    for fn in (load_state_dict, read_metadata, file_digest, load_model):
        with pytest.raises(IsADirectoryError, match=re.escape(str(tmp_path)) + " is a folder"):
            fn(tmp_path)


def test_checkpoint_without_a_digest_loads_with_a_warning(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from safetensors.torch import save_file

    from logogeo.checkpoint import DIGEST_KEY, add_tensor_digest, load_state_dict, read_metadata

    path = tmp_path / "old.safetensors"
    save_file({"w": torch.arange(6.0).reshape(2, 3)}, str(path), metadata={"format": "test/1"})
    with pytest.warns(UserWarning, match=f"{re.escape(str(path))} has no tensor_digest"):
        tensors, meta = load_state_dict(path)
    assert meta == {"format": "test/1"} and tensors["w"][1, 2] == 5.0
    digest = add_tensor_digest(path)
    assert read_metadata(path) == {"format": "test/1", DIGEST_KEY: digest}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.equal(load_state_dict(path)[0]["w"], tensors["w"])


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_checkpoints_carry_a_verified_digest(path: Path) -> None:
    from logogeo.checkpoint import DIGEST_KEY, load_state_dict, read_metadata

    assert str(read_metadata(path).get(DIGEST_KEY, "")).startswith("sha256:")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_state_dict(path)


def test_saved_checkpoint_has_the_umask_mode(tmp_path: Path, umask_022: None) -> None:
    assert _mode(_tiny(tmp_path)) == 0o644
