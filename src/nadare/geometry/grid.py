"""A georeferenced grid (:class:`Raster`) and the binning of particles onto it.

The grid of the DEM (or one made for analytic terrain) carries the peak-field rasters
of a terrain run; binning particles onto it (``rasterize_max``, ``rasterize_sum``) and
the union of discs around them (``extent_polygon``) are geometry, not input/output, so
they live here and the diagnostics use them without knowing any file format
(io/gis.py reads and writes rasters and vector files).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
import shapely
from numba import njit
from rasterio.crs import CRS
from shapely.geometry import Polygon


@dataclass
class Raster:
    """A single-band grid on a north-up, axis-aligned transform.

    ``data`` is (rows, cols) float64 with NaN for nodata, row 0 = north (as in the file).
    ``transform`` maps cell corners; ``driver`` is the format outputs are written in.
    """

    data: np.ndarray
    transform: rasterio.Affine
    crs: CRS | None
    driver: str
    path: Path | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    @property
    def cell_size(self) -> tuple[float, float]:
        """(dx, dy), both > 0, in CRS units (m)."""
        return float(abs(self.transform.a)), float(abs(self.transform.e))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the outer cell edges."""
        rows, cols = self.shape
        t = self.transform
        return (t.c, t.f + t.e * rows, t.c + t.a * cols, t.f)

    @property
    def x_centers(self) -> np.ndarray:
        t = self.transform
        return t.c + t.a * (np.arange(self.shape[1]) + 0.5)

    @property
    def y_centers(self) -> np.ndarray:
        """Cell-centre y of each row, descending (row 0 = north)."""
        t = self.transform
        return t.f + t.e * (np.arange(self.shape[0]) + 0.5)

    def grid(self) -> tuple[float, float, float, float, np.ndarray]:
        """(x0, y0, dx, dy, z): z[j, i] is the value at the cell centre (x0 + i*dx, y0 + j*dy).

        Row 0 of z is the SOUTH row (a flipped, C-contiguous float64 copy of ``data``).
        """
        dx, dy = self.cell_size
        x0 = float(self.x_centers[0])
        y0 = float(self.y_centers[-1])
        z = np.ascontiguousarray(self.data[::-1], dtype=np.float64)
        return x0, y0, dx, dy, z

    def value_at(self, x, y) -> np.ndarray:
        """Bilinear interpolation between cell centres (reference for the grid() convention).

        NaN outside the hull of the cell centres or where a neighbouring centre is nodata.
        """
        x0, y0, dx, dy, z = self.grid()
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        fi = (x - x0) / dx
        fj = (y - y0) / dy
        ny, nx = z.shape
        inside = (fi >= 0) & (fi <= nx - 1) & (fj >= 0) & (fj <= ny - 1)
        i = np.clip(np.floor(np.where(inside, fi, 0)).astype(np.int64), 0, max(nx - 2, 0))
        j = np.clip(np.floor(np.where(inside, fj, 0)).astype(np.int64), 0, max(ny - 2, 0))
        tx = np.where(inside, fi - i, 0.0)
        ty = np.where(inside, fj - j, 0.0)
        i1 = np.minimum(i + 1, nx - 1)
        j1 = np.minimum(j + 1, ny - 1)
        v = (
            z[j, i] * (1 - tx) * (1 - ty)
            + z[j, i1] * tx * (1 - ty)
            + z[j1, i] * (1 - tx) * ty
            + z[j1, i1] * tx * ty
        )
        return np.where(inside, v, np.nan)


def with_crs(raster: Raster, crs: CRS | None) -> Raster:
    """A copy of ``raster`` (same data array) carrying ``crs`` — e.g. the run CRS for outputs."""
    return Raster(raster.data, raster.transform, crs, raster.driver, raster.path)


@njit(cache=True)
def _rasterize(x, y, v, c, a, f, e, rows, cols, mode):
    # mode 0: max (NaN where empty); mode 1: sum (0 where empty)
    out = np.full((rows, cols), np.nan if mode == 0 else 0.0)
    for k in range(x.shape[0]):
        val = v[k]
        if not np.isfinite(val):
            continue
        fi = (x[k] - c) / a
        fj = (y[k] - f) / e
        if not (fi >= 0.0 and fi < cols and fj >= 0.0 and fj < rows):
            continue
        i = int(fi)
        j = int(fj)
        if mode == 0:
            cur = out[j, i]
            if np.isnan(cur) or val > cur:
                out[j, i] = val
        else:
            out[j, i] += val
    return out


