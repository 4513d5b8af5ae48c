"""Training curves (``curves.png`` of :func:`logogeo.training.fit`'s runs): :func:`plot_curves`, re-exported by
:mod:`logogeo.training`. matplotlib is imported when a figure is drawn."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_curves"]


def plot_curves(history: list[dict[str, Any]], vals: list[dict[str, Any]], path: Path, losses: Sequence[str],
                panels: Sequence[tuple[str, Sequence[str], bool]], val_losses: Sequence[str] = (),
                figsize: tuple[float, float] = (14, 3.8), dpi: int = 90) -> None:
    """Training curves: smoothed training ``losses`` (and ``val_losses`` of the validations) on a log
    axis, then one axis per ``(title, validation keys, log scale)`` panel. matplotlib is imported here."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 1 + len(panels), figsize=figsize)
    steps = np.array([h["step"] for h in history])
    for k in losses:
        y = np.array([h.get(k, np.nan) for h in history], float)
        if np.isfinite(y).any():
            w = max(1, len(y) // 50)
            ax[0].plot(steps[w - 1:], np.convolve(np.nan_to_num(y), np.ones(w) / w, mode="valid"), label=f"train {k}")
    vs = [v["step"] for v in vals]
    for k in val_losses:
        ax[0].plot(vs, [v.get(k, np.nan) for v in vals], "o-", ms=3, label=k)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].set_title("training losses (smoothed)")
    ax[0].legend(fontsize=7)
    for a, (title, keys, log) in zip(ax[1:], panels):
        for k in keys:
            a.plot(vs, [v.get(k, np.nan) for v in vals], marker=".", label=k)
        if log:
            a.set_yscale("log")
        a.set_title(title)
        a.set_xlabel("step")
        a.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    os.replace(tmp, path)
