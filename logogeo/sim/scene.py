"""Seeded procedural scenes: home (rooms, doors, clutter) and commercial (halls, aisles, desks).

A :class:`Scene` is a list of :class:`Primitive` boxes and cylinders, a floor, a ceiling, a texture
palette and one material per geom. Its MJCF text is a pure function of ``(family, seed, options)``:
the same arguments give byte-identical MJCF (every number is rounded to 0.1 mm / 1e-4 rad before it
is used, so the occupancy grid and the MJCF see the same geometry). This module needs numpy only;
:mod:`logogeo.sim.world` compiles the MJCF with MuJoCo.

Families (after the LoGoPlanner data pipeline):

- ``home``: an apartment of 8-13 m by 6-10 m split into rooms (binary space partition) by walls with
  door gaps (0.85-1.05 m) and lintels, furniture (beds, sofas, tables, chairs, wardrobes, shelves,
  round tables, plants, boxes) against walls and free-standing, random sizes and yaws: narrow passages.
- ``commercial``: a hall of 16-28 m by 12-20 m laid out as an office (desk clusters, meeting room),
  a supermarket (shelf aisles with cross aisles, checkouts), a hospital (corridor with wards and beds)
  or a library (bookshelf rows, reading tables); pillars.

Texturing: every surface carries a MuJoCo builtin 2D texture (checker, gradient or flat) with random
marks; each geom has its own material with ``texuniform="false"`` and ``texrepeat`` set from its
face size (boxes are stored with their long horizontal side along the local x axis so that the two
big faces tile evenly). ``low_texture=True`` gives flat, unmarked, pale textures: a hard case for
photometric odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from logogeo.sim.grid import OccupancyGrid, footprint_mask
from logogeo.sim.primitive import _Q, Primitive, _r

__all__ = [
    "FAMILIES",
    "LAYOUTS",
    "Primitive",
    "Texture",
    "Material",
    "SceneOptions",
    "Scene",
    "make_scene",
]

FAMILIES = ("home", "commercial")
LAYOUTS = {"home": ("apartment",), "commercial": ("office", "supermarket", "hospital", "library")}

def _num(x: float) -> str:
    s = f"{_r(x):.{_Q}f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def _fmt(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


@dataclass(frozen=True)
class Texture:
    """A MuJoCo builtin 2D texture (``builtin`` in checker, gradient, flat) with optional random marks."""

    builtin: str
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    mark: str = "random"
    random: float = 0.05
    markrgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: int = 64


@dataclass(frozen=True)
class Material:
    """One geom's material: a texture, a tint and the texture repeat over the geom."""

    texture: int
    rgba: tuple[float, float, float, float]
    texrepeat: tuple[float, float]


