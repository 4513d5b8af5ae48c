"""``logogeo ape`` and ``logogeo rpe``: evo's ``evo_ape tum`` / ``evo_rpe tum`` on two TUM files.

The same numbers as evo 1.38 (translation part, evo's default ``pose_relation``): the poses are
associated by timestamp (:func:`logogeo.trajectory.associate`, evo's ``--t_max_diff`` 0.01 s and
``--t_offset``), the estimate aligned to the reference (:func:`logogeo.alignment.align`, evo's
``-a`` / ``-as``), then :func:`logogeo.metrics.ate` / :func:`logogeo.metrics.rpe` give the
statistics. Unlike evo, the alignment defaults to ``se3`` (evo: none unless ``-a``).
matplotlib is imported only for ``--plot``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import typer

__all__ = ["ape", "rpe"]


class Align(StrEnum):
    se3 = "se3"
    sim3 = "sim3"
    none = "none"


class DeltaUnit(StrEnum):
    frames = "frames"
    f = "f"
    m = "m"


_LABEL = {"se3": "SE(3) Umeyama alignment", "sim3": "Sim(3) Umeyama alignment", "none": "no alignment"}


@contextmanager
def _usage_errors() -> Iterator[None]:
    """A missing / unreadable / malformed file or an impossible evaluation: a one-line usage error (exit 2)."""
    try:
        yield
    except (OSError, ValueError) as exc:
        raise typer.BadParameter(" ".join(str(exc).split()) or type(exc).__name__) from None


def _prepared(ref_path: Path, est_path: Path, align: str, t_max_diff: float, t_offset: float) -> tuple[Any, Any, float]:
    """Read, associate and align: ``(ref, aligned est, scale)``, both of equal length."""
    from logogeo.alignment import align as align_trajectory
    from logogeo.trajectory import associate, read_tum

    ref = read_tum(ref_path)
    est = read_tum(est_path)
    ref, est = associate(ref, est, max_diff=t_max_diff, offset=t_offset)
    if align == "none":
        return ref, est, 1.0
    aligned = align_trajectory(ref, est, method=align)  # type: ignore[arg-type]
    return ref, aligned.trajectory, aligned.scale


def _table(title: str, stats: Any, lines: list[str]) -> str:
    e = stats.errors
    rows = {"max": stats.max, "mean": stats.mean, "median": stats.median, "min": stats.min,
            "rmse": stats.rmse, "sse": float(np.dot(e, e)), "std": stats.std}
    body = "\n".join(f"{k:>10}  {v:.6f}" for k, v in rows.items())
    return "\n".join([title, *lines, "", body])


def _alignment_line(align: str, scale: float) -> str:
    return f"alignment: {_LABEL[align]}" + (f", scale {scale:.6f}" if align == "sim3" else "")


def _plot_folder(path: Path | None) -> None:
    """Create the folder of ``--plot`` before any figure is computed (ValueError when it cannot be)."""
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--plot {path} cannot be written: {exc.strerror or exc}") from None


def _savefig(fig: Any, plt: Any, path: Path) -> None:
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise ValueError(f"--plot {path} cannot be written: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


def _plot_ape(ref: Any, est: Any, errors: np.ndarray, align: str, path: Path) -> None:
    from eval.plots import _plt

    plt = _plt()
    fig, (top, err) = plt.subplots(1, 2, figsize=(12, 5))
    r, p = ref.positions, est.positions
    top.plot(r[:, 0], r[:, 1], "k--", lw=1.2, label="reference")
    sc = top.scatter(p[:, 0], p[:, 1], c=errors, s=6, cmap="viridis", label=f"estimate ({_LABEL[align]})")
    fig.colorbar(sc, ax=top, label="APE (m)")
    top.set(xlabel="x (m)", ylabel="y (m)", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(loc="best", fontsize=8)
    t = ref.timestamps - ref.timestamps[0]
    err.plot(t, errors, lw=1.0)
    rmse = float(np.sqrt(np.mean(errors * errors)))
    err.axhline(rmse, color="r", ls="--", lw=1.0, label=f"rmse {rmse:.4f} m")
    err.set(xlabel="time (s)", ylabel="APE, translation (m)", title="error along the trajectory")
    err.legend(loc="best", fontsize=8)
    fig.tight_layout()
    _savefig(fig, plt, path)


def _plot_rpe(ref: Any, pairs: np.ndarray, errors: np.ndarray, delta: float, unit: str, path: Path) -> None:
    from eval.plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    t = ref.timestamps[pairs[:, 0]] - ref.timestamps[0]
    ax.plot(t, errors, ".-", lw=0.8, ms=3)
    rmse = float(np.sqrt(np.mean(errors * errors)))
    ax.axhline(rmse, color="r", ls="--", lw=1.0, label=f"rmse {rmse:.4f} m")
    ax.set(xlabel="segment start time (s)", ylabel="RPE, translation (m)",
           title=f"error per segment (delta = {delta:g} {unit})")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    _savefig(fig, plt, path)


def ape(
    ref: Path = typer.Argument(..., help="Reference (ground truth) TUM file: timestamp tx ty tz qx qy qz qw."),
    est: Path = typer.Argument(..., help="Estimated TUM file."),
    align: Align = typer.Option(Align.se3, "--align", "-a",
                                help="se3 (evo -a), sim3 (evo -as, with scale) or none."),
    t_max_diff: float = typer.Option(0.01, "--t_max_diff", "--t-max-diff", min=0.0,
                                     help="Largest timestamp difference (s) of an associated pair (evo's default)."),
    t_offset: float = typer.Option(0.0, "--t_offset", "--t-offset", help="Added to the estimate's timestamps (s)."),
    plot: Path = typer.Option(None, "--plot", help="Write a PNG: top view (reference vs aligned estimate) "
                              "and the error along the trajectory."),
) -> None:
    """Absolute pose error (ATE) of EST against REF, translation part: evo_ape's statistics."""
    from logogeo.metrics import ate

    with _usage_errors():
        _plot_folder(plot)
        Q, P, scale = _prepared(ref, est, align.value, t_max_diff, t_offset)
        stats = ate(Q, P, align="none", associate=False)
    typer.echo(_table("APE w.r.t. translation part (m)", stats, [
        f"associated poses: {stats.n} (t_max_diff {t_max_diff:g} s, t_offset {t_offset:g} s)",
        _alignment_line(align.value, scale)]))
    if plot is not None:
        with _usage_errors():
            _plot_ape(Q, P, stats.errors, align.value, plot)
        typer.echo(f"plot: {plot}")


