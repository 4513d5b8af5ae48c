"""The scene families' generators: the home apartment and the four commercial layouts (office, supermarket,
hospital, library), each drawing its walls and furniture with a :class:`~logogeo.sim.scene_builder.SceneBuilder`.
:func:`build` runs one and returns the parts of a :class:`logogeo.sim.scene.Scene` (see that module for the
families and the texturing).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from logogeo.sim.scene_builder import SceneBuilder
from logogeo.sim.scene_types import FAMILIES, LAYOUTS, Material, SceneOptions, rounded

__all__ = ["build"]


_HOME_PIECES: list[tuple[str, str, tuple[tuple[float, float], ...], float, bool]] = [
    # name, kind, ranges of the full sizes (l, w, h) or (diameter, h), weight, against a wall
    ("bed", "box", ((1.9, 2.1), (0.9, 1.7), (0.45, 0.6)), 1.0, True),
    ("sofa", "box", ((1.6, 2.3), (0.8, 1.0), (0.7, 0.9)), 1.0, True),
    ("wardrobe", "box", ((0.9, 1.8), (0.55, 0.65), (1.8, 2.2)), 1.0, True),
    ("shelf", "box", ((0.6, 1.2), (0.3, 0.45), (1.0, 2.0)), 1.5, True),
    ("cabinet", "box", ((0.5, 1.2), (0.4, 0.6), (0.6, 1.0)), 1.5, True),
    ("table", "box", ((0.8, 1.6), (0.6, 0.9), (0.7, 0.78)), 1.2, False),
    ("chair", "box", ((0.4, 0.5), (0.4, 0.5), (0.8, 1.0)), 2.0, False),
    ("box", "box", ((0.3, 0.6), (0.3, 0.5), (0.25, 0.6)), 1.5, False),
    ("round_table", "cylinder", ((0.6, 1.1), (0.7, 0.78)), 0.8, False),
    ("plant", "cylinder", ((0.25, 0.5), (0.4, 1.3)), 1.2, False),
    ("bin", "cylinder", ((0.25, 0.4), (0.3, 0.6)), 0.8, False),
]


def _sample_piece(rng: np.random.Generator, pieces: list[Any]) -> tuple[str, tuple[float, ...], bool]:
    w = np.array([p[3] for p in pieces])
    name, kind, ranges, _, wall = pieces[int(rng.choice(len(pieces), p=w / w.sum()))]
    dims = [rng.uniform(lo, hi) for lo, hi in ranges]
    if kind == "box":
        size: tuple[float, ...] = (dims[0] / 2, dims[1] / 2, dims[2] / 2)
    else:
        size = (dims[0] / 2, dims[1] / 2)
    return kind, size, wall and rng.random() < 0.85


def _home(rng: np.random.Generator, opts: SceneOptions) -> SceneBuilder:
    W, D = rng.uniform(8.0, 13.0), rng.uniform(6.0, 10.0)
    b = SceneBuilder(rng, opts, (0.0, 0.0, rounded(W), rounded(D)), rounded(rng.uniform(2.5, 2.9)))
    b.outer_walls()
    t = 0.12
    # binary space partition into rooms; doors: (orientation, coordinate, lo, hi) in world units
    doors: list[tuple[str, float, float, float]] = []
    rooms: list[tuple[float, float, float, float]] = []

    def near_door(orient: str, coord: float, lo: float, hi: float, at: float) -> bool:
        for o, c, dlo, dhi in doors:
            if o == orient and abs(c - coord) < 1e-6 and dlo - 0.45 < at < dhi + 0.45:
                return True
        return False

    def split(rect: tuple[float, float, float, float], depth: int) -> None:
        x0, y0, x1, y1 = rect
        w, h = x1 - x0, y1 - y0
        if depth >= 3 or w * h < 14.0 or max(w, h) < 5.0 or (depth >= 1 and rng.random() < 0.2):
            rooms.append(rect)
            return
        vertical = w >= h  # a wall along y at x = c
        lo_, hi_ = (x0, x1) if vertical else (y0, y1)
        for _ in range(20):
            c = rng.uniform(lo_ + 0.38 * (hi_ - lo_), lo_ + 0.62 * (hi_ - lo_))
            if min(c - lo_, hi_ - c) < 2.2:
                continue
            if vertical and (near_door("h", y0, x0, x1, c) or near_door("h", y1, x0, x1, c)):
                continue
            if not vertical and (near_door("v", x0, y0, y1, c) or near_door("v", x1, y0, y1, c)):
                continue
            break
        else:
            rooms.append(rect)
            return
        c = rounded(c)
        span = (y1 - y0) if vertical else (x1 - x0)
        dw = rng.uniform(0.85, 1.05)
        dlo = rng.uniform(0.35, span - dw - 0.35)
        if vertical:
            b.wall((c, y0), (c, y1), [(dlo, dlo + dw)], t=t)
            doors.append(("v", c, y0 + dlo, y0 + dlo + dw))
            split((x0, y0, c, y1), depth + 1)
            split((c, y0, x1, y1), depth + 1)
        else:
            b.wall((x0, c), (x1, c), [(dlo, dlo + dw)], t=t)
            doors.append(("h", c, x0 + dlo, x0 + dlo + dw))
            split((x0, y0, x1, c), depth + 1)
            split((x0, c, x1, y1), depth + 1)

    split(b.bounds, 0)
    for x0, y0, x1, y1 in rooms:
        inner = (x0 + t / 2, y0 + t / 2, x1 - t / 2, y1 - t / 2)
        area = (inner[2] - inner[0]) * (inner[3] - inner[1])
        n = int(round(area / rng.uniform(2.2, 3.5) * opts.clutter))
        for _ in range(n):
            kind, size, wall = _sample_piece(rng, _HOME_PIECES)
            b.place(kind, size, inner, against_wall=wall, pad=float(rng.uniform(0.05, 0.3)))
    return b


def _pillars(b: SceneBuilder, spacing: float, margin: float = 2.0, p: float = 1.0) -> None:
    rng = b.rng
    x0, y0, x1, y1 = b.bounds
    round_ = rng.random() < 0.5
    r = rng.uniform(0.2, 0.35)
    for x in np.arange(x0 + margin, x1 - margin + 1e-6, spacing):
        for y in np.arange(y0 + margin, y1 - margin + 1e-6, spacing):
            if rng.random() > p or not b.fits("cylinder", (x, y), (r + 0.3, 1.0), 0.0, 0.0):
                continue
            if round_:
                b.add("cylinder", (x, y, b.height / 2), (r, b.height / 2), 0.0, "pillar", block=0.6)
            else:
                b.add("box", (x, y, b.height / 2), (r, r, b.height / 2), 0.0, "pillar", block=0.6)


def _office(b: SceneBuilder) -> None:
    rng = b.rng
    x0, y0, x1, y1 = b.bounds
    # a meeting room in a corner, with a table
    mw, md = rng.uniform(4.0, 6.0), rng.uniform(3.5, 5.0)
    wx, wy = x1 - mw, y1 - md
    d1, d2 = rng.uniform(0.4, mw - 1.5), rng.uniform(0.4, md - 1.5)
    b.wall((wx, wy), (x1, wy), [(d1, d1 + 1.1)], t=0.1)
    b.wall((wx, wy), (wx, y1), [(d2, d2 + 1.1)], t=0.1)
    b.place("box", (rng.uniform(1.0, 1.4), rng.uniform(0.5, 0.7), 0.38), (wx + 0.1, wy + 0.1, x1, y1), yaw=0.0,
            pad=0.6)
    _pillars(b, rng.uniform(5.0, 7.0), p=0.8)
    # desk clusters
    dx, dy = rng.uniform(3.2, 4.2), rng.uniform(3.0, 3.8)
    for cx in np.arange(x0 + 2.5, x1 - 2.0, dx):
        for cy in np.arange(y0 + 2.5, y1 - 2.0, dy):
            if rng.random() < 0.2:
                continue
            yaw = float(rng.choice([0.0, math.pi / 2])) + rng.normal(0, 0.08)
            hx, hy = rng.uniform(0.6, 0.8), rng.uniform(0.3, 0.4)
            c, s = math.cos(yaw), math.sin(yaw)
            for side in (-1, 1):
                px, py = cx - s * side * hy * 1.02, cy + c * side * hy * 1.02
                if b.fits("box", (px, py), (hx * 2, hy, 0.375), yaw, 0.0):
                    b.add("box", (px, py, 0.375), (hx * 2, hy, 0.375), yaw, block=0.0)
            for side in (-1, 1):  # chairs in front of the desks
                for k in (-1, 1):
                    px = cx - s * side * hy * 2.9 + c * k * hx
                    py = cy + c * side * hy * 2.9 + s * k * hx
                    if rng.random() < 0.7 and b.fits("cylinder", (px, py), (0.28, 0.45), 0.0, 0.05):
                        b.add("cylinder", (px, py, 0.45), (0.28, 0.45), block=0.05)
    # cabinets and plants along the walls
    for _ in range(int(8 * b.opts.clutter)):
        b.place("box", (rng.uniform(0.4, 0.9), rng.uniform(0.22, 0.3), rng.uniform(0.5, 1.0)),
                (x0, y0, x1, y1), against_wall=True, pad=0.3)
    for _ in range(int(6 * b.opts.clutter)):
        b.place("cylinder", (rng.uniform(0.15, 0.3), rng.uniform(0.3, 0.7)), (x0, y0, x1, y1), pad=0.4)


def _supermarket(b: SceneBuilder) -> None:
    rng = b.rng
    x0, y0, x1, y1 = b.bounds
    depth = rng.uniform(0.8, 1.2)
    aisle = rng.uniform(1.7, 2.6)
    h = rng.uniform(1.4, 2.1)
    xa, xb = x0 + rng.uniform(3.0, 4.0), x1 - rng.uniform(2.5, 3.5)
    y = y0 + rng.uniform(2.5, 3.2)
    while y + depth < y1 - 2.5:
        x = xa
        while x < xb - 2.0:
            L = min(rng.uniform(4.0, 8.0), xb - x)
            b.add("box", (x + L / 2, y + depth / 2, h / 2), (L / 2, depth / 2, h / 2), 0.0, block=0.0)
            x += L + rng.uniform(1.8, 2.6)
        y += depth + aisle
    # checkout counters near the entrance side
    for k in range(int(rng.integers(2, 5))):
        cy = y0 + 1.5 + k * rng.uniform(2.0, 2.6)
        if cy + 1.0 < y1 - 1.0 and b.fits("box", (x0 + 1.3, cy), (0.9, 0.35, 0.45), math.pi / 2, 0.05):
            b.add("box", (x0 + 1.3, cy, 0.45), (0.9, 0.35, 0.45), math.pi / 2, block=0.1)
    # wall shelves, pallets and bins in the aisles
    for _ in range(int(8 * b.opts.clutter)):
        b.place("box", (rng.uniform(1.0, 2.5), rng.uniform(0.3, 0.45), rng.uniform(0.8, 1.1)), (x0, y0, x1, y1),
                against_wall=True, pad=0.3)
    for _ in range(int(8 * b.opts.clutter)):
        if rng.random() < 0.5:
            b.place("box", (rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.6)),
                    (x0, y0, x1, y1), pad=0.7)
        else:
            b.place("cylinder", (rng.uniform(0.2, 0.35), rng.uniform(0.3, 0.6)), (x0, y0, x1, y1), pad=0.7)


def _hospital(b: SceneBuilder) -> None:
    rng = b.rng
    x0, y0, x1, y1 = b.bounds
    cw = rng.uniform(2.2, 3.0)
    ym = (y0 + y1) / 2 + rng.uniform(-1.0, 1.0)
    ya, yb = ym - cw / 2, ym + cw / 2
    t = 0.12
    # room boundaries along x
    xs = [x0]
    while xs[-1] < x1 - 4.5:
        xs.append(xs[-1] + rng.uniform(3.5, 5.0))
    xs[-1] = x1
    for lower in (True, False):
        ywall = ya if lower else yb
        doors_ = []
        for k in range(len(xs) - 1):
            if rng.random() < 0.9:
                lo = rng.uniform(0.3, xs[k + 1] - xs[k] - 1.5) + (xs[k] - x0)
                doors_.append((lo, lo + rng.uniform(1.0, 1.25)))
        b.wall((x0, ywall), (x1, ywall), doors_, t=t)
        for k in range(1, len(xs) - 1):
            if lower:
                b.wall((xs[k], y0), (xs[k], ya - t / 2), [], t=t)
            else:
                b.wall((xs[k], yb + t / 2), (xs[k], y1), [], t=t)
        for k in range(len(xs) - 1):  # beds against the back wall, a cabinet, a chair
            ry0, ry1 = (y0, ya - t / 2) if lower else (yb + t / 2, y1)
            room = (xs[k] + t / 2, ry0, xs[k + 1] - t / 2, ry1)
            n_beds = int(rng.integers(1, 3))
            for j in range(n_beds):
                bx = room[0] + (j + 0.5) * (room[2] - room[0]) / n_beds
                by = (room[1] + 1.05) if lower else (room[3] - 1.05)
                if b.fits("box", (bx, by), (1.0, 0.47, 0.3), math.pi / 2, 0.05):
                    b.add("box", (bx, by, 0.3), (1.0, 0.47, 0.3), math.pi / 2 + rng.normal(0, 0.05), block=0.2)
            for _ in range(int(rng.integers(1, 4) * b.opts.clutter)):
                kind, size, wall = _sample_piece(rng, _HOME_PIECES[3:])
                b.place(kind, size, room, against_wall=wall, pad=0.2)
    # carts and benches in the corridor, leaving room to pass
    for _ in range(int(5 * b.opts.clutter)):
        b.place("box", (rng.uniform(0.35, 0.6), rng.uniform(0.25, 0.35), rng.uniform(0.45, 0.55)),
                (x0 + 0.5, ya + t, x1 - 0.5, yb - t), against_wall=True, pad=1.3)


def _library(b: SceneBuilder) -> None:
    rng = b.rng
    x0, y0, x1, y1 = b.bounds
    _pillars(b, rng.uniform(6.0, 8.0), p=0.7)
    xm = x0 + (x1 - x0) * rng.uniform(0.45, 0.6)
    depth = rng.uniform(0.35, 0.5)
    gap = rng.uniform(1.3, 2.0)
    h = rng.uniform(1.7, 2.3)
    x = x0 + 1.6
    while x + depth < xm:  # bookshelf rows along y, with a cross aisle
        ycut = y0 + (y1 - y0) * rng.uniform(0.4, 0.6)
        for ya, yb in ((y0 + 1.6, ycut - 0.9), (ycut + 0.9, y1 - 1.6)):
            if yb - ya > 1.0 and b.fits("box", (x + depth / 2, (ya + yb) / 2), ((yb - ya) / 2, depth / 2, h / 2),
                                        math.pi / 2, 0.0):
                b.add("box", (x + depth / 2, (ya + yb) / 2, h / 2), ((yb - ya) / 2, depth / 2, h / 2), math.pi / 2,
                      block=0.0)
        x += depth + gap
    region = (xm + 0.8, y0 + 0.5, x1 - 0.5, y1 - 0.5)
    for _ in range(int(7 * b.opts.clutter)):
        t = b.place("box", (rng.uniform(0.8, 1.2), rng.uniform(0.4, 0.6), 0.375), region, pad=1.0,
                    yaw=float(rng.choice([0.0, math.pi / 2])) + rng.normal(0, 0.1))
        if t is None:
            continue
        for _ in range(4):  # chairs around the table
            b.place("cylinder", (0.25, 0.45), (t.pos[0] - 1.6, t.pos[1] - 1.6, t.pos[0] + 1.6, t.pos[1] + 1.6),
                    pad=0.1, tries=6)
    for _ in range(int(4 * b.opts.clutter)):
        b.place("cylinder", (rng.uniform(0.4, 0.6), 0.375), region, pad=0.9)
    for _ in range(int(6 * b.opts.clutter)):
        b.place("box", (rng.uniform(0.8, 1.6), rng.uniform(0.2, 0.3), rng.uniform(1.0, 2.0)), (x0, y0, x1, y1),
                against_wall=True, pad=0.4)


def _commercial(rng: np.random.Generator, opts: SceneOptions) -> tuple[SceneBuilder, str]:
    layout = opts.layout or str(rng.choice(LAYOUTS["commercial"]))
    if layout not in LAYOUTS["commercial"]:
        raise ValueError(f"unknown commercial layout {layout!r}; expected one of {LAYOUTS['commercial']}")
    W, D = rng.uniform(16.0, 28.0), rng.uniform(12.0, 20.0)
    b = SceneBuilder(rng, opts, (0.0, 0.0, rounded(W), rounded(D)), rounded(rng.uniform(3.0, 4.0)))
    b.outer_walls()
    {"office": _office, "supermarket": _supermarket, "hospital": _hospital, "library": _library}[layout](b)
    return b, layout


def build(family: str, seed: int, opts: SceneOptions) -> dict[str, Any]:
    """The generated parts of scene ``(family, seed, opts)``: ``layout``, ``bounds``, ``height``, ``primitives``,
    ``textures``, ``materials`` (the floor's and the ceiling's last) and ``lights``, the fields of a
    :class:`logogeo.sim.scene.Scene` (``family`` must be one of :data:`FAMILIES`)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), FAMILIES.index(family)]))
    if family == "home":
        b, lay = _home(rng, opts), "apartment"
    else:
        b, lay = _commercial(rng, opts)
    x0, y0, x1, y1 = b.bounds
    tile_f = rng.uniform(0.5, 1.0)
    b.materials.append(Material(0, (1.0, 1.0, 1.0, 1.0), (rounded((x1 - x0 + 2) / tile_f),
                                                          rounded((y1 - y0 + 2) / tile_f))))
    b.materials.append(Material(1, (1.0, 1.0, 1.0, 1.0), (rounded((x1 - x0 + 2) / 1.5), rounded((y1 - y0 + 2) / 1.5))))
    lights = []
    for _ in range(2):
        d = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -1.0])
        lights.append(((rounded((x0 + x1) / 2), rounded((y0 + y1) / 2), rounded(b.height - 0.05)),
                       tuple(rounded(v) for v in d)))
    return {"layout": lay, "bounds": b.bounds, "height": b.height, "primitives": b.prims, "textures": b.textures,
            "materials": b.materials, "lights": lights}
