"""Model checkpoints as safetensors with JSON metadata: one writer and reader for every model.

Weights are tensors only (no pickle). safetensors metadata values must be strings, so every
non-string value is stored as JSON and decoded on reading. Writes are atomic
(:func:`logogeo.atomic.atomic_write`). torch and safetensors are imported when a function is
called, never by ``import logogeo``.

Integrity: :func:`save_state_dict` stores ``metadata["tensor_digest"]``, the SHA-256 of the
tensors (sorted names, dtypes, shapes and bytes: :func:`tensor_digest`), and
:func:`load_state_dict` verifies it, so a file damaged on disk (random bytes written into it, a
truncated copy) raises :class:`CheckpointError` naming the path instead of loading wrong weights.
Non-finite (NaN, inf) weights are rejected as well, naming the first bad tensor. A checkpoint
without a digest (written before digests existed) loads with a warning;
:func:`add_tensor_digest` adds one without touching the tensors.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import warnings
from pathlib import Path
from typing import Any

from logogeo.atomic import atomic_write

__all__ = [
    "CheckpointError",
    "save_state_dict",
    "load_state_dict",
    "load_arrays",
    "read_metadata",
    "tensor_digest",
    "add_tensor_digest",
    "file_digest",
    "weights_digest",
    "DIGEST_KEY",
]

DIGEST_KEY = "tensor_digest"
"""The metadata key of the tensors' SHA-256 (``"sha256:<hex>"``)."""

_MAX_HEADER = 100 * 2**20  # safetensors' own limit on the JSON header


class CheckpointError(ValueError):
    """A checkpoint file that is not a readable, intact safetensors file; the message names the path."""


def _check_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if p.is_dir():
        raise IsADirectoryError(f"checkpoint {p} is a folder, not a .safetensors file")
    if not p.is_file():
        raise FileNotFoundError(f"no checkpoint at {p}")
    return p


