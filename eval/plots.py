"""Report plots (PNG, matplotlib with the Agg backend; each episode's path and the episode GIF: Pillow).

The drift study's trajectories over maps and errors along distance (:func:`plot_drift_study`); the
navigation benchmark's episode paths (:func:`plot_episode`), episode animation (:func:`write_gif`)
and success against drift (:func:`plot_drift_sweep`). matplotlib is imported inside each function,
so importing this module needs numpy only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from eval.episodes import NO_LOCALIZER

__all__ = ["plot_drift_study", "load_tum_xy", "plot_episode", "write_gif", "plot_drift_sweep"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_tum_xy(path: Path) -> np.ndarray:
    """(N, 2) x, y camera positions of a TUM file."""
    from logogeo.trajectory import read_tum

    return read_tum(path).positions[:, :2]


def scene_from_meta(meta: dict[str, Any]) -> Any:
    """Rebuild the embedded-world scene a sequence was rendered in (None for other data)."""
    scene = meta.get("scene") if meta.get("source") == "logogeo.sim" else None
    if not isinstance(scene, dict) or "family" not in scene:
        return None
    from logogeo.sim import make_scene

    opts = scene.get("options") or {}
    return make_scene(scene["family"], int(scene["seed"]), low_texture=bool(opts.get("low_texture", False)),
                      layout=scene.get("layout") if scene["family"] == "commercial" else None,
                      clutter=float(opts.get("clutter", 1.0)))


def _occupancy_background(ax: Any, sequence_path: str | None) -> bool:
    """Draw the scene's occupancy grid under the trajectories, where the sequence has one."""
    if not sequence_path:
        return False
    from logogeo.io import read_sequence

    try:
        scene = scene_from_meta(read_sequence(sequence_path).meta)
    except (OSError, ValueError):
        return False
    if scene is None:
        return False
    scene.grid().plot(ax)
    return True


