"""The inference device of the learned models: ``device = "auto" | "cpu" | "cuda" | "cuda:N"``.

One rule for the implicit localizer (:class:`~localizers.implicit.ImplicitConfig`), the learned
planners (:class:`planners._learned.LearnedConfig`) and training (:func:`logogeo.training.resolve_device`):

- ``"auto"``: the first CUDA device when torch sees one and ``LOGOGEO_CPU`` is not ``1``, else the CPU;
- ``"cpu"``, ``"cuda"`` (device 0) or ``"cuda:N"``: that device; asking for a CUDA device that torch
  does not see is a :class:`~logogeo.config.ConfigError` naming the option and what is available.

The model and every input tensor go to the device; outputs come back as CPU numpy arrays. Seeded
sampling noise is drawn on the CPU with the episode's generator and then moved, so plans do not
depend on the device beyond float rounding.

:func:`check_device` is the syntax check (no torch, for a config's ``validate``);
:func:`resolve_device` imports torch (``import logogeo`` does not).
"""

from __future__ import annotations

import os
import re
from typing import Any

from logogeo.config import ConfigError

__all__ = ["check_device", "resolve_device", "available_devices", "DEVICE_HELP"]

DEVICE_HELP = "auto (CUDA when available, else CPU), cpu, cuda or cuda:N"
_PATTERN = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def check_device(value: Any, owner: str = "") -> str:
    """``value`` when it is ``auto``, ``cpu``, ``cuda`` or ``cuda:N``, else a ConfigError naming ``device``."""
    if not isinstance(value, str) or not _PATTERN.match(value):
        where = f"{owner}: " if owner else ""
        raise ConfigError(f"{where}device must be {DEVICE_HELP}, got {value!r}")
    return value


def available_devices() -> list[str]:
    """The devices torch can use here: ``cpu`` and ``cuda:0 .. cuda:K-1``."""
    import torch

    n = torch.cuda.device_count() if torch.cuda.is_available() else 0
    return ["cpu"] + [f"cuda:{i}" for i in range(n)]


def resolve_device(value: str, owner: str = "") -> Any:
    """The ``torch.device`` of a ``device`` option (see the module docstring)."""
    import torch

    check_device(value, owner)
    if value == "auto":
        use = torch.cuda.is_available() and os.environ.get("LOGOGEO_CPU", "") != "1"
        return torch.device("cuda", 0) if use else torch.device("cpu")
    if value == "cpu":
        return torch.device("cpu")
    index = int(value.split(":")[1]) if ":" in value else 0
    have = available_devices()
    if f"cuda:{index}" not in have:
        where = f"{owner}: " if owner else ""
        seen = ("torch sees no CUDA device (torch.cuda.is_available() is False)" if len(have) == 1
                else f"torch sees {len(have) - 1} CUDA device(s)")
        raise ConfigError(f"{where}device={value!r} asked for, but {seen}; available: {', '.join(have)} "
                          "(use device='auto' or 'cpu')")
    return torch.device("cuda", index)
