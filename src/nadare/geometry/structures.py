"""Retarding works standing on the terrain: rows of piles, dams (mounds), guide walls.

Conventions (see docs/structures.md): 3D only; coordinates in m with z up; the terrain
is a vectorised callable ``height_fn(x, y) -> z``; l0 = ``spacing``. Particles of a
structure are returned as :class:`StructureParticles` whose ``depth`` is the distance
of a particle's centre behind the nearest face the flow can touch; particles within
``wall_layers·l0`` of a face are Kind.STRUCTURE (in the pressure equation), deeper ones
Kind.DUMMY (number density only). Below the terrain the flow can only reach a particle
by leaving both through the side and through the ground, so there the depth is the
larger of the two distances (the L∞ distance to the flow region, as in walls.py).

Dams have no particle generator: the terrain is built from :meth:`Dam.raised` and the
terrain's wall particles whose plan position lies in :meth:`Dam.footprint` become the
dam's structure particles.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point, Polygon

from nadare.state import Kind

_TOL = 1e-9


class StructureError(ValueError):
    """A structure that cannot be built; the message names the structure."""


class StructureWarning(UserWarning):
    """A structure represented differently from what was asked (e.g. rounded width)."""


@dataclass
class StructureParticles:
    position: np.ndarray  # (m, 3) float64
    kind: np.ndarray  # (m,) int8
    depth: np.ndarray  # (m,) float64, > 0
    member: np.ndarray  # (m,) int32

    @property
    def n(self) -> int:
        return int(self.position.shape[0])

    @classmethod
    def empty(cls) -> StructureParticles:
        return cls(np.zeros((0, 3)), np.zeros(0, np.int8), np.zeros(0), np.zeros(0, np.int32))

    @classmethod
    def concatenate(cls, parts: list[StructureParticles]) -> StructureParticles:
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.position for p in parts]),
            np.concatenate([p.kind for p in parts]).astype(np.int8),
            np.concatenate([p.depth for p in parts]),
            np.concatenate([p.member for p in parts]).astype(np.int32),
        )


# ----------------------------------------------------------------------------- helpers


def _check_common(label: str, spacing: float, depth_below: float, wall_layers: int) -> None:
    if not (np.isfinite(spacing) and spacing > 0):
        raise StructureError(f"{label}: spacing must be > 0 m, got {spacing!r}")
    if not (np.isfinite(depth_below) and depth_below >= 0):
        raise StructureError(f"{label}: depth_below must be >= 0 m, got {depth_below!r}")
    if int(wall_layers) != wall_layers or wall_layers < 1:
        raise StructureError(f"{label}: wall_layers must be an integer >= 1, got {wall_layers!r}")


def _layer_count(extent: float, spacing: float) -> int:
    """Number of k >= 0 with (k + ½)·l0 < extent."""
    return max(0, int(math.floor(extent / spacing + 0.5 - _TOL)))


def _terrain(label: str, height_fn, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h = np.asarray(height_fn(x, y), dtype=float).reshape(np.shape(x))
    bad = ~np.isfinite(h)
    if bad.any():
        k = int(np.argmax(bad))
        raise StructureError(
            f"{label}: the terrain is undefined (NaN) under the structure at "
            f"x = {float(np.ravel(x)[k]):.3f} m, y = {float(np.ravel(y)[k]):.3f} m"
        )
    return h


def _columns(
    plan: np.ndarray,
    d_plan: np.ndarray,
    member: np.ndarray,
    h: np.ndarray,
    spacing: float,
    n_up: int,
    n_down: int,
    wall_layers: int,
) -> StructureParticles:
    """Stack vertical columns of particles on plan points standing on terrain h.

    Above ground: z = h + (k+½)l0, depth = min(plan depth, distance below the top face).
    Below ground: z = h − (k+½)l0, depth = max(plan depth, distance below the terrain).
    """
    ks_up = (np.arange(n_up) + 0.5) * spacing
    ks_dn = (np.arange(n_down) + 0.5) * spacing
    top = n_up * spacing
    m = plan.shape[0]
    dz = np.concatenate([ks_up, -ks_dn])  # offsets from the terrain
    nz = dz.size
    z = (h[:, None] + dz[None, :]).ravel()
    xy = np.repeat(plan, nz, axis=0)
    dp = np.repeat(d_plan, nz)
    up = np.tile(np.concatenate([np.ones(n_up, bool), np.zeros(n_down, bool)]), m)
    dv = np.tile(np.concatenate([top - ks_up, ks_dn]), m)
    depth = np.where(up, np.minimum(dp, dv), np.maximum(dp, dv))
    kind = np.where(depth < wall_layers * spacing * (1 - _TOL), Kind.STRUCTURE, Kind.DUMMY)
    return StructureParticles(
        position=np.column_stack([xy, z]),
        kind=kind.astype(np.int8),
        depth=depth,
        member=np.repeat(member, nz).astype(np.int32),
    )


def _as_xy(label: str, what: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise StructureError(f"{label}: {what} must be a finite (x, y) pair, got {value!r}")
    return a


# ----------------------------------------------------------------------------- pile row


@dataclass
class PileRow:
    """A row of identical piles (square or round) standing on the terrain.

    Layout: either a plan segment ``start``–``end`` (as many piles as fit on it with the
    given gap, at least one, placed symmetrically about its midpoint; the row direction
    is start→end) or ``center`` + ``direction_deg`` (row direction in plan, from +x
    counter-clockwise) + ``count``. Exactly one of ``gap`` (clear distance between
    neighbouring piles, m) and ``porosity`` = gap / (gap + width) (open fraction of the
    row's length). Centre spacing is exactly width + gap.
    """

    name: str
    width: float
    height: float
    shape: Literal["square", "round"] = "square"
    start: tuple[float, float] | None = None
    end: tuple[float, float] | None = None
    center: tuple[float, float] | None = None
    direction_deg: float = 90.0
    count: int | None = None
    gap: float | None = None
    porosity: float | None = None

    def __post_init__(self) -> None:
        label = self.label
        if not (np.isfinite(self.width) and self.width > 0):
            raise StructureError(f"{label}: width must be > 0 m, got {self.width!r}")
        if not (np.isfinite(self.height) and self.height > 0):
            raise StructureError(f"{label}: height must be > 0 m, got {self.height!r}")
        if self.shape not in ("square", "round"):
            raise StructureError(f"{label}: shape must be 'square' or 'round', got {self.shape!r}")
        if (self.gap is None) == (self.porosity is None):
            raise StructureError(f"{label}: give exactly one of gap and porosity")
        if self.gap is not None:
            if not (np.isfinite(self.gap) and self.gap >= 0):
                raise StructureError(f"{label}: gap must be >= 0 m, got {self.gap!r}")
            self._gap = float(self.gap)
        else:
            p = self.porosity
            if not (np.isfinite(p) and 0 <= p < 1):
                raise StructureError(f"{label}: porosity must be in [0, 1), got {p!r}")
            self._gap = float(p) * self.width / (1.0 - float(p))
        line = self.start is not None or self.end is not None
        point = self.center is not None or self.count is not None
        if line and point:
            raise StructureError(
                f"{label}: give either start/end or center/count for the layout, not both"
            )
        if line:
            if self.start is None or self.end is None:
                raise StructureError(f"{label}: a row given by a line needs both start and end")
            a = _as_xy(label, "start", self.start)
            b = _as_xy(label, "end", self.end)
            length = float(np.hypot(*(b - a)))
            if length <= 0:
                raise StructureError(f"{label}: start and end coincide")
            self._axis = (b - a) / length
            self._mid = 0.5 * (a + b)
            self._count = max(
                1, int(math.floor((length + self._gap) / (self.width + self._gap) + _TOL))
            )
        elif point:
            if self.center is None or self.count is None:
                raise StructureError(f"{label}: a row given by its center needs center and count")
            if int(self.count) != self.count or self.count < 1:
                raise StructureError(f"{label}: count must be an integer >= 1, got {self.count!r}")
            if not np.isfinite(self.direction_deg):
                raise StructureError(f"{label}: direction_deg must be finite")
            self._mid = _as_xy(label, "center", self.center)
            t = math.radians(self.direction_deg)
            self._axis = np.array([math.cos(t), math.sin(t)])
            self._count = int(self.count)
        else:
            raise StructureError(f"{label}: give the layout as start/end or as center/count")

    # -- derived layout
    @property
    def label(self) -> str:
        return f"pile row {self.name!r}"

    @property
    def n_piles(self) -> int:
        return self._count

    @property
    def clear_gap(self) -> float:
        """Clear distance between neighbouring piles (m)."""
        return self._gap

    @property
    def open_fraction(self) -> float:
        """gap / (gap + width): the porosity of the row."""
        return self._gap / (self._gap + self.width)

    @property
    def pitch(self) -> float:
        """Distance between neighbouring pile centres (m): width + gap."""
        return self.width + self._gap

    @property
    def axis(self) -> np.ndarray:
        """Unit vector of the row direction in plan."""
        return self._axis.copy()

    @property
    def normal(self) -> np.ndarray:
        """Unit vector across the row in plan (the axis turned +90°)."""
        return np.array([-self._axis[1], self._axis[0]])

    def centers(self) -> np.ndarray:
        """(k, 2) pile centres in plan (m), symmetric about the row's midpoint."""
        i = np.arange(self._count) - 0.5 * (self._count - 1)
        return self._mid[None, :] + (i * self.pitch)[:, None] * self._axis[None, :]

    def footprints(self) -> list[Polygon]:
        """Plan outline of each pile: squares with sides along/across the row, or circles
        (256-gon)."""
        out = []
        u, n = self._axis, self.normal
        r = 0.5 * self.width
        for c in self.centers():
            if self.shape == "square":
                corners = [
                    c + sa * r * u + sn * r * n for sa, sn in ((-1, -1), (1, -1), (1, 1), (-1, 1))
                ]
                out.append(Polygon(corners))
            else:
                out.append(Point(c).buffer(r, quad_segs=64))
        return out

    def represented_width(self, spacing: float) -> float:
        """Width (m) the particles represent: round(width / l0) · l0, at least l0."""
        return max(1, int(round(self.width / spacing))) * spacing

    def particles(
        self, spacing: float, height_fn, depth_below: float, wall_layers: int
    ) -> StructureParticles:
        """Each pile a solid block of particles on a lattice of spacing l0 in the pile's
        own frame (axes along/across the row), stood on the terrain column by column."""
        label = self.label
        _check_common(label, spacing, depth_below, wall_layers)
        n_across = max(1, int(round(self.width / spacing)))
        rep_w = n_across * spacing
        n_up = max(1, _layer_count(self.height, spacing))
        n_down = _layer_count(depth_below, spacing)
        notes = []
        if abs(rep_w - self.width) > _TOL * max(self.width, spacing):
            notes.append(
                f"width {self.width:g} m is not a whole multiple of l0 = {spacing:g} m; "
                f"represented by {n_across} particles across = {rep_w:g} m"
            )
        if abs(n_up * spacing - self.height) > _TOL * max(self.height, spacing):
            notes.append(
                f"height {self.height:g} m is represented by {n_up} layers = {n_up * spacing:g} m"
            )
        if notes:
            warnings.warn(f"{label}: " + "; ".join(notes), StructureWarning, stacklevel=2)
        rep_gap = self.pitch - rep_w
        if self._count > 1 and rep_gap < -_TOL * spacing:
            raise StructureError(
                f"{label}: the represented piles ({rep_w:g} m wide at {self.pitch:g} m "
                f"centre spacing) overlap; choose a width that is a multiple of l0 = "
                f"{spacing:g} m or a larger gap"
            )
        if self._count > 1 and _TOL * spacing < rep_gap < spacing * (1 - _TOL):
            warnings.warn(
                f"{label}: the represented gap {rep_gap:g} m is narrower than l0 = "
                f"{spacing:g} m; fluid particles can hardly pass it",
                StructureWarning,
                stacklevel=2,
            )

        a = (np.arange(n_across) + 0.5 - 0.5 * n_across) * spacing
        au, an = (g.ravel() for g in np.meshgrid(a, a, indexing="ij"))
        half = 0.5 * rep_w
        if self.shape == "square":
            d_side = half - np.maximum(np.abs(au), np.abs(an))
        else:
            r = np.hypot(au, an)
            keep = r < half * (1 - _TOL)
            au, an, d_side = au[keep], an[keep], half - r[keep]
        u, n = self._axis, self.normal
        local = au[:, None] * u[None, :] + an[:, None] * n[None, :]
        centres = self.centers()
        plan = (centres[:, None, :] + local[None, :, :]).reshape(-1, 2)
        member = np.repeat(np.arange(self._count), local.shape[0])
        d_plan = np.tile(d_side, self._count)
        h = _terrain(label, height_fn, plan[:, 0], plan[:, 1])
        return _columns(plan, d_plan, member, h, spacing, n_up, n_down, wall_layers)


# ----------------------------------------------------------------------------- polylines


def _polyline(label: str, what: str, pts, ncols: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(pts, dtype=float)
    if a.ndim != 2 or a.shape[1] not in ncols or a.shape[0] < 2:
        cols = " or ".join(f"(k, {c})" for c in ncols)
        raise StructureError(
            f"{label}: {what} must be an array of shape {cols} with k >= 2, got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise StructureError(f"{label}: {what} has non-finite coordinates")
    seg = np.hypot(*(a[1:, :2] - a[:-1, :2]).T)
    if np.any(seg <= 0):
        k = int(np.argmax(seg <= 0))
        raise StructureError(f"{label}: {what} has repeated vertices ({k} and {k + 1})")
    return a


def _nearest_on_polyline(
    verts: np.ndarray, px: np.ndarray, py: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distance, segment index, parameter t in [0, 1]) of the nearest point of the plan
    polyline to each point (first segment wins ties). Loops over segments only."""
    best = np.full(px.shape, np.inf)
    seg = np.zeros(px.shape, dtype=np.int64)
    tt = np.zeros(px.shape)
    for m in range(verts.shape[0] - 1):
        ax, ay = verts[m, 0], verts[m, 1]
        dx, dy = verts[m + 1, 0] - ax, verts[m + 1, 1] - ay
        t = np.clip(((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        d2 = (px - ax - t * dx) ** 2 + (py - ay - t * dy) ** 2
        better = d2 < best
        best = np.where(better, d2, best)
        seg = np.where(better, m, seg)
        tt = np.where(better, t, tt)
    return np.sqrt(best), seg, tt


# ----------------------------------------------------------------------------- dam


@dataclass
class Dam:
    """A dam (mound) given by its crest line.

    AvaFrame convention: ``crest`` (k, 3) is a PolyLineZ whose z is the absolute crest
    elevation (linear between vertices), or ``crest`` (k, 2) is a plan line and the
    crest stands ``height`` m above the terrain at each point. Both faces slope at
    ``slope_deg`` from horizontal; the ends are rounded (half-cones), since the surface
    is z_crest(nearest crest point) − distance · tan(slope).
    """

    name: str
    crest: np.ndarray
    slope_deg: float = 60.0
    height: float | None = None

    def __post_init__(self) -> None:
        label = self.label
        self.crest = _polyline(label, "crest", self.crest, (2, 3))
        if not (np.isfinite(self.slope_deg) and 0 < self.slope_deg < 90):
            raise StructureError(
                f"{label}: slope_deg must be in (0, 90) degrees, got {self.slope_deg!r}"
            )
        if self.crest.shape[1] == 3:
            if self.height is not None:
                raise StructureError(
                    f"{label}: the crest has z (absolute elevation); do not also give height"
                )
        else:
            if self.height is None:
                raise StructureError(f"{label}: a crest without z needs height (m above terrain)")
            if not (np.isfinite(self.height) and self.height > 0):
                raise StructureError(f"{label}: height must be > 0 m, got {self.height!r}")

    @property
    def label(self) -> str:
        return f"dam {self.name!r}"

    @property
    def tan_slope(self) -> float:
        return math.tan(math.radians(self.slope_deg))

    def _crest_z(self, seg, t, qx, qy, height_fn) -> np.ndarray:
        if self.crest.shape[1] == 3:
            z = self.crest[:, 2]
            return z[seg] + t * (z[seg + 1] - z[seg])
        return np.asarray(height_fn(qx, qy), dtype=float).reshape(qx.shape) + self.height

    def surface(self, x, y, height_fn) -> np.ndarray:
        """Top surface of the dam (m) at plan points: z_crest at the nearest crest point
        minus distance · tan(slope). Below the terrain away from the dam (take the max)."""
        if y is None:
            raise StructureError(f"{self.label}: dams are 3D only (got a 2D call without y)")
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        shape = x.shape
        px, py = x.ravel(), y.ravel()
        c = self.crest
        dist, seg, t = _nearest_on_polyline(c, px, py)
        qx = c[seg, 0] + t * (c[seg + 1, 0] - c[seg, 0])
        qy = c[seg, 1] + t * (c[seg + 1, 1] - c[seg, 1])
        zc = self._crest_z(seg, t, qx, qy, height_fn)
        return (zc - dist * self.tan_slope).reshape(shape)

    def __call__(self, x, y, height_fn) -> np.ndarray:
        """Same as :meth:`surface` (a `raise` for terrain.RaisedSurface)."""
        return self.surface(x, y, height_fn)

    def raised(self, x, y, height_fn) -> np.ndarray:
        """The terrain with the dam on it: max(terrain, dam surface)."""
        return np.fmax(np.asarray(height_fn(x, y), float), self.surface(x, y, height_fn))

    def covers(self, x, y, height_fn) -> np.ndarray:
        """True where the dam stands above the terrain (by more than 1e-9 m)."""
        h = np.asarray(height_fn(x, y), float)
        s = self.surface(x, y, height_fn)
        with np.errstate(invalid="ignore"):
            return s > h + 1e-9

    def footprint(self, height_fn, spacing: float, origin=(0.0, 0.0)):
        """Where the dam stands above the terrain, as the union of the l0 × l0 cells
        centred on the plan lattice points (origin + (i+½)l0) that :meth:`covers`: a
        wall particle on that lattice is inside exactly when the dam covers it."""
        label = self.label
        if not (np.isfinite(spacing) and spacing > 0):
            raise StructureError(f"{label}: spacing must be > 0 m, got {spacing!r}")
        ox, oy = (float(v) for v in origin)
        c = self.crest
        # crest sampled every l0 to size the search box
        seglen = np.hypot(*(c[1:, :2] - c[:-1, :2]).T)
        samples = [np.array([[c[0, 0], c[0, 1]]])]
        for m in range(c.shape[0] - 1):
            k = max(1, int(math.ceil(seglen[m] / spacing)))
            s = (np.arange(k) + 1) / k
            samples.append(c[m, :2] + s[:, None] * (c[m + 1, :2] - c[m, :2]))
        q = np.concatenate(samples)
        h = np.asarray(height_fn(q[:, 0], q[:, 1]), float)
        above = self.surface(q[:, 0], q[:, 1], height_fn) - h
        if not np.any(above > 0):
            raise StructureError(f"{label}: the crest is nowhere above the terrain")
        reach = float(np.nanmax(above)) / self.tan_slope + 2 * spacing
        lo0, hi0 = c[:, :2].min(axis=0), c[:, :2].max(axis=0)
        for _ in range(8):
            lo, hi = lo0 - reach, hi0 + reach
            i0 = int(math.floor((lo[0] - ox) / spacing))
            i1 = int(math.ceil((hi[0] - ox) / spacing))
            j0 = int(math.floor((lo[1] - oy) / spacing))
            j1 = int(math.ceil((hi[1] - oy) / spacing))
            xs = ox + (np.arange(i0, i1) + 0.5) * spacing
            ys = oy + (np.arange(j0, j1) + 0.5) * spacing
            gx, gy = np.meshgrid(xs, ys, indexing="ij")
            mask = self.covers(gx, gy, height_fn)
            border = mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()
            if not border:
                break
            reach *= 2
        else:
            raise StructureError(
                f"{label}: its faces do not meet the terrain within {reach:.1f} m of the "
                "crest (is the terrain steeper than the dam faces?)"
            )
        # one rectangle per run of covered cells along y in each x column
        boxes = []
        for i in np.flatnonzero(mask.any(axis=1)):
            col = np.concatenate([[False], mask[i], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(col))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                x0 = xs[i] - 0.5 * spacing
                boxes.append(
                    shapely.box(x0, ys[a] - 0.5 * spacing, x0 + spacing, ys[b - 1] + 0.5 * spacing)
                )
        return shapely.union_all(boxes)


# ----------------------------------------------------------------------------- guide wall


@dataclass
class GuideWall:
    """A vertical wall standing on the terrain along a plan polyline (e.g. a guide
    channel's side wall). The line is the wall's face; the body lies on ``side``
    ("left" or "right", looking along the line's direction) of it."""

    name: str
    line: np.ndarray
    height: float
    side: Literal["left", "right"] = "left"

    def __post_init__(self) -> None:
        label = self.label
        self.line = _polyline(label, "line", self.line, (2,))
        if not (np.isfinite(self.height) and self.height > 0):
            raise StructureError(f"{label}: height must be > 0 m, got {self.height!r}")
        if self.side not in ("left", "right"):
            raise StructureError(f"{label}: side must be 'left' or 'right', got {self.side!r}")

    @property
    def label(self) -> str:
        return f"guide wall {self.name!r}"

    def footprint(self, spacing: float, layers: int):
        """Plan outline of the wall body: the line buffered ``layers·l0`` on ``side``."""
        d = layers * spacing
        return LineString(self.line).buffer(d if self.side == "left" else -d, single_sided=True)

    def _plan_points(self, spacing: float, layers: int) -> tuple[np.ndarray, np.ndarray]:
        """(plan points (m, 2), arc length of their nearest line point (m,))."""
        v = self.line
        d = v[1:] - v[:-1]
        seglen = np.hypot(d[:, 0], d[:, 1])
        u = d / seglen[:, None]
        sign = 1.0 if self.side == "left" else -1.0
        nrm = sign * np.column_stack([-u[:, 1], u[:, 0]])  # towards the body
        cum = np.concatenate([[0.0], np.cumsum(seglen)])
        total = cum[-1]
        offsets = (np.arange(layers) + 0.5) * spacing

        # straight parts: arc length (i+½)l0 along the whole line, offsets (j+½)l0
        s = (np.arange(_layer_count(total, spacing)) + 0.5) * spacing
        m = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seglen) - 1)
        t = s - cum[m]
        groups: list[tuple[np.ndarray, np.ndarray]] = []
        for k in range(len(seglen)):
            sel = m == k
            base = v[k] + t[sel, None] * u[k]
            pts = (base[None, :, :] + offsets[:, None, None] * nrm[k][None, None, :]).reshape(-1, 2)
            arc = np.tile(s[sel], layers)
            if pts.size == 0:
                continue
            # keep the points whose nearest segment is their own (clips concave corners)
            dist, _, _ = _nearest_on_polyline(v, pts[:, 0], pts[:, 1])
            own = np.abs(dist - np.repeat(offsets, sel.sum())) <= _TOL * spacing
            groups.append((pts[own], arc[own]))

        # convex corners: fill the wedge between the two offset lines, layer by layer
        corner_pts = []
        for k in range(1, len(seglen)):
            turn = u[k - 1, 0] * u[k, 1] - u[k - 1, 1] * u[k, 0]  # > 0: turns left
            if sign * turn >= 0:  # body on the inside of the turn: concave, clipped above
                continue
            phi = math.atan2(abs(turn), float(u[k - 1] @ u[k]))
            a0 = math.atan2(nrm[k - 1, 1], nrm[k - 1, 0])
            rot = -sign  # direction of rotation from nrm[k-1] to nrm[k]
            before = s[s <= cum[k]]
            after = s[s > cum[k]]
            a = cum[k] - before[-1] if before.size else 0.0
            b = after[0] - cum[k] if after.size else 0.0
            for r in offsets:
                arc_len = r * phi
                path = a + arc_len + b
                q = int(math.floor(arc_len / spacing + _TOL))
                if q == 0:
                    continue
                for c in np.arange(1, q + 1) * path / (q + 1):
                    if c < a:
                        p = v[k] - (a - c) * u[k - 1] + r * nrm[k - 1]
                    elif c <= a + arc_len:
                        ang = a0 + rot * (c - a) / r
                        p = v[k] + r * np.array([math.cos(ang), math.sin(ang)])
                    else:
                        p = v[k] + (c - a - arc_len) * u[k] + r * nrm[k]
                    corner_pts.append((p, cum[k]))

        # thin: later groups lose points closer than 0.99 l0 to accepted ones
        thresh = 0.99 * spacing
        acc_p: list[np.ndarray] = []
        acc_s: list[np.ndarray] = []
        candidates = groups + [(p[None, :], np.array([sc])) for p, sc in corner_pts]
        for pts, arc in candidates:
            if acc_p:
                tree = cKDTree(np.concatenate(acc_p))
                dmin, _ = tree.query(pts, k=1)
                ok = dmin >= thresh
                pts, arc = pts[ok], arc[ok]
            if pts.size:
                acc_p.append(pts)
                acc_s.append(arc)
        if not acc_p:
            return np.zeros((0, 2)), np.zeros(0)
        return np.concatenate(acc_p), np.concatenate(acc_s)

    def particles(
        self, spacing: float, height_fn, depth_below: float, layers: int, wall_layers: int
    ) -> StructureParticles:
        """Particles of the wall body: ``layers`` rows behind the face at (j+½)l0, points
        at arc length (i+½)l0 along the whole line, columns z = h + (k+½)l0 up to
        h + height and down to h − depth_below. Faces: the line, the top and the two
        ends of the wall (the back is not a face)."""
        label = self.label
        _check_common(label, spacing, depth_below, wall_layers)
        if int(layers) != layers or layers < 1:
            raise StructureError(f"{label}: layers must be an integer >= 1, got {layers!r}")
        n_up = max(1, _layer_count(self.height, spacing))
        if abs(n_up * spacing - self.height) > _TOL * max(self.height, spacing):
            warnings.warn(
                f"{label}: height {self.height:g} m is represented by {n_up} layers = "
                f"{n_up * spacing:g} m (l0 = {spacing:g} m)",
                StructureWarning,
                stacklevel=2,
            )
        n_down = _layer_count(depth_below, spacing)
        plan, arc = self._plan_points(spacing, int(layers))
        dist, _, _ = _nearest_on_polyline(self.line, plan[:, 0], plan[:, 1])
        total = float(np.sum(np.hypot(*(self.line[1:] - self.line[:-1]).T)))
        d_plan = np.minimum(dist, np.minimum(arc, total - arc))
        h = _terrain(label, height_fn, plan[:, 0], plan[:, 1])
        member = np.zeros(plan.shape[0], dtype=np.int32)
        return _columns(plan, d_plan, member, h, spacing, n_up, n_down, wall_layers)
