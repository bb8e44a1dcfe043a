"""Cell-linked-list neighbour search producing a CSR neighbour list (one per step).

Particles are binned into cubic cells of edge ``radius``; each particle looks at the 3^d
surrounding cells. The list is built in two passes (count, then fill) so it never
overflows and is deterministic: neighbour order follows a stable counting sort.
The same code serves 2D and 3D (in 2D the third cell index is always 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass
class NeighborList:
    """CSR neighbour list: neighbours of i are ``index[offset[i]:offset[i+1]]``.

    radius : search radius (m) the list was built with
    offset : (n+1,) int64
    index : (nnz,) int32
    """

    radius: float
    offset: np.ndarray
    index: np.ndarray

    @property
    def pairs(self) -> int:
        return int(self.index.shape[0])

    def nbytes(self) -> int:
        return int(self.offset.nbytes + self.index.nbytes)


@njit(cache=True)
def _grid(position, radius):
    n, dim = position.shape
    origin = np.zeros(3)
    dims = np.ones(3, dtype=np.int64)
    for k in range(dim):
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
    return origin, dims


@njit(cache=True, inline="always")
def _cell_of(position, i, origin, inv, dims):
    dim = position.shape[1]
    cx = min(int((position[i, 0] - origin[0]) * inv), dims[0] - 1)
    cy = min(int((position[i, 1] - origin[1]) * inv), dims[1] - 1)
    cz = 0
    if dim == 3:
        cz = min(int((position[i, 2] - origin[2]) * inv), dims[2] - 1)
    return cx, cy, cz


@njit(cache=True)
def cell_keys(position: np.ndarray, radius: float) -> np.ndarray:
    """Linear cell index of every particle for cells of edge ``radius`` (m)."""
    origin, dims = _grid(position, radius)
    inv = 1.0 / radius
    n = position.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx, cy, cz = _cell_of(position, i, origin, inv, dims)
        keys[i] = cx + dims[0] * (cy + dims[1] * cz)
    return keys


@njit(cache=True)
def _bin(position, radius):
    origin, dims = _grid(position, radius)
    keys = cell_keys(position, radius)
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
    return origin, dims, start, order


@njit(cache=True)
def _rows_near(position, radius, origin, dims, seed):
    """1 for particles in a cell adjacent to a cell holding a seed particle."""
    n, dim = position.shape
    inv = 1.0 / radius
    marked = np.zeros(dims[0] * dims[1] * dims[2], dtype=np.uint8)
    for i in range(n):
        if seed[i]:
            cx, cy, cz = _cell_of(position, i, origin, inv, dims)
            for z in range(max(cz - 1, 0), min(cz + 1, dims[2] - 1) + 1):
                for y in range(max(cy - 1, 0), min(cy + 1, dims[1] - 1) + 1):
                    for x in range(max(cx - 1, 0), min(cx + 1, dims[0] - 1) + 1):
                        marked[x + dims[0] * (y + dims[1] * z)] = 1
    rows = np.zeros(n, dtype=np.uint8)
    for i in range(n):
        cx, cy, cz = _cell_of(position, i, origin, inv, dims)
        rows[i] = marked[cx + dims[0] * (cy + dims[1] * cz)]
    return rows


@njit(parallel=True, cache=True)
def _scan(position, radius, origin, dims, start, order, rows, offset, index, fill):
    n, dim = position.shape
    inv = 1.0 / radius
    r2max = radius * radius
    for i in prange(n):
        if not rows[i]:
            if not fill:
                offset[i + 1] = 0
            continue
        cx, cy, cz = _cell_of(position, i, origin, inv, dims)
        count = 0
        write = offset[i]
        for z in range(max(cz - 1, 0), min(cz + 1, dims[2] - 1) + 1):
            for y in range(max(cy - 1, 0), min(cy + 1, dims[1] - 1) + 1):
                for x in range(max(cx - 1, 0), min(cx + 1, dims[0] - 1) + 1):
                    c = x + dims[0] * (y + dims[1] * z)
                    for s in range(start[c], start[c + 1]):
                        j = order[s]
                        if j == i:
                            continue
                        r2 = 0.0
                        for k in range(dim):
                            d = position[j, k] - position[i, k]
                            r2 += d * d
                        if r2 < r2max:
                            if fill:
                                index[write + count] = j
                            count += 1
        if not fill:
            offset[i + 1] = count


def build_neighbor_list(
    position: np.ndarray, radius: float, seed: np.ndarray | None = None
) -> NeighborList:
    """Neighbours within ``radius`` (m), excluding the particle itself.

    With a ``seed`` mask (n,) uint8, only particles within ``radius`` of a seed particle
    (the fluid) get a row; the others have none. Every neighbour of a seed particle
    still appears in the seed's row. This makes the cost follow the flow, not the walls.
    """
    n = position.shape[0]
    origin, dims, start, order = _bin(position, radius)
    if seed is None:
        rows = np.ones(n, dtype=np.uint8)
    else:
        rows = _rows_near(position, radius, origin, dims, seed)
    offset = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int32)
    _scan(position, radius, origin, dims, start, order, rows, offset, dummy, False)
    np.cumsum(offset, out=offset)
    index = np.empty(int(offset[-1]), dtype=np.int32)
    _scan(position, radius, origin, dims, start, order, rows, offset, index, True)
    return NeighborList(radius=radius, offset=offset, index=index)


def locality_order(position: np.ndarray, radius: float) -> np.ndarray:
    """A permutation that sorts particles by cell, so neighbours sit close in memory."""
    return np.argsort(cell_keys(position, radius), kind="stable")