def _rasterize_args(x, y, value, like: Raster):
    x = np.ascontiguousarray(x, dtype=np.float64).ravel()
    y = np.ascontiguousarray(y, dtype=np.float64).ravel()
    v = np.broadcast_to(np.asarray(value, dtype=np.float64), x.shape)
    if y.shape != x.shape:
        raise ValueError(f"x and y differ in length ({x.shape[0]} vs {y.shape[0]})")
    t = like.transform
    rows, cols = like.shape
    return x, y, np.ascontiguousarray(v), t.c, t.a, t.f, t.e, rows, cols


def rasterize_max(x, y, value, like: Raster) -> np.ndarray:
    """Per cell of ``like`` (row 0 = north), the max of ``value`` over points in the cell.

    NaN where no point. Cells are half-open [left, right) x (bottom, top]; points outside the
    grid and NaN values are ignored.
    """
    return _rasterize(*_rasterize_args(x, y, value, like), 0)


def rasterize_sum(x, y, value, like: Raster) -> np.ndarray:
    """Per cell of ``like`` (row 0 = north), the sum of ``value`` (0 where no point).

    Thickness: ``rasterize_sum(x, y, particle_volume, like) / (dx * dy)``.
    """
    return _rasterize(*_rasterize_args(x, y, value, like), 1)


@njit(cache=True)
def _spread(x, y, v, c, a, f, e, rows, cols, radius):
    out = np.zeros((rows, cols))
    ri = radius / abs(a)
    rj = radius / abs(e) if rows > 1 else 0.0
    for k in range(x.shape[0]):
        val = v[k]
        if not np.isfinite(val):
            continue
        fi = (x[k] - c) / a
        fj = (y[k] - f) / e if rows > 1 else 0.5
        i0 = max(int(np.floor(fi - ri)), 0)
        i1 = min(int(np.floor(fi + ri)), cols - 1)
        j0 = max(int(np.floor(fj - rj)), 0)
        j1 = min(int(np.floor(fj + rj)), rows - 1)
        norm = ri * (rj if rj > 0.0 else 1.0)
        for j in range(j0, j1 + 1):
            wy = 1.0 if rj == 0.0 else max(0.0, 1.0 - abs(j + 0.5 - fj) / rj)
            for i in range(i0, i1 + 1):
                w = wy * max(0.0, 1.0 - abs(i + 0.5 - fi) / ri)
                if w > 0.0:
                    out[j, i] += val * w / norm
    return out


def rasterize_spread(x, y, value, like: Raster, radius: float) -> np.ndarray:
    """Per cell of ``like`` (row 0 = north), the kernel density estimate of ``value``
    times the cell's plan area: Σ value · W(centre − point) dx dy with the product tent
    kernel W = (1 − |Δx|/R)(1 − |Δy|/R) / R², R = ``radius`` (m), evaluated at the cell
    centres. A lattice of points at spacing l0 reads exactly uniform for R = l0 or 2 l0
    whatever the cell size (the tent's transform vanishes at the lattice's frequencies);
    the total is kept to the accuracy of sampling W at the centres (about 1 % for
    R ≥ 2 cells), and exactly on average. R must exceed the cell size (else use
    :func:`rasterize_sum`); a one-row grid (2D runs) spreads along x only."""
    dx, dy = like.cell_size
    if not radius > max(dx, dy if like.shape[0] > 1 else 0.0):
        raise ValueError(f"kernel radius {radius} m must exceed the cell size {dx} × {dy} m")
    return _spread(*_rasterize_args(x, y, value, like), float(radius))


def extent_polygon(x, y, radius: float, quad_segs: int = 4):
    """Union of discs of ``radius`` around the points (x, y), simplified to radius/4.

    Points are first thinned to one per square of side radius/4 (keeps large particle sets
    fast; every input point stays inside the result). Empty input -> empty Polygon.
    """
    if not radius > 0:
        raise ValueError(f"extent radius must be > 0, got {radius}")
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size == 0:
        return Polygon()
    q = radius / 4.0
    keys = np.stack([np.floor(x / q), np.floor(y / q)], axis=1).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    discs = shapely.buffer(shapely.points(x[first], y[first]), radius, quad_segs=quad_segs)
    return shapely.unary_union(discs).simplify(radius / 4.0, preserve_topology=True)
