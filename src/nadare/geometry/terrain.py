"""Terrain surfaces z = h(x, y) (3D) or y = h(x) (2D), in metres.

Every terrain is a height field behind one small interface (:class:`Surface`): analytic
test surfaces (inclined plane, plane with a circular transition into a flat runout, a
gully with a parabolic cross-section, a parabolic slope) and gridded DEMs (bilinear
between cell centres; NaN = no data). The solver never sees a DEM file: the scenario
builder turns a raster into a :class:`GridSurface`.

Analytic surfaces run downhill along +x from x = 0 (the top); y is across the slope.
In 2D the ``y`` argument is ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit, prange


class Surface(Protocol):
    def height(self, x: np.ndarray, y: np.ndarray | None = None) -> np.ndarray:
        """Elevation (m) at plan points; NaN where the surface has no data."""

    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the plan area where the surface is defined (m)."""


def gradient(
    surface: Surface, x: np.ndarray, y: np.ndarray | None, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """(∂h/∂x, ∂h/∂y) by central differences of width 2·step (m), one-sided where the
    terrain ends on one side (a DEM's or a window's edge); ∂h/∂y = 0 in 2D."""
    h0 = surface.height(x, y)
    hx = _difference(surface.height(x + step, y), h0, surface.height(x - step, y), step)
    if y is None:
        return hx, np.zeros_like(hx)
    hy = _difference(surface.height(x, y + step), h0, surface.height(x, y - step), step)
    return hx, hy


def _difference(ahead, here, behind, step: float) -> np.ndarray:
    """The derivative from h(+step), h(0), h(−step): central, else one-sided (NaN only
    where both neighbours are missing)."""
    central = (ahead - behind) / (2 * step)
    forward = (ahead - here) / step
    backward = (here - behind) / step
    return np.where(
        np.isfinite(central), central, np.where(np.isfinite(forward), forward, backward)
    )


@dataclass
class InclinedPlane:
    """h = tanθ · (length − x): a plane falling along +x, 0 at x = length."""

    slope_deg: float
    length: float
    width: float = 0.0

    def height(self, x, y=None):
        return np.tan(np.radians(self.slope_deg)) * (self.length - np.asarray(x, float))

    def extent(self):
        return 0.0, self.length, 0.0, self.width


@dataclass
class PlaneToRunout:
    """A slope of angle θ for 0 ≤ x, meeting a flat runout (h = 0) at x = slope_length,
    the kink rounded by a circular arc of radius R tangent to both (R = 0: a sharp kink).

    Tangent length T = R tan(θ/2); the arc spans x ∈ [L − T cosθ, L + T] with its centre
    at (L + T, R) (elementary geometry of a fillet).
    """

    slope_deg: float
    slope_length: float
    runout_length: float
    transition_radius: float = 0.0
    width: float = 0.0

    def height(self, x, y=None):
        x = np.asarray(x, dtype=float)
        theta = np.radians(self.slope_deg)
        big_l, r = self.slope_length, self.transition_radius
        t = r * np.tan(theta / 2)
        xa, xb = big_l - t * np.cos(theta), big_l + t
        h = np.where(x < big_l, np.tan(theta) * (big_l - x), 0.0)
        if r > 0:
            on_arc = (x > xa) & (x < xb)
            arc = r - np.sqrt(np.maximum(r * r - (x - xb) ** 2, 0.0))
            h = np.where(on_arc, arc, h)
        return h

    def extent(self):
        return 0.0, self.slope_length + self.runout_length, 0.0, self.width


@dataclass
class Gully:
    """A :class:`PlaneToRunout` profile with a parabolic cross-section centred on
    y = width/2: h += bank · ((y − width/2) / (channel_width/2))²."""

    profile: PlaneToRunout
    channel_width: float
    bank_height: float

    def height(self, x, y=None):
        h = self.profile.height(x)
        if y is None:
            return h
        c = self.profile.width / 2
        return h + self.bank_height * ((np.asarray(y, float) - c) / (self.channel_width / 2)) ** 2

    def extent(self):
        return self.profile.extent()


@dataclass
class ParabolicSlope:
    """h = drop · (1 − x/length)² for x < length, 0 beyond up to length + runout: a slope
    that steepens to 2·drop/length at the top and flattens smoothly into the runout."""

    drop: float
    length: float
    runout_length: float
    width: float = 0.0

    def height(self, x, y=None):
        s = np.clip(1.0 - np.asarray(x, float) / self.length, 0.0, None)
        return self.drop * s * s

    def extent(self):
        return 0.0, self.length + self.runout_length, 0.0, self.width


@njit(parallel=True, cache=True)
def _bilinear(x, y, x0, y0, dx, dy, z, out):
    rows, cols = z.shape
    for k in prange(x.size):
        fx = (x[k] - x0) / dx
        fy = (y[k] - y0) / dy
        tol = 1e-9
        if not (fx >= -tol and fy >= -tol and fx <= cols - 1 + tol and fy <= rows - 1 + tol):
            out[k] = np.nan
            continue
        fx = min(max(fx, 0.0), cols - 1.0)
        fy = min(max(fy, 0.0), rows - 1.0)
        i = min(int(fx), cols - 2) if cols > 1 else 0
        j = min(int(fy), rows - 2) if rows > 1 else 0
        tx = fx - i
        ty = fy - j
        i1 = min(i + 1, cols - 1)
        j1 = min(j + 1, rows - 1)
        out[k] = (
            (1 - tx) * (1 - ty) * z[j, i]
            + tx * (1 - ty) * z[j, i1]
            + (1 - tx) * ty * z[j1, i]
            + tx * ty * z[j1, i1]
        )


@dataclass
class GridSurface:
    """A gridded DEM: z[j, i] at cell centre (x0 + i dx, y0 + j dy), row 0 = south.

    Bilinear between the four surrounding centres; NaN when any of them is no-data or
    the point lies outside the centres' hull. 2D runs use row 0 as a profile along x.
    """

    x0: float
    y0: float
    dx: float
    dy: float
    z: np.ndarray
    crs: object = None

    def __post_init__(self) -> None:
        self.z = np.ascontiguousarray(self.z, dtype=np.float64)

    def height(self, x, y=None):
        x = np.ascontiguousarray(x, dtype=np.float64)
        shape = x.shape
        x = x.ravel()
        y = np.full_like(x, self.y0) if y is None else np.ascontiguousarray(y, float).ravel()
        out = np.empty_like(x)
        _bilinear(x, y, self.x0, self.y0, self.dx, self.dy, self.z, out)
        return out.reshape(shape)

    def extent(self):
        rows, cols = self.z.shape
        return (
            self.x0,
            self.x0 + (cols - 1) * self.dx,
            self.y0,
            self.y0 + (rows - 1) * self.dy,
        )


@dataclass
class RaisedSurface:
    """A base surface with structures standing on it: h = max(base, each raise(x, y)).

    ``raises`` are callables (x, y, base_height_fn) -> elevation (m), e.g. dams.
    """

    base: Surface
    raises: list = field(default_factory=list)

    def height(self, x, y=None):
        """max(base, each raise) where the base is terrain; NaN (no terrain: outside a
        DEM, its nodata cells) stays NaN — a dam does not make terrain of nodata."""
        h = self.base.height(x, y)
        for r in self.raises:
            raised = r(x, y, self.base.height)
            h = np.where(np.isnan(raised), h, np.maximum(h, raised))
        return h

    def extent(self):
        return self.base.extent()


@dataclass
class Window:
    """A surface cut to a plan box: the terrain a nested child runs on (docs/nesting.md,
    ``nest.window_m``). Heights outside [xmin, xmax] × [ymin, ymax] are NaN (no terrain,
    as outside a DEM), and the extent is the box clipped to the base's."""

    base: Surface
    box: tuple[float, float, float, float]  # (xmin, xmax, ymin, ymax), m

    def height(self, x, y=None):
        h = np.array(self.base.height(x, y), dtype=float, copy=True)
        xmin, xmax, ymin, ymax = self.extent()
        tol = 1e-9
        out = (np.asarray(x, float) < xmin - tol) | (np.asarray(x, float) > xmax + tol)
        if y is not None:
            yy = np.asarray(y, float)
            out = out | (yy < ymin - tol) | (yy > ymax + tol)
        h[np.broadcast_to(out, h.shape)] = np.nan
        return h

    def extent(self):
        bx0, bx1, by0, by1 = self.base.extent()
        x0, x1, y0, y1 = self.box
        return max(bx0, x0), min(bx1, x1), max(by0, y0), min(by1, y1)