def rpe(
    ref: Path = typer.Argument(..., help="Reference (ground truth) TUM file: timestamp tx ty tz qx qy qz qw."),
    est: Path = typer.Argument(..., help="Estimated TUM file."),
    delta: float = typer.Option(1.0, "--delta", "-d", help="Distance of the pose pairs, in --delta_unit."),
    delta_unit: DeltaUnit = typer.Option(DeltaUnit.frames, "--delta_unit", "--delta-unit", "-u",
                                         help="frames (evo's f; delta a positive integer) or m (travelled path)."),
    all_pairs: bool = typer.Option(False, "--all_pairs", "--all-pairs",
                                   help="Every pair at distance delta, not only consecutive ones (evo's --all_pairs)."),
    align: Align = typer.Option(Align.se3, "--align", "-a",
                                help="se3 (evo -a: no effect on the RPE), sim3 (evo -as: rescales) or none."),
    t_max_diff: float = typer.Option(0.01, "--t_max_diff", "--t-max-diff", min=0.0,
                                     help="Largest timestamp difference (s) of an associated pair (evo's default)."),
    t_offset: float = typer.Option(0.0, "--t_offset", "--t-offset", help="Added to the estimate's timestamps (s)."),
    plot: Path = typer.Option(None, "--plot", help="Write a PNG of the error per segment."),
) -> None:
    """Relative pose error (RPE) of EST against REF, translation part: evo_rpe's statistics."""
    from logogeo.metrics import relative_pairs
    from logogeo.metrics import rpe as rpe_stats

    unit = "m" if delta_unit is DeltaUnit.m else "frames"
    with _usage_errors():
        _plot_folder(plot)
        Q, P, scale = _prepared(ref, est, align.value, t_max_diff, t_offset)
        stats = rpe_stats(Q, P, delta, unit, all_pairs=all_pairs, align="none", associate=False)  # type: ignore[arg-type]
    kind = "all pairs" if all_pairs else "consecutive pairs"
    typer.echo(_table("RPE w.r.t. translation part (m)", stats, [
        f"for delta = {delta:g} ({'m' if unit == 'm' else 'frames'}) using {kind}: {stats.n} pairs",
        f"associated poses: {len(Q)} (t_max_diff {t_max_diff:g} s, t_offset {t_offset:g} s)",
        _alignment_line(align.value, scale)]))
    if plot is not None:
        with _usage_errors():
            pairs = relative_pairs(P, delta, unit, all_pairs=all_pairs)  # type: ignore[arg-type]
            _plot_rpe(Q, pairs, stats.errors, delta, unit, plot)
        typer.echo(f"plot: {plot}")
