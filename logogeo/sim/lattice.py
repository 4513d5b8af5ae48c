"""The 8-connected grid graph with a clearance cost: the one home of the graph that both the world's
path planner (:mod:`logogeo.sim.planning`) and the classical ``astar`` planner search.

Cells are nodes ``iy * nx + ix`` of an ``(ny, nx)`` grid (row ``iy`` along y, column ``ix`` along x).
An edge joins every cell to its 8 neighbours; a diagonal edge also needs both orthogonal neighbours
passable (no corner cutting). The weight of an edge is its length (``resolution`` or
``resolution * sqrt(2)``) times the cost factor of the cell it *enters*; the usual factor is
:func:`clearance_factor`.

:class:`GridLattice` builds the lattice once per grid shape (one CSR matrix); per search only the
weights change: :meth:`GridLattice.graph` gives the full lattice with an infinite weight on every
edge that touches a blocked cell (nothing is rebuilt: the classical planner replans every frame),
:meth:`GridLattice.pruned` a fresh matrix holding only the passable edges. Search them with
``scipy.sparse.csgraph.dijkstra`` and read paths back with :func:`trace_path`.

numpy and scipy only (no MuJoCo).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse

__all__ = ["OFFSETS", "GridLattice", "clearance_factor", "trace_path"]

OFFSETS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))
"""The 8 neighbour offsets ``(dx, dy)`` in cells."""


def clearance_factor(clearance: np.ndarray, pref: float, weight: float) -> np.ndarray:
    """Cost factor ``1 + weight * p^2`` with ``p = max(0, 1 - clearance / pref)``: 1 for cells at least
    ``pref`` metres from an obstacle, up to ``1 + weight`` at contact (``weight = 0``: plain lengths)."""
    p = np.clip(1.0 - clearance / pref, 0.0, 1.0)
    return 1.0 + weight * p * p


class GridLattice:
    """The 8-connected lattice of an ``(ny, nx)`` grid with cells of ``resolution`` metres, as one CSR
    matrix (edges in canonical CSR order) built once; only the weights change per search.

    Args:
        shape: ``(ny, nx)`` (an int ``n`` means ``(n, n)``).
        resolution: cell size, metres.
    """

    def __init__(self, shape: int | tuple[int, int], resolution: float) -> None:
        ny, nx = (shape, shape) if isinstance(shape, int) else (int(shape[0]), int(shape[1]))
        self.shape = (ny, nx)
        self.resolution = float(resolution)
        idx = np.arange(ny * nx).reshape(ny, nx)
        src, dst, c1, c2, length = [], [], [], [], []
        for dx, dy in OFFSETS:
            ys0, ys1 = max(0, -dy), ny - max(0, dy)
            xs0, xs1 = max(0, -dx), nx - max(0, dx)
            s = idx[ys0:ys1, xs0:xs1].ravel()
            d = idx[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx].ravel()
            src.append(s)
            dst.append(d)
            if dx and dy:  # no corner cutting: both orthogonal neighbours must be passable
                c1.append(idx[ys0:ys1, xs0 + dx:xs1 + dx].ravel())
                c2.append(idx[ys0 + dy:ys1 + dy, xs0:xs1].ravel())
            else:
                c1.append(s)
                c2.append(d)
            length.append(np.full(len(s), resolution * math.hypot(dx, dy)))
        S, D = np.concatenate(src), np.concatenate(dst)
        C1, C2, L = np.concatenate(c1), np.concatenate(c2), np.concatenate(length)
        n = ny * nx
        G = sparse.csr_matrix((np.arange(1, len(S) + 1, dtype=np.float64), (S, D)), shape=(n, n))
        order = G.data.astype(np.int64) - 1  # CSR position -> original edge
        self.src, self.dst, self.c1, self.c2 = S[order], D[order], C1[order], C2[order]
        self.length = L[order]
        self.G = G

    def _weights(self, passable: np.ndarray, factor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(passable, dtype=bool).ravel()
        ok = p[self.src] & p[self.dst] & p[self.c1] & p[self.c2]
        return ok, self.length * np.asarray(factor, dtype=np.float64).ravel()[self.dst]

    def graph(self, passable: np.ndarray, factor: np.ndarray) -> sparse.csr_matrix:
        """The lattice with weight ``length * factor[entered cell]`` on edges between passable cells and
        ``inf`` elsewhere (Dijkstra never reaches a cell through them). The returned matrix is shared:
        the next call overwrites its weights."""
        ok, w = self._weights(passable, factor)
        w[~ok] = np.inf
        self.G.data = w
        return self.G

    def pruned(self, passable: np.ndarray, factor: np.ndarray) -> sparse.csr_matrix:
        """A new CSR matrix of the passable edges only, weight ``length * factor[entered cell]``."""
        ok, w = self._weights(passable, factor)
        n = self.shape[0] * self.shape[1]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(self.src[ok], minlength=n))])
        return sparse.csr_matrix((w[ok], self.dst[ok], indptr), shape=(n, n))


def trace_path(pred: np.ndarray, start: int, target: int) -> np.ndarray:
    """Node indices from ``start`` to ``target`` along Dijkstra's predecessor array ``pred`` (1-D)."""
    nodes = [int(target)]
    while nodes[-1] != start:
        nodes.append(int(pred[nodes[-1]]))
    return np.array(nodes[::-1])