def _parse(data: bytes, where: str, whole: bool = True) -> tuple[dict[str, Any], dict[str, str], memoryview]:
    """``(tensor entries, raw string metadata, data buffer)`` of a safetensors file's bytes
    (``whole=False``: only the header was read; the tensors' offsets are not checked)."""
    if len(data) < 8:
        raise CheckpointError(f"{where}: not a safetensors checkpoint ({len(data)} bytes, too short for a header)")
    (n,) = struct.unpack("<Q", data[:8])
    if n > _MAX_HEADER or 8 + n > len(data):
        raise CheckpointError(f"{where}: not a safetensors checkpoint (corrupt or truncated: header of {n} bytes "
                              f"in a {len(data)}-byte file)")
    try:
        header = json.loads(bytes(data[8:8 + n]).decode("utf-8"))
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
    except (UnicodeDecodeError, ValueError) as exc:
        raise CheckpointError(f"{where}: not a safetensors checkpoint (corrupt header: {exc})") from None
    meta = header.pop("__metadata__", None) or {}
    buf = memoryview(data)[8 + n:]
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise CheckpointError(f"{where}: corrupt header: __metadata__ must map names to strings")
    for name, entry in header.items():
        try:
            start, end = (int(v) for v in entry["data_offsets"])
            ok = isinstance(entry["dtype"], str) and all(int(d) >= 0 for d in entry["shape"])
        except (KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise CheckpointError(f"{where}: corrupt header entry for tensor {name!r}")
        if whole and not 0 <= start <= end <= len(buf):
            raise CheckpointError(f"{where}: tensor {name!r} lies outside the file (corrupt or truncated)")
    return header, meta, buf


def _digest(header: dict[str, Any], buf: memoryview) -> str:
    h = hashlib.sha256()
    for name in sorted(header):
        e = header[name]
        start, end = e["data_offsets"]
        h.update(json.dumps([name, e["dtype"], list(e["shape"]), end - start]).encode("utf-8"))
        h.update(buf[start:end])
    return "sha256:" + h.hexdigest()


# floating dtypes as (numpy dtype, exponent mask): all exponent bits set is inf or NaN
_FLOAT_BITS = {"F64": ("<u8", 0x7FF0000000000000), "F32": ("<u4", 0x7F800000), "F16": ("<u2", 0x7C00),
               "BF16": ("<u2", 0x7F80)}


def _first_non_finite(header: dict[str, Any], buf: memoryview) -> str | None:
    """The first (sorted) floating tensor holding a NaN or an infinity, read from the raw bytes."""
    import numpy as np

    for name in sorted(header):
        e = header[name]
        if e["dtype"] not in _FLOAT_BITS:
            continue
        dtype, mask = _FLOAT_BITS[e["dtype"]]
        start, end = e["data_offsets"]
        bits = np.frombuffer(buf[start:end], dtype=dtype)
        if bits.size and bool(((bits & bits.dtype.type(mask)) == mask).any()):
            return name
    return None


def tensor_digest(tensors: dict[str, Any]) -> str:
    """``"sha256:<hex>"`` of torch tensors: over the sorted names, each with its safetensors dtype,
    shape and bytes (independent of the order and the metadata of a file)."""
    from safetensors.torch import save

    header, _, buf = _parse(save(tensors), "tensor_digest")
    return _digest(header, buf)


def _encode(metadata: dict[str, Any]) -> dict[str, str]:
    return {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in metadata.items()}


def _decode(meta: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in meta.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out


def _save_tensors(tensors: dict[str, Any], path: Path, meta: dict[str, str]) -> Path:
    from safetensors.torch import save

    meta = {k: v for k, v in meta.items() if k != DIGEST_KEY}
    meta[DIGEST_KEY] = tensor_digest(tensors)
    return atomic_write(path, save(tensors, metadata=meta))


def save_state_dict(model: Any, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write ``model.state_dict()`` (parameters and persistent buffers) to ``path`` atomically,
    with ``metadata`` (strings kept, other values JSON-encoded) and the tensors' digest under
    :data:`DIGEST_KEY`. Returns the path."""
    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    return _save_tensors(state, Path(path), _encode(metadata))


def _read(path: str | os.PathLike[str]) -> tuple[Path, bytes, dict[str, Any], dict[str, str], memoryview]:
    p = _check_path(path)
    data = p.read_bytes()
    header, meta, buf = _parse(data, f"checkpoint {p}")
    return p, data, header, meta, buf


def _load_verified(path: str | os.PathLike[str], verify: bool, load: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The tensors (read by safetensors' ``load``) and decoded metadata of a checkpoint, checked as
    :func:`load_state_dict` says."""
    p, data, header, meta, buf = _read(path)
    stored = meta.get(DIGEST_KEY)
    if verify and stored is None:
        warnings.warn(f"checkpoint {p} has no {DIGEST_KEY} (written before digests existed): its weights are not "
                      "verified; add one with logogeo.checkpoint.add_tensor_digest(path)", stacklevel=3)
    elif verify and stored != _digest(header, buf):
        raise CheckpointError(f"checkpoint {p} is damaged: its tensors do not match the {DIGEST_KEY} stored in it "
                              "(the file was modified or truncated); restore or retrain it")
    try:
        tensors = load(data)
    except Exception as exc:  # safetensors' own SafetensorError for whatever _parse let through
        raise CheckpointError(f"checkpoint {p}: not a readable safetensors file ({exc})") from None
    bad = _first_non_finite(header, buf)
    if bad is not None:
        raise CheckpointError(f"checkpoint {p}: tensor {bad!r} {tuple(header[bad]['shape'])} has non-finite values "
                              "(NaN or inf): corrupt or diverged weights")
    return tensors, _decode(meta)


def load_state_dict(path: str | os.PathLike[str], device: str = "cpu",
                    verify: bool = True) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(tensors by name, metadata with JSON values decoded)`` of a checkpoint, verified.

    Raises FileNotFoundError / IsADirectoryError naming the path; :class:`CheckpointError`
    (a ValueError) naming the path for a file that is not safetensors, a digest that does not
    match the tensors (the file was damaged) or a tensor with NaN or infinite values (named).
    A checkpoint without a digest loads with a warning. ``verify=False`` skips the digest.
    """
    from safetensors.torch import load

    tensors, meta = _load_verified(path, verify, load)
    if device != "cpu":
        tensors = {k: v.to(device) for k, v in tensors.items()}
    return tensors, meta


def load_arrays(path: str | os.PathLike[str], verify: bool = True) -> tuple[dict[str, Any], dict[str, Any]]:
    """:func:`load_state_dict` without torch: ``(numpy arrays by name, metadata)``, checked the same way
    (for weights that run in numpy, such as the implicit localizer's solver head). bf16 tensors, which
    numpy has no type for, are a :class:`CheckpointError`."""
    from safetensors.numpy import load

    return _load_verified(path, verify, load)


def add_tensor_digest(path: str | os.PathLike[str]) -> str:
    """Add :data:`DIGEST_KEY` to a checkpoint written without one, rewriting only its metadata
    (atomically); the tensors and the other metadata are checked to be unchanged afterwards.
    Returns the digest."""
    from safetensors.torch import load

    p, data, header, meta, buf = _read(path)
    digest = _digest(header, buf)
    if meta.get(DIGEST_KEY) not in (None, digest):
        raise CheckpointError(f"checkpoint {p}: its {DIGEST_KEY} does not match its tensors; not rewriting it")
    before = {name: bytes(buf[e["data_offsets"][0]:e["data_offsets"][1]]) for name, e in header.items()}
    _save_tensors(load(data), p, meta)
    _, _, header2, meta2, buf2 = _read(p)
    after = {name: bytes(buf2[e["data_offsets"][0]:e["data_offsets"][1]]) for name, e in header2.items()}
    same = {k: (e["dtype"], e["shape"]) for k, e in header.items()} == {
        k: (e["dtype"], e["shape"]) for k, e in header2.items()}
    if not same or before != after or {k: v for k, v in meta2.items() if k != DIGEST_KEY} != {
            k: v for k, v in meta.items() if k != DIGEST_KEY} or meta2.get(DIGEST_KEY) != digest:
        raise CheckpointError(f"checkpoint {p}: rewriting the metadata changed the tensors or the metadata")
    return digest


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata of a checkpoint, JSON values decoded (other strings as they are); the tensors
    are not read or verified (see :func:`load_state_dict`). FileNotFoundError / IsADirectoryError
    / :class:`CheckpointError` name the path."""
    p = _check_path(path)
    with open(p, "rb") as fh:
        head = fh.read(8)
        n = struct.unpack("<Q", head)[0] if len(head) == 8 else -1
        if n < 0 or n > _MAX_HEADER:
            raise CheckpointError(f"checkpoint {p}: not a safetensors checkpoint (corrupt header)")
        data = head + fh.read(n)
    _, meta, _ = _parse(data, f"checkpoint {p}", whole=False)
    return _decode(meta)


def file_digest(path: str | os.PathLike[str], length: int = 12) -> str:
    """The first ``length`` hex digits of the SHA-1 of a file's bytes (identifies a checkpoint)."""
    path = _check_path(path)
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]


def weights_digest(cls: type, config: dict[str, Any] | None = None) -> str | None:
    """Digest of the checkpoint that the localizer or planner class ``cls`` loads with ``config``.

    A class with learned weights has a ``weights_file(config) -> Path`` classmethod (read without
    importing torch); any other class gives None. Experiments put the digest into their resume keys,
    so a retrained checkpoint is a new job and never resumes from another model's results.
    """
    fn = getattr(cls, "weights_file", None)
    if fn is None:
        return None
    return file_digest(fn(dict(config or {})))