@dataclass(frozen=True)
class SceneOptions:
    """Options of the scene generators.

    Attributes:
        low_texture: flat, unmarked, pale textures (a hard case for photometric odometry).
        layout: commercial layout (``office``, ``supermarket``, ``hospital``, ``library``); None draws one.
        clutter: scales the number of furniture pieces (1 = default).
    """

    low_texture: bool = False
    layout: str | None = None
    clutter: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (for a sequence's sidecar)."""
        return {"low_texture": self.low_texture, "layout": self.layout, "clutter": self.clutter}


@dataclass(eq=False)
class Scene:
    """A generated scene: geometry, textures and the MJCF text.

    Attributes:
        family: ``"home"`` or ``"commercial"``.
        seed: the generator seed.
        options: the generator options.
        layout: the drawn layout (``apartment``, ``office``...).
        bounds: ``(xmin, ymin, xmax, ymax)`` of the walled area, metres.
        height: ceiling height, metres.
        primitives: static boxes and cylinders (walls, furniture, pillars).
        textures, materials: the palette; ``materials[-2]`` is the floor's, ``materials[-1]`` the ceiling's.
        lights: ``(pos (3,), dir (3,))`` of directional lights.
    """

    family: str
    seed: int
    options: SceneOptions
    layout: str
    bounds: tuple[float, float, float, float]
    height: float
    primitives: list[Primitive]
    textures: list[Texture]
    materials: list[Material]
    lights: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = field(default_factory=list)

    @cached_property
    def mjcf(self) -> str:
        """The scene's MJCF (environment only; :class:`logogeo.sim.World` adds the robot)."""
        return _to_mjcf(self)

    def grid(self, resolution: float = 0.05, z_band: tuple[float, float] = (0.02, 1.4)) -> OccupancyGrid:
        """The footprint occupancy grid of the primitives reaching into the height band ``z_band``.

        The default band (2 cm to 1.4 m) is the height of the default robot cylinder
        (:class:`logogeo.sim.RobotSpec`); lintels above doors do not block the way.
        """
        key = (resolution, z_band)
        cache = self.__dict__.setdefault("_grids", {})
        if key not in cache:
            xmin, ymin, xmax, ymax = self.bounds
            pad = 0.3
            cache[key] = OccupancyGrid.from_primitives(
                self.primitives, (xmin - pad, ymin - pad, xmax + pad, ymax + pad), resolution, z_band
            )
        return cache[key]

    def describe(self) -> dict[str, Any]:
        """JSON-friendly description: enough to regenerate the scene with :func:`make_scene`."""
        return {
            "family": self.family,
            "seed": self.seed,
            "layout": self.layout,
            "options": self.options.to_dict(),
            "bounds": list(self.bounds),
            "height": self.height,
            "n_geoms": len(self.primitives),
        }


# ============================================================================ generators
class _Builder:
    """Mutable state of one generator run: primitives, palette, placement mask."""

    def __init__(self, rng: np.random.Generator, opts: SceneOptions, bounds: tuple[float, float, float, float],
                 height: float) -> None:
        self.rng = rng
        self.opts = opts
        self.bounds = bounds
        self.height = height
        self.prims: list[Primitive] = []
        self.materials: list[Material] = []
        self.textures: list[Texture] = []
        self.res = 0.1
        xmin, ymin, xmax, ymax = bounds
        self.xs = xmin + (np.arange(int(math.ceil((xmax - xmin) / self.res))) + 0.5) * self.res
        self.ys = ymin + (np.arange(int(math.ceil((ymax - ymin) / self.res))) + 0.5) * self.res
        self.blocked = np.zeros((len(self.ys), len(self.xs)), dtype=bool)
        self._make_palette()

    # ---------------------------------------------------------------- palette
    def _color(self, lo: float = 0.15, hi: float = 0.95) -> tuple[float, float, float]:
        return tuple(_r(c) for c in self.rng.uniform(lo, hi, 3))  # type: ignore[return-value]

    def _hsv(self, h: float, sat: float, val: float) -> tuple[float, float, float]:
        import colorsys

        return tuple(_r(c) for c in colorsys.hsv_to_rgb(h % 1.0, min(max(sat, 0.0), 1.0),
                                                        min(max(val, 0.0), 1.0)))  # type: ignore[return-value]

    def _make_palette(self) -> None:
        """12 textures: 0 floor, 1 ceiling, 2-4 walls, 5-11 furniture; muted colours, contrast for tracking."""
        rng = self.rng
        low = self.opts.low_texture
        kinds = ["checker", "gradient", "checker", "gradient", "checker"]
        for k in range(12):
            h = rng.random()
            sat = rng.uniform(0.1, 0.55) if k >= 5 else rng.uniform(0.05, 0.35)
            val = rng.uniform(0.45, 0.85)
            if low:
                c = self._hsv(h, sat * 0.5, rng.uniform(0.6, 0.85))
                tex = Texture("flat", c, c, mark="none", random=0.0, size=16)
            else:
                builtin = kinds[k % len(kinds)] if k > 1 else ("checker" if k == 0 else "gradient")
                c1 = self._hsv(h, sat, val)
                c2 = self._hsv(h + rng.normal(0.0, 0.06), sat * rng.uniform(0.6, 1.3),
                               val + rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.35))
                mark = self._hsv(h + 0.5, rng.uniform(0.0, 0.4), rng.choice([0.1, 0.95]))
                tex = Texture(builtin, c1, c2, mark="random", random=_r(rng.uniform(0.04, 0.12)),
                              markrgb=mark, size=int(rng.choice([64, 96, 128])))
            self.textures.append(tex)

    def material(self, tex: int, face: tuple[float, float]) -> int:
        """Add a material for a geom with the given face size; return its index."""
        rng = self.rng
        tile = _r(rng.uniform(0.5, 1.2))
        tint = tuple(_r(c) for c in rng.uniform(0.75, 1.0, 3)) + (1.0,)
        rep = (_r(max(face[0] / tile, 0.25)), _r(max(face[1] / tile, 0.25)))
        self.materials.append(Material(tex, tint, rep))  # type: ignore[arg-type]
        return len(self.materials) - 1

    # ---------------------------------------------------------------- primitives
    def add(self, kind: str, pos: tuple[float, float, float], size: tuple[float, ...], yaw: float = 0.0,
            role: str = "furniture", tex: int | None = None, block: float | None = 0.0) -> Primitive:
        """Add a primitive with its own material; mark its footprint (grown by ``block``) in the placement mask."""
        if tex is None:
            tex = int(self.rng.integers(5, 12)) if role in ("furniture", "pillar") else int(self.rng.integers(2, 5))
        proto = Primitive(kind, pos, size, yaw, 0, role)
        mat = self.material(tex, proto.face_size())
        p = Primitive(kind, pos, size, yaw, mat, role)
        self.prims.append(p)
        if block is not None:
            self._mark(p, block)
        return p

    def _window(self, p: Primitive, pad: float) -> tuple[slice, slice]:
        r = p.footprint_radius() + pad + self.res
        x0, y0 = self.xs[0] - self.res / 2, self.ys[0] - self.res / 2
        i0 = max(int((p.pos[0] - r - x0) / self.res), 0)
        i1 = min(int((p.pos[0] + r - x0) / self.res) + 1, len(self.xs))
        j0 = max(int((p.pos[1] - r - y0) / self.res), 0)
        j1 = min(int((p.pos[1] + r - y0) / self.res) + 1, len(self.ys))
        return slice(j0, max(j1, j0)), slice(i0, max(i1, i0))

    def _mark(self, p: Primitive, pad: float) -> None:
        sy, sx = self._window(p, pad)
        self.blocked[sy, sx] |= footprint_mask(p, self.xs[sx], self.ys[sy], pad)

    def fits(self, kind: str, pos: tuple[float, float], size: tuple[float, ...], yaw: float, pad: float) -> bool:
        """Whether a footprint (grown by ``pad``) lies inside the bounds and off the placement mask."""
        p = Primitive(kind, (pos[0], pos[1], 0.0), size, yaw)
        xmin, ymin, xmax, ymax = self.bounds
        r = p.footprint_radius()
        if kind == "box":
            c, s = abs(math.cos(p.yaw)), abs(math.sin(p.yaw))
            ex = c * p.size[0] + s * p.size[1]
            ey = s * p.size[0] + c * p.size[1]
        else:
            ex = ey = r
        if pos[0] - ex < xmin or pos[0] + ex > xmax or pos[1] - ey < ymin or pos[1] + ey > ymax:
            return False
        sy, sx = self._window(p, pad)
        return not (footprint_mask(p, self.xs[sx], self.ys[sy], pad) & self.blocked[sy, sx]).any()

    def keepout(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Forbid furniture in an axis-aligned rectangle (door approaches, aisles)."""
        mx = (self.xs >= x0) & (self.xs <= x1)
        my = (self.ys >= y0) & (self.ys <= y1)
        self.blocked |= my[:, None] & mx[None, :]

    # ---------------------------------------------------------------- walls
    def wall(self, a: tuple[float, float], b: tuple[float, float], doors: list[tuple[float, float]] = (),
             t: float = 0.12, tex: int | None = None, lintel: bool = True) -> None:
        """An axis-aligned wall from ``a`` to ``b`` with door gaps ``[(lo, hi)]`` (distances along the wall
        from ``a``)."""
        ax, ay = a
        bx, by = b
        L = math.hypot(bx - ax, by - ay)
        ux, uy = (bx - ax) / L, (by - ay) / L
        yaw = math.atan2(uy, ux)
        if tex is None:
            tex = int(self.rng.integers(2, 5))
        H = self.height
        cuts = [0.0]
        for lo, hi in sorted(doors):
            cuts += [lo, hi]
        cuts.append(L)
        for k in range(0, len(cuts), 2):
            s0, s1 = cuts[k], cuts[k + 1]
            if s1 - s0 < 0.02:
                continue
            m = 0.5 * (s0 + s1)
            self.add("box", (ax + ux * m, ay + uy * m, H / 2), ((s1 - s0) / 2, t / 2, H / 2), yaw, "wall", tex)
        for lo, hi in doors:
            m = 0.5 * (lo + hi)
            cx, cy = ax + ux * m, ay + uy * m
            top = 2.05
            if lintel and H - top > 0.05:
                self.add("box", (cx, cy, (H + top) / 2), ((hi - lo) / 2, t / 2, (H - top) / 2), yaw, "lintel", tex,
                         block=None)
            # keep the door approaches clear of furniture
            d = 0.9
            nx, ny = -uy, ux
            pts = np.array([[cx + ux * s * (hi - lo) / 2 + nx * q * d, cy + uy * s * (hi - lo) / 2 + ny * q * d]
                            for s in (-1, 1) for q in (-1, 1)])
            self.keepout(pts[:, 0].min() - 0.05, pts[:, 1].min() - 0.05, pts[:, 0].max() + 0.05,
                         pts[:, 1].max() + 0.05)

    def outer_walls(self) -> None:
        """Four walls around the bounds."""
        x0, y0, x1, y1 = self.bounds
        t = 0.2
        tex = int(self.rng.integers(2, 5))
        self.wall((x0 - t / 2, y0 - t / 2), (x1 + t / 2, y0 - t / 2), t=t, tex=tex)
        self.wall((x0 - t / 2, y1 + t / 2), (x1 + t / 2, y1 + t / 2), t=t, tex=tex)
        self.wall((x0 - t / 2, y0), (x0 - t / 2, y1), t=t, tex=tex)
        self.wall((x1 + t / 2, y0), (x1 + t / 2, y1), t=t, tex=tex)

    # ---------------------------------------------------------------- furniture
    def place(self, kind: str, size: tuple[float, ...], region: tuple[float, float, float, float],
              *, yaw: float | None = None, against_wall: bool = False, pad: float = 0.1, tries: int = 25,
              z0: float = 0.0) -> Primitive | None:
        """Try to place a piece of furniture in ``region`` (x0, y0, x1, y1); None when it does not fit."""
        rng = self.rng
        x0, y0, x1, y1 = region
        for _ in range(tries):
            if against_wall and kind == "box":
                side = int(rng.integers(4))
                hx, hy = size[0], size[1]
                jitter = rng.normal(0.0, 0.05)
                if side == 0:
                    pos = (rng.uniform(x0 + hx, x1 - hx) if x1 - x0 > 2 * hx else (x0 + x1) / 2, y0 + hy + 0.03)
                    yw = 0.0
                elif side == 1:
                    pos = (rng.uniform(x0 + hx, x1 - hx) if x1 - x0 > 2 * hx else (x0 + x1) / 2, y1 - hy - 0.03)
                    yw = math.pi
                elif side == 2:
                    pos = (x0 + hy + 0.03, rng.uniform(y0 + hx, y1 - hx) if y1 - y0 > 2 * hx else (y0 + y1) / 2)
                    yw = math.pi / 2
                else:
                    pos = (x1 - hy - 0.03, rng.uniform(y0 + hx, y1 - hx) if y1 - y0 > 2 * hx else (y0 + y1) / 2)
                    yw = -math.pi / 2
                yw += jitter
            else:
                r = size[0] if kind == "cylinder" else min(size[0], size[1])
                if x1 - x0 <= 2 * r or y1 - y0 <= 2 * r:
                    return None
                pos = (rng.uniform(x0 + r, x1 - r), rng.uniform(y0 + r, y1 - r))
                yw = rng.uniform(-math.pi, math.pi) if yaw is None else yaw
            if self.fits(kind, pos, size, yw, pad):
                hz = size[-1]
                return self.add(kind, (pos[0], pos[1], z0 + hz), size, yw, "furniture", block=pad)
        return None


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


def _home(rng: np.random.Generator, opts: SceneOptions) -> _Builder:
    W, D = rng.uniform(8.0, 13.0), rng.uniform(6.0, 10.0)
    b = _Builder(rng, opts, (0.0, 0.0, _r(W), _r(D)), _r(rng.uniform(2.5, 2.9)))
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
        c = _r(c)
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


def _pillars(b: _Builder, spacing: float, margin: float = 2.0, p: float = 1.0) -> None:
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


def _office(b: _Builder) -> None:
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


def _supermarket(b: _Builder) -> None:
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


def _hospital(b: _Builder) -> None:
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


def _library(b: _Builder) -> None:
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


def _commercial(rng: np.random.Generator, opts: SceneOptions) -> tuple[_Builder, str]:
    layout = opts.layout or str(rng.choice(LAYOUTS["commercial"]))
    if layout not in LAYOUTS["commercial"]:
        raise ValueError(f"unknown commercial layout {layout!r}; expected one of {LAYOUTS['commercial']}")
    W, D = rng.uniform(16.0, 28.0), rng.uniform(12.0, 20.0)
    b = _Builder(rng, opts, (0.0, 0.0, _r(W), _r(D)), _r(rng.uniform(3.0, 4.0)))
    b.outer_walls()
    {"office": _office, "supermarket": _supermarket, "hospital": _hospital, "library": _library}[layout](b)
    return b, layout


def make_scene(family: str = "home", seed: int = 0, *, low_texture: bool = False, layout: str | None = None,
               clutter: float = 1.0) -> Scene:
    """Generate a scene of a family from a seed (same arguments -> byte-identical :attr:`Scene.mjcf`).

    Args:
        family: ``"home"`` or ``"commercial"``.
        seed: generator seed (any non-negative int).
        low_texture: flat unmarked textures (hard case for photometric odometry).
        layout: commercial layout (``office``, ``supermarket``, ``hospital``, ``library``); None draws one.
        clutter: scales the amount of furniture.
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; expected one of {FAMILIES}")
    opts = SceneOptions(low_texture=bool(low_texture), layout=layout, clutter=float(clutter))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), FAMILIES.index(family)]))
    if family == "home":
        b, lay = _home(rng, opts), "apartment"
    else:
        b, lay = _commercial(rng, opts)
    x0, y0, x1, y1 = b.bounds
    tile_f = rng.uniform(0.5, 1.0)
    b.materials.append(Material(0, (1.0, 1.0, 1.0, 1.0), (_r((x1 - x0 + 2) / tile_f), _r((y1 - y0 + 2) / tile_f))))
    b.materials.append(Material(1, (1.0, 1.0, 1.0, 1.0), (_r((x1 - x0 + 2) / 1.5), _r((y1 - y0 + 2) / 1.5))))
    lights = []
    for _ in range(2):
        d = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), -1.0])
        lights.append((( _r((x0 + x1) / 2), _r((y0 + y1) / 2), _r(b.height - 0.05)), tuple(_r(v) for v in d)))
    return Scene(family, int(seed), opts, lay, b.bounds, b.height, b.prims, b.textures, b.materials, lights)


