"""The ``logogeo.json`` sidecar of the project's sequence layout: from ``meta`` to JSON.

Validation and conversion of the flat ``meta`` dict given to
:func:`~logogeo.io.project.write_sequence` into the sidecar's fields, and the sidecar's text
(one top-level key per line, one row per line for tables of numbers). The schema is documented
in :mod:`logogeo.io.project`.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

__all__ = ["sidecar_fields", "camera_dict", "format_sidecar", "IGNORED_KEYS", "KNOWN_KEYS"]

IGNORED_KEYS = frozenset(
    {"layout", "format", "version", "num_frames", "camera", "depth_scale", "rgb_files", "depth_files"}
)
"""``meta`` keys that describe the files: recomputed by the writer, never stored from ``meta``."""
KNOWN_KEYS = ("name", "mount", "scene_family", "seed", "goal", "expert_path", "chassis_poses", "extras")
"""``meta`` keys with a field of their own in the sidecar (all others go to ``extras``)."""


def _jsonable(value: Any, key: str) -> Any:
    """Convert numpy types, tuples and paths for JSON; reject what JSON cannot hold."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"meta[{key!r}]: non-finite number {v} cannot be stored in JSON")
        return v
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), key)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"meta[{key!r}]: dict keys must be strings for JSON, got {k!r}")
            out[k] = _jsonable(v, f"{key}.{k}")
        return out
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{key}[{i}]") for i, v in enumerate(value)]
    raise TypeError(
        f"meta[{key!r}]: {type(value).__name__} cannot be stored in JSON "
        "(use numbers, strings, lists, dicts or numpy arrays)"
    )


def _points(value: Any, key: str, widths: tuple[int, ...], ndim: int) -> list[Any] | None:
    if value is None:
        return None
    if hasattr(value, "xytheta"):  # SE2
        value = value.xytheta
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != ndim or arr.shape[-1] not in widths:
        shape = "(" + ("M, " if ndim == 2 else "") + "|".join(map(str, widths)) + ")"
        raise ValueError(f"meta[{key!r}] must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"meta[{key!r}] must be finite")
    return arr.tolist()


def _chassis_poses(value: Any) -> list[list[float]] | None:
    if value is None:
        return None
    poses = getattr(value, "poses", None)
    if poses is not None and hasattr(value, "timestamps"):  # a Trajectory
        if not getattr(value, "is_planar", False):
            value = value.to_planar()
        value = value.poses
    return _points(value, "chassis_poses", (3,), 2)


def _mount_dict(value: Any) -> dict[str, float] | None:
    if value is None:
        return None
    if isinstance(value, dict):
        try:
            h, p = float(value["height"]), float(value["pitch"])
        except KeyError as exc:
            raise ValueError(f"meta['mount'] lacks {exc.args[0]!r} (needs height, pitch[, forward])") from None
        f = float(value.get("forward", 0.0))
    elif all(hasattr(value, a) for a in ("height", "pitch", "forward")):
        h, p, f = float(value.height), float(value.pitch), float(value.forward)
    else:
        raise TypeError(f"meta['mount'] must be a CameraMount or a dict, got {type(value).__name__}")
    if not all(math.isfinite(v) for v in (h, p, f)):
        raise ValueError("meta['mount'] must be finite")
    return {"height": h, "pitch": p, "forward": f}


def sidecar_fields(meta: dict[str, Any], name: str) -> dict[str, Any]:
    """The sidecar fields that come from ``meta`` (camera, counts and scale are added later)."""
    if not isinstance(meta, dict):
        raise TypeError(f"meta must be a dict, got {type(meta).__name__}")
    extras: dict[str, Any] = {}
    for k, v in meta.items():
        if not isinstance(k, str):
            raise TypeError(f"meta keys must be strings, got {k!r}")
        if k in KNOWN_KEYS or k in IGNORED_KEYS:
            continue
        extras[k] = _jsonable(v, k)
    if meta.get("extras") is not None:
        if not isinstance(meta["extras"], dict):
            raise TypeError("meta['extras'] must be a dict")
        extras.update(_jsonable(meta["extras"], "extras"))
    seed = meta.get("seed")
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"meta['seed'] must be an integer, got {seed!r}")
        seed = int(seed)
    family = meta.get("scene_family")
    if family is not None and not isinstance(family, str):
        raise TypeError(f"meta['scene_family'] must be a string, got {family!r}")
    return {
        "name": str(meta.get("name") or name),
        "mount": _mount_dict(meta.get("mount")),
        "scene": {"family": family, "seed": seed},
        "goal": _points(meta.get("goal"), "goal", (2, 3), 1),
        "expert_path": _points(meta.get("expert_path"), "expert_path", (2, 3), 2),
        "chassis_poses": _chassis_poses(meta.get("chassis_poses")),
        "extras": extras,
    }


def camera_dict(camera: Any) -> dict[str, Any]:
    return {
        "fx": float(camera.fx),
        "fy": float(camera.fy),
        "cx": float(camera.cx),
        "cy": float(camera.cy),
        "width": int(camera.width),
        "height": int(camera.height),
    }


def format_sidecar(sidecar: dict[str, Any]) -> str:
    """JSON text with one top-level key per line and one row per line for tables of numbers."""
    items = []
    for key, value in sidecar.items():
        if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
            rows = ",\n  ".join(json.dumps(v, allow_nan=False) for v in value)
            text = f"[\n  {rows}\n ]"
        elif isinstance(value, dict) and key == "extras":
            text = json.dumps(value, allow_nan=False, indent=2).replace("\n", "\n ")
        else:
            text = json.dumps(value, allow_nan=False)
        items.append(f" {json.dumps(key)}: {text}")
    return "{\n" + ",\n".join(items) + "\n}\n"