def plot_drift_study(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Per sequence: top-down trajectories (world frame of the ground truth, each estimate
    SE3-aligned to it) and the position error along the travelled distance. Returns the PNGs."""
    from logogeo import metrics
    from logogeo.trajectory import AlignmentError, align, read_tum

    plt = _plt()
    out = Path(out)
    written: list[Path] = []
    by_seq: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_seq.setdefault(r["sequence"], []).append(r)
    for name, rs in sorted(by_seq.items()):
        folder = out / "trajectories" / name
        gt_path = folder / "groundtruth.txt"
        if not gt_path.exists():
            continue
        gt = read_tum(gt_path)
        fig, (ax_map, ax_err) = plt.subplots(1, 2, figsize=(12, 5.2))
        has_map = _occupancy_background(ax_map, rs[0].get("sequence_path"))
        ax_map.plot(gt.positions[:, 0], gt.positions[:, 1], "k-", lw=2, label="ground truth")
        dist = gt.cumulative_distances()
        for r in sorted(rs, key=lambda r: r["localizer"]):
            p = folder / r.get("trajectory_file", f"{r['localizer']}.txt")
            if not p.exists():
                continue
            est = read_tum(p)
            if len(est) != len(gt):
                continue
            try:
                aligned = align(gt, est, method=r.get("ate_alignment", "se3")).trajectory
            except AlignmentError:
                aligned = align(gt, est, method="origin").trajectory
            xy = aligned.positions
            label = f"{r['localizer']} (ATE {r['ate_rmse_m']:.3f} m)"
            ax_map.plot(xy[:, 0], xy[:, 1], "-", lw=1.2, label=label)
            err = metrics.ate(gt, est, align=r.get("ate_alignment", "se3"), associate=False).errors
            ax_err.plot(dist, err, lw=1.2, label=r["localizer"])
        ax_map.set_aspect("equal")
        ax_map.set_xlabel("x (m)")
        ax_map.set_ylabel("y (m)")
        ax_map.set_title(f"{name}: camera positions" + (" over the occupancy map" if has_map else ""))
        ax_map.legend(fontsize=7, loc="best")
        ax_err.set_xlabel("distance travelled (m)")
        ax_err.set_ylabel("position error after SE3 alignment (m)")
        ax_err.set_title("error along the path")
        ax_err.grid(alpha=0.3)
        ax_err.legend(fontsize=7)
        fig.tight_layout()
        target = out / "plots" / f"{name}.png"
        target.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(target, dpi=110)
        plt.close(fig)
        written.append(target)
    return written


def plot_episode(scene: Any, ep: Any, poses: np.ndarray, est_xy: np.ndarray, path: Path, row: dict[str, Any]) -> None:
    """The episode over its map (PNG, Pillow: one per episode, so cheap to draw): occupancy (inflated band grey),
    shortest path (green), true path (blue), estimated path (orange), start (green dot), goal (red, with the
    success radius dotted) and where the robot stopped (black cross); the title line names the episode."""
    from PIL import Image, ImageDraw

    from logogeo.sim import navigation_grid

    path.parent.mkdir(parents=True, exist_ok=True)
    grid, band = scene.grid(0.05, (0.02, 1.4)), navigation_grid(scene)
    ny, nx = grid.shape
    k = max(1, int(round(480 / max(nx, ny))))  # pixels per cell: the longer side about 480 px
    top = 14  # the title line
    img = np.full((ny, nx, 3), 255, np.uint8)
    img[band.occupied] = 200
    img[grid.occupied] = 40
    im = Image.new("RGB", (nx * k, ny * k + top), "white")
    im.paste(Image.fromarray(img[::-1]).resize((nx * k, ny * k), Image.NEAREST), (0, top))
    draw = ImageDraw.Draw(im)
    x0, y0 = grid.origin
    res = grid.resolution

    def px(xy: np.ndarray) -> list[tuple[float, float]]:
        xy = np.atleast_2d(np.asarray(xy, float))[:, :2]
        return [(float((x - x0) / res * k), float(top + ny * k - (y - y0) / res * k)) for x, y in xy]

    for line, colour, width in ((ep.path, (44, 160, 44), 1), (poses, (31, 119, 180), 2), (est_xy, (255, 127, 14), 1)):
        if len(line) > 1:
            draw.line(px(line), fill=colour, width=width)

    def mark(xy: Any, r: float, colour: tuple[int, int, int], outline: bool = False) -> None:
        (u, v), = px(xy)
        box = (u - r, v - r, u + r, v + r)
        if outline:
            draw.ellipse(box, outline=colour)
        else:
            draw.ellipse(box, fill=colour)

    mark(ep.start, 4, (44, 160, 44))
    mark(ep.goal, 5, (214, 39, 40))
    mark(ep.goal, 1.0 / res * k, (214, 39, 40), outline=True)  # the 1 m success radius
    if row.get("stop_x") is not None:  # where the robot stopped (the success rule judges there)
        (u, v), = px([row["stop_x"], row["stop_y"]])
        draw.line([(u - 4, v - 4), (u + 4, v + 4)], fill="black", width=2)
        draw.line([(u - 4, v + 4), (u + 4, v - 4)], fill="black", width=2)
    stop = f", stop {row['stop_reason']}" if row.get("stop_x") is not None else ""
    draw.text((2, 1), f"{row['planner']} / {row['localizer']} / {row['family']} s{row['scene']} p{row['pair']}: "
              f"{row['outcome']}{stop}, SPL {row['spl']:.2f}, NE {row['ne_m']:.2f} m, path {row['path_length_m']:.1f}"
              f" m (shortest to the region {row.get('shortest_m', float('nan')):.1f})", fill="black")
    im.save(path)


def write_gif(scene: Any, ep: Any, frames: list[dict[str, Any]], path: Path, title: str = "") -> None:
    """An animated GIF (pillow): RGB | depth (turbo) | top-down map with the path so far and the current plan."""
    from matplotlib import colormaps
    from PIL import Image, ImageDraw

    grid = scene.grid(0.05, (0.02, 1.4))
    ny, nx = grid.shape
    H = 240
    scale = H / ny
    W = max(int(round(nx * scale)), 1)
    base = np.full((ny, nx, 3), 255, np.uint8)
    base[grid.occupied] = 40
    base_img = Image.fromarray(base[::-1]).resize((W, H), Image.NEAREST)
    x0, y0 = grid.origin

    def px(xy: np.ndarray) -> list[tuple[float, float]]:
        xy = np.atleast_2d(xy)
        return [(float((x - x0) * (W / (nx * grid.resolution))), float(H - (y - y0) * scale / grid.resolution))
                for x, y in xy]

    dmax = 6.0
    turbo = colormaps["turbo"]
    out = []
    trail: list[np.ndarray] = []
    for f in frames:
        rgb = Image.fromarray(np.asarray(f["rgb"])).resize((320, 240), Image.NEAREST)
        d = np.asarray(f["depth"])
        dc = (turbo(np.clip(d / dmax, 0, 1))[..., :3] * 255).astype(np.uint8)
        dc[d <= 0] = 0
        dimg = Image.fromarray(dc).resize((320, 240), Image.NEAREST)
        m = base_img.copy().convert("RGB")
        dr = ImageDraw.Draw(m)
        trail.append(f["pose"][:2])
        if len(trail) > 1:
            dr.line(px(np.array(trail)), fill=(30, 90, 220), width=2)
        if len(f["plan"]) > 1:
            dr.line(px(f["plan"]), fill=(240, 140, 0), width=2)
        gx, gy = px(ep.goal[:2])[0]
        dr.ellipse([gx - 4, gy - 4, gx + 4, gy + 4], fill=(220, 30, 30))
        rx, ry = px(f["pose"][:2])[0]
        dr.ellipse([rx - 3, ry - 3, rx + 3, ry + 3], fill=(30, 160, 30))
        canvas = Image.new("RGB", (640 + W + 8, 240 + 16), (20, 20, 20))
        canvas.paste(rgb, (0, 16))
        canvas.paste(dimg, (322, 16))
        canvas.paste(m, (648, 16))
        ImageDraw.Draw(canvas).text((4, 2), f"{title}  [{f['status']}]", fill=(255, 255, 255))
        out.append(canvas.convert("P", palette=Image.ADAPTIVE))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.gif")
    out[0].save(tmp, save_all=True, append_images=out[1:], duration=300, loop=0)
    tmp.replace(path)


def plot_drift_sweep(rows: list[dict[str, Any]], path: Path) -> Path | None:
    """Success rate against drift strength (percent per metre), one line per planner (and family)."""
    pts = [r for r in rows if r.get("drift_pct") is not None]
    if not pts:
        return None
    flat = [r for r in rows if r.get("localizer") == NO_LOCALIZER]
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.8, 3.6), dpi=120)
    planners_ = sorted({r["planner"] for r in pts} | {r["planner"] for r in flat})
    fams = sorted({r["family"] for r in pts})
    styles = {"home": "-o", "commercial": "--s"}
    x_range = (min(r["drift_pct"] for r in pts), max(r["drift_pct"] for r in pts))
    for k, p in enumerate(planners_):
        for fam in fams:  # an end-to-end planner reads no localizer: one result, flat across the sweep
            r = next((r for r in flat if r["planner"] == p and r["family"] == fam), None)
            if r is None:
                continue
            ls = "-" if fam == "home" else "--"
            ax.hlines(100 * r["sr"], *x_range, colors=f"C{k}", linestyles=ls, lw=1.3,
                      label=f"{p} ({fam}, no localizer)")
            ax.fill_between(x_range, 100 * r["sr_lo"], 100 * r["sr_hi"], color=f"C{k}", alpha=0.08, lw=0)
        color = f"C{k}"
        for fam in fams:
            rs = sorted((r for r in pts if r["planner"] == p and r["family"] == fam), key=lambda r: r["drift_pct"])
            if not rs:
                continue
            x = [r["drift_pct"] for r in rs]
            y = [100 * r["sr"] for r in rs]
            lo = [100 * (r["sr"] - r["sr_lo"]) for r in rs]
            hi = [100 * (r["sr_hi"] - r["sr"]) for r in rs]
            ax.errorbar(x, y, yerr=[lo, hi], fmt=styles.get(fam, "-^"), color=color, capsize=2, lw=1.3,
                        label=f"{p} ({fam})")
    ax.set_xlabel("drift strength (% per metre, random walk)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    rules = sorted({str(r["success_rule"]) for r in rows if r.get("success_rule")})
    ax.set_title("Success against localization drift" + (f" (success rule: {', '.join(rules)})" if rules else ""),
                 fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