# ============================================================================ MJCF
def _to_mjcf(scene: Scene) -> str:
    f = _fmt
    x0, y0, x1, y1 = scene.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    out: list[str] = []
    w = out.append
    w(f'<mujoco model="logogeo_{scene.family}_{scene.seed}">')
    w('  <compiler angle="radian" autolimits="true"/>')
    w('  <option timestep="0.1" gravity="0 0 0"/>')
    w(f'  <statistic extent="1" center="{f(cx, cy, 1.0)}"/>')
    w("  <visual>")
    w('    <global offwidth="640" offheight="480"/>')
    w('    <quality offsamples="0" shadowsize="0"/>')
    w('    <map znear="0.05" zfar="50"/>')
    w('    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0 0 0"/>')
    w("  </visual>")
    w("  <asset>")
    for i, t in enumerate(scene.textures):
        mark = f' mark="{t.mark}" random="{f(t.random)}" markrgb="{f(*t.markrgb)}"' if t.mark != "none" else ""
        w(f'    <texture name="tex{i}" type="2d" builtin="{t.builtin}" rgb1="{f(*t.rgb1)}" rgb2="{f(*t.rgb2)}"'
          f' width="{t.size}" height="{t.size}"{mark}/>')
    for i, m in enumerate(scene.materials):
        w(f'    <material name="mat{i}" texture="tex{m.texture}" texuniform="false" texrepeat="{f(*m.texrepeat)}"'
          f' rgba="{f(*m.rgba)}" specular="0" shininess="0" reflectance="0"/>')
    w("  </asset>")
    w("  <worldbody>")
    for k, (p, d) in enumerate(scene.lights):
        w(f'    <light name="light{k}" type="directional" pos="{f(*p)}" dir="{f(*d)}" castshadow="false"'
          f' diffuse="0.35 0.35 0.35" specular="0 0 0"/>')
    sx, sy = (x1 - x0) / 2 + 1.0, (y1 - y0) / 2 + 1.0
    nm = len(scene.materials)
    w(f'    <geom name="floor" type="plane" pos="{f(cx, cy, 0.0)}" size="{f(sx, sy, 2.0)}" material="mat{nm - 2}"'
      f' contype="0" conaffinity="0"/>')
    w(f'    <geom name="ceiling" type="plane" pos="{f(cx, cy, scene.height)}" euler="{f(math.pi, 0.0, 0.0)}"'
      f' size="{f(sx, sy, 2.0)}" material="mat{nm - 1}" contype="0" conaffinity="0"/>')
    for i, p in enumerate(scene.primitives):
        solid = p.role != "lintel"
        col = 'contype="0" conaffinity="1"' if solid else 'contype="0" conaffinity="0"'
        yaw = f' euler="0 0 {f(p.yaw)}"' if p.yaw != 0.0 else ""
        w(f'    <geom name="{p.role}{i}" type="{p.kind}" pos="{f(*p.pos)}" size="{f(*p.size)}"{yaw}'
          f' material="mat{p.material}" {col}/>')
    w("    <!-- robot -->")
    w("  </worldbody>")
    w("</mujoco>")
    return "\n".join(out) + "\n"
