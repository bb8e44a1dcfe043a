"""Cell-linked-list neighbour search producing a CSR neighbour list (one per step).

Particles are binned into cells of edge ≥ ``radius``; each particle looks at the 3^d
surrounding cells. The list is built in two passes (count, then fill) so it never
overflows and is deterministic: neighbour order follows a stable counting sort.
The same code serves 2D and 3D (in 2D the third cell index is always 0). Periodic axes
wrap the cell index and use minimum-image distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from nadare.operators.mps import _distance


@dataclass
class NeighborList:
    """CSR neighbour list: neighbours of i are ``index[offset[i]:offset[i+1]]``.

    radius : search radius (m) the list was built with
    offset : (n+1,) int64
    index : (nnz,) int32
    period : (d,) float64, period (m) of each periodic axis, 0 elsewhere
    """

    radius: float
    offset: np.ndarray
    index: np.ndarray
    period: np.ndarray

    @property
    def pairs(self) -> int:
        return int(self.index.shape[0])


@njit(cache=True)
def _grid(position, radius, box_lo, period):
    """Cell origin, cell edge and cell counts per axis (3 entries; unused axes: 1 cell)."""
    n, dim = position.shape
    origin = np.zeros(3)
    edge = np.full(3, radius)
    dims = np.ones(3, dtype=np.int64)
    for k in range(dim):
        if period[k] > 0.0:
            origin[k] = box_lo[k]
            dims[k] = max(int(period[k] / radius), 1)
            edge[k] = period[k] / dims[k]
            continue
        lo = position[0, k]
        hi = position[0, k]
        for i in range(n):
            v = position[i, k]
            if v < lo:
                lo = v
            if v > hi:
                hi = v
        origin[k] = lo
        dims[k] = int((hi - lo) / radius) + 1
    return origin, edge, dims


@njit(cache=True, inline="always")
def _cell_of(position, i, origin, edge, dims):
    dim = position.shape[1]
    c = np.zeros(3, dtype=np.int64)
    for k in range(dim):
        v = int((position[i, k] - origin[k]) / edge[k])
        c[k] = min(max(v, 0), dims[k] - 1)
    return c[0], c[1], c[2]


@njit(cache=True)
def cell_keys(position: np.ndarray, radius: float, box_lo: np.ndarray, period: np.ndarray):
    """Linear cell index of every particle for cells of edge ≥ ``radius`` (m)."""
    origin, edge, dims = _grid(position, radius, box_lo, period)
    n = position.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx, cy, cz = _cell_of(position, i, origin, edge, dims)
        keys[i] = cx + dims[0] * (cy + dims[1] * cz)
    return keys


@njit(cache=True)
def _bin(position, radius, box_lo, period):
    origin, edge, dims = _grid(position, radius, box_lo, period)
    keys = cell_keys(position, radius, box_lo, period)
    ncell = dims[0] * dims[1] * dims[2]
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(keys.shape[0]):
        start[keys[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(keys.shape[0], dtype=np.int64)
    for i in range(keys.shape[0]):
        c = keys[i]
        order[fill[c]] = i
        fill[c] += 1
    return origin, edge, dims, start, order


@njit(cache=True, inline="always")
def _span(c, nc, periodic):
    """First cell offset and count of the cells to visit along one axis."""
    if periodic:
        if nc >= 3:
            return c - 1, 3
        return 0, nc
    lo = max(c - 1, 0)
    return lo, min(c + 1, nc - 1) - lo + 1


@njit(cache=True)
def _rows_near(position, origin, edge, dims, period, seed):
    """1 for particles in a cell adjacent to a cell holding a seed particle."""
    n = position.shape[0]
    marked = np.zeros(dims[0] * dims[1] * dims[2], dtype=np.uint8)
    px, py, pz = period[0] > 0, period[1] > 0, (period.shape[0] == 3 and period[2] > 0)
    for i in range(n):
        if not seed[i]:
            continue
        cx, cy, cz = _cell_of(position, i, origin, edge, dims)
        z0, nz = _span(cz, dims[2], pz)
        y0, ny = _span(cy, dims[1], py)
        x0, nx = _span(cx, dims[0], px)
        for z in range(z0, z0 + nz):
            for y in range(y0, y0 + ny):
                for x in range(x0, x0 + nx):
                    c = (x % dims[0]) + dims[0] * ((y % dims[1]) + dims[1] * (z % dims[2]))
                    marked[c] = 1
    rows = np.zeros(n, dtype=np.uint8)
    for i in range(n):
        cx, cy, cz = _cell_of(position, i, origin, edge, dims)
        rows[i] = marked[cx + dims[0] * (cy + dims[1] * cz)]
    return rows


@njit(parallel=True, cache=True)
def _scan(position, radius, origin, edge, dims, start, order, rows, period, offset, index, fill):
    n = position.shape[0]
    px, py, pz = period[0] > 0, period[1] > 0, (period.shape[0] == 3 and period[2] > 0)
    for i in prange(n):
        if not rows[i]:
            if not fill:
                offset[i + 1] = 0
            continue
        cx, cy, cz = _cell_of(position, i, origin, edge, dims)
        z0, nz = _span(cz, dims[2], pz)
        y0, ny = _span(cy, dims[1], py)
        x0, nx = _span(cx, dims[0], px)
        count = 0
        write = offset[i]
        for z in range(z0, z0 + nz):
            for y in range(y0, y0 + ny):
                for x in range(x0, x0 + nx):
                    c = (x % dims[0]) + dims[0] * ((y % dims[1]) + dims[1] * (z % dims[2]))
                    for s in range(start[c], start[c + 1]):
                        j = order[s]
                        if j == i:
                            continue
                        if _distance(position, i, j, period) < radius:
                            if fill:
                                index[write + count] = j
                            count += 1
        if not fill:
            offset[i + 1] = count


def _periodic(dim: int, period: np.ndarray | None, box_lo: np.ndarray | None):
    p = np.zeros(dim) if period is None else np.asarray(period, dtype=float)
    lo = np.zeros(dim) if box_lo is None else np.asarray(box_lo, dtype=float)
    return p, lo


def build_neighbor_list(
    position: np.ndarray,
    radius: float,
    seed: np.ndarray | None = None,
    period: np.ndarray | None = None,
    box_lo: np.ndarray | None = None,
) -> NeighborList:
    """Neighbours within ``radius`` (m), excluding the particle itself.

    With a ``seed`` mask (n,) uint8, only particles within ``radius`` of a seed particle
    (the fluid) get a row; the others have none. Every neighbour of a seed particle
    still appears in the seed's row. This makes the cost follow the flow, not the walls.
    ``period`` (d,) m and ``box_lo`` (d,) m describe periodic axes [lo, lo + period);
    positions must already be wrapped into them.
    """
    n, dim = position.shape
    period, box_lo = _periodic(dim, period, box_lo)
    origin, edge, dims, start, order = _bin(position, radius, box_lo, period)
    if seed is None:
        rows = np.ones(n, dtype=np.uint8)
    else:
        rows = _rows_near(position, origin, edge, dims, period, seed)
    offset = np.zeros(n + 1, dtype=np.int64)
    empty = np.empty(0, dtype=np.int32)
    _scan(position, radius, origin, edge, dims, start, order, rows, period, offset, empty, False)
    np.cumsum(offset, out=offset)
    index = np.empty(int(offset[-1]), dtype=np.int32)
    _scan(position, radius, origin, edge, dims, start, order, rows, period, offset, index, True)
    return NeighborList(radius=radius, offset=offset, index=index, period=period)


def locality_order(
    position: np.ndarray,
    radius: float,
    period: np.ndarray | None = None,
    box_lo: np.ndarray | None = None,
) -> np.ndarray:
    """A permutation that sorts particles by cell, so neighbours sit close in memory."""
    period, box_lo = _periodic(position.shape[1], period, box_lo)
    return np.argsort(cell_keys(position, radius, box_lo, period), kind="stable")
