"""Checkpoints: weights as safetensors with the model config as JSON metadata; no pickle.

- ``save_weights(model, path, extra)``: every parameter and buffer (the normalisation statistics
  included) as a tensor; the metadata holds ``{"model_config": <json>, "format": "logogeo-implicit/1",
  ...extra}`` (values are strings, as safetensors requires).
- ``load_model(path)``: rebuild the model from the metadata and load the tensors (strict).
- Training resume state (``last.pt``) is a dict of tensors and plain numbers written with
  ``torch.save`` and read back with ``torch.load(weights_only=True)`` (see ``train.py``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from localizers.implicit.model import ImplicitGeometryModel, ModelConfig
from localizers.implicit.paths import DEFAULT_CHECKPOINT
from logogeo.checkpoint import load_state_dict, read_metadata, save_state_dict

__all__ = ["save_weights", "load_model", "read_metadata", "DEFAULT_CHECKPOINT", "FORMAT"]

FORMAT = "logogeo-implicit/1"


def save_weights(model: ImplicitGeometryModel, path: str | os.PathLike[str],
                 extra: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s state (parameters and persistent buffers) to ``path`` atomically."""
    return save_state_dict(model, path, {"format": FORMAT, "model_config": model.config.to_json(), **(extra or {})})


def load_model(path: str | os.PathLike[str] | None = None,
               device: str = "cpu") -> tuple[ImplicitGeometryModel, dict[str, Any]]:
    """Load a checkpoint (default: the shipped one); returns ``(model in eval mode, metadata)``.

    The tensors are verified (:func:`logogeo.checkpoint.load_state_dict`): a damaged file, a
    non-safetensors file or NaN weights raise a ValueError naming the path; a folder raises
    IsADirectoryError.
    """
    path = Path(path) if path else DEFAULT_CHECKPOINT
    if not path.exists():
        raise FileNotFoundError(f"no implicit-model checkpoint at {path}; train one with `logogeo train localizer`")
    meta = read_metadata(path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path} is not a logogeo implicit checkpoint (format {meta.get('format')!r})")
    tensors, meta = load_state_dict(path, device=device)
    cfg = meta["model_config"]
    config = ModelConfig.from_json(json.dumps(cfg) if isinstance(cfg, dict) else cfg)
    model = ImplicitGeometryModel(config)
    model.load_state_dict(tensors, strict=True)
    model.to(device).eval()
    return model, meta
