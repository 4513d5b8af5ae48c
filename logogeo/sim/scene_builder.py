"""The mutable state of one scene generator run (:mod:`logogeo.sim.families`): the texture palette, one
material per geom, the primitives, and the placement mask that keeps furniture off walls, doors and each other.
"""

from __future__ import annotations

import math

import numpy as np

from logogeo.sim.grid import footprint_mask
from logogeo.sim.scene_types import Material, Primitive, SceneOptions, Texture, rounded

__all__ = ["SceneBuilder"]


class SceneBuilder:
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
        return tuple(rounded(c) for c in self.rng.uniform(lo, hi, 3))  # type: ignore[return-value]

    def _hsv(self, h: float, sat: float, val: float) -> tuple[float, float, float]:
        import colorsys

        return tuple(rounded(c) for c in colorsys.hsv_to_rgb(h % 1.0, min(max(sat, 0.0), 1.0),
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
                tex = Texture(builtin, c1, c2, mark="random", random=rounded(rng.uniform(0.04, 0.12)),
                              markrgb=mark, size=int(rng.choice([64, 96, 128])))
            self.textures.append(tex)

    def material(self, tex: int, face: tuple[float, float]) -> int:
        """Add a material for a geom with the given face size; return its index."""
        rng = self.rng
        tile = rounded(rng.uniform(0.5, 1.2))
        tint = tuple(rounded(c) for c in rng.uniform(0.75, 1.0, 3)) + (1.0,)
        rep = (rounded(max(face[0] / tile, 0.25)), rounded(max(face[1] / tile, 0.25)))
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
