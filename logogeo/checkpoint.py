"""Model checkpoints as safetensors with JSON metadata: one writer and reader for every model.

Weights are tensors only (no pickle). safetensors metadata values must be strings, so every
non-string value is stored as JSON and decoded on reading. Writes are atomic (a temporary file
next to the destination, then :func:`os.replace`). torch and safetensors are imported when a
function is called, never by ``import logogeo``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["save_state_dict", "read_metadata", "file_digest", "weights_digest"]


def save_state_dict(model: Any, path: str | os.PathLike[str], metadata: dict[str, Any]) -> Path:
    """Write ``model.state_dict()`` (parameters and persistent buffers) to ``path`` atomically,
    with ``metadata`` (strings kept, other values JSON-encoded). Returns the path."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    meta = {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in metadata.items()}
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        save_file(state, str(tmp), metadata=meta)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata of a checkpoint, JSON values decoded (other strings as they are)."""
    from safetensors import safe_open

    if not Path(path).is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata() or {})
    out: dict[str, Any] = {}
    for k, v in meta.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, ValueError):
            out[k] = v
    return out


def file_digest(path: str | os.PathLike[str], length: int = 12) -> str:
    """The first ``length`` hex digits of the SHA-1 of a file's bytes (identifies a checkpoint)."""
    import hashlib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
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
