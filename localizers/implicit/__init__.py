"""The implicit (learned) LoGoPlanner localizer: a metric-aware geometry transformer over RGB-D windows.

- :mod:`~localizers.implicit.model`: the model (alternating intra/inter-frame attention, 2-D RoPE,
  pose / chassis / local-point / world-point / goal heads and their features);
- :mod:`~localizers.implicit.data`: training windows rendered in the embedded world, cached once;
- :mod:`~localizers.implicit.train`: the training loop (progress, validation, curves, resume, DDP);
- :mod:`~localizers.implicit.localizer`: :class:`ImplicitLocalizer`, ``localizers.create("implicit")``;
- :mod:`~localizers.implicit.odometry`: the frame window and the planar odometry chain (shared with
  ``logoplanner``);
- :mod:`~localizers.implicit.checkpoint`: safetensors checkpoints; ``default.safetensors`` is shipped.

torch is imported by this package only (never by ``logogeo`` or the other localizers), and only for the
regression head and training: the default solver head runs on numpy and OpenCV.
See docs/implicit.md.
"""

from __future__ import annotations

from localizers.implicit.localizer import ImplicitConfig, ImplicitLocalizer

__all__ = ["ImplicitConfig", "ImplicitLocalizer"]
