"""Georeferenced map figures: a field (peak thickness, velocity, pressure…) over a hillshade.

A map shows the whole DEM, or a ``view`` box (``flow_view``: where the flow went, with a
margin) with the whole DEM as a small inset in a corner and the box outlined on it.
Uses matplotlib Figure objects with the Agg canvas only (no pyplot global state).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.figure import Figure

from nadare.io.gis import Raster, crs_label

__all__ = ["flow_view", "hillshade", "map_figure", "map_levels", "nice_levels", "plot_map"]

#: (xmin, ymin, xmax, ymax) of a map view, in the DEM's CRS (m).
Box = tuple[float, float, float, float]


def _slope_component(z: np.ndarray, axis: int, h: float) -> np.ndarray:
    """dz/d(index) along ``axis`` / h: central difference where both neighbours are valid,
    else one-sided, else 0 — so the rim of the valid area keeps its shading."""
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 1)
    zp = np.pad(z, pad, constant_values=np.nan)
    n = z.shape[axis]
    ahead = np.take(zp, np.arange(2, n + 2), axis=axis)
    behind = np.take(zp, np.arange(0, n), axis=axis)
    central = (ahead - behind) / (2 * h)
    forward = (ahead - z) / h
    backward = (z - behind) / h
    out = np.where(np.isfinite(central), central, forward)
    out = np.where(np.isfinite(out), out, backward)
    return np.where(np.isfinite(out), out, 0.0)


def hillshade(
    z: np.ndarray, dx: float, dy: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0
) -> np.ndarray:
    """Lambertian hillshade in 0..1 of a north-up grid ``z`` (row 0 = north), NaN where z is.

    ``azimuth_deg``: direction the light comes from, clockwise from north (315 = north-west);
    ``altitude_deg``: sun elevation above the horizon.
    """
    z = np.asarray(z, dtype=np.float64)
    dzdx = _slope_component(z, 1, dx)
    dzdy = -_slope_component(z, 0, dy)  # rows run southward
    az = np.radians(azimuth_deg)
    alt = np.radians(altitude_deg)
    light = (np.sin(az) * np.cos(alt), np.cos(az) * np.cos(alt), np.sin(alt))
    norm = np.sqrt(dzdx**2 + dzdy**2 + 1.0)
    shade = (-dzdx * light[0] - dzdy * light[1] + light[2]) / norm
    shade = np.clip(shade, 0.0, 1.0)
    shade[~np.isfinite(z)] = np.nan
    return shade


def _draw_field(fig, ax, dem: Raster, field, extent, label: str, cmap: str, levels, alpha) -> None:
    """The field over the hillshade, in classes of ``levels`` or a continuous scale."""
    field = np.asarray(field, dtype=np.float64)
    if field.shape != dem.shape:
        raise ValueError(f"field shape {field.shape} differs from the DEM's {dem.shape}")
    shown = np.ma.masked_invalid(field)
    kw: dict[str, Any] = {}
    if levels is not None:
        lv = [float(v) for v in levels]
        if not lv or any(b <= a for a, b in zip(lv, lv[1:], strict=False)):
            raise ValueError(f"levels must be increasing, got {list(levels)}")
        shown = np.ma.masked_where(shown.filled(-np.inf) < lv[0], shown)
        base = matplotlib.colormaps[cmap]
        colours = base(np.linspace(0.15, 1.0, len(lv)))
        top = max(lv[-1] * 2 if lv[-1] > 0 else lv[-1] + 1, float(np.nanmax(field, initial=0)))
        bounds = lv + [top]
        kw = dict(cmap=ListedColormap(colours), norm=BoundaryNorm(bounds, len(lv)))
    else:
        kw = dict(cmap=cmap)
    im = ax.imshow(shown, origin="upper", extent=extent, interpolation="nearest", alpha=alpha, **kw)
    cb = fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    if levels is not None:
        cb.set_ticks(lv)


def _draw_geometries(ax, outlines, lines, points) -> bool:
    """Outlines (solid), lines (dashed), points (markers); whether any has a label."""
    legend = False
    for geom, colour, lab in _items(outlines, "red"):
        for k, xy in enumerate(_lines_of(geom)):
            ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.4, label=lab if k == 0 else None)
        legend |= lab is not None
    for geom, colour, lab in _items(lines, "white"):
        for k, xy in enumerate(_lines_of(geom)):
            ax.plot(xy[:, 0], xy[:, 1], "--", color=colour, lw=1.2, label=lab if k == 0 else None)
        legend |= lab is not None
    for geom, colour, lab in _items(points, "black"):
        xy = _points_of(geom)
        ax.plot(xy[:, 0], xy[:, 1], "o", color=colour, ms=5, label=lab)
        legend |= lab is not None
    return legend


def _frame(ax, dem: Raster, title: str, view: Box) -> None:
    """Georeferenced axes: the ``view`` box, equal aspect, metres, the CRS in a corner."""
    xmin, ymin, xmax, ymax = view
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_title(title)
    ax.text(
        0.01,
        0.01,
        crs_label(dem.crs),
        transform=ax.transAxes,
        fontsize=7,
        va="bottom",
        ha="left",
        bbox=dict(facecolor="white", alpha=0.7, lw=0),
    )


def _items(items: Iterable, default_colour: str) -> list[tuple[Any, str, str | None]]:
    """Accept geometry, (geometry, colour) or (geometry, colour, label)."""
    out = []
    for it in items:
        if isinstance(it, tuple | list):
            geom = it[0]
            colour = it[1] if len(it) > 1 and it[1] else default_colour
            label = it[2] if len(it) > 2 else None
        else:
            geom, colour, label = it, default_colour, None
        out.append((geom, colour, label))
    return out


def _lines_of(geom) -> list[np.ndarray]:
    """All rings / lines of a geometry as (n, 2) arrays."""
    if geom is None or geom.is_empty:
        return []
    gt = geom.geom_type
    if gt == "Polygon":
        return [np.asarray(geom.exterior.coords)[:, :2]] + [
            np.asarray(r.coords)[:, :2] for r in geom.interiors
        ]
    if gt in ("LineString", "LinearRing"):
        return [np.asarray(geom.coords)[:, :2]]
    if hasattr(geom, "geoms"):
        return [a for g in geom.geoms for a in _lines_of(g)]
    return []


def _points_of(geom) -> np.ndarray:
    if geom is None or geom.is_empty:
        return np.zeros((0, 2))
    if hasattr(geom, "geoms"):
        parts = [_points_of(g) for g in geom.geoms]
        return np.concatenate(parts) if parts else np.zeros((0, 2))
    return np.asarray(geom.coords)[:, :2]


def flow_view(
    dem: Raster,
    where: np.ndarray | None,
    geometries: Iterable = (),
    margin: float = 0.2,
    min_cells: float = 5.0,
) -> Box | None:
    """The box a map zooms to: the bounding box of the cells where ``where`` is True
    (dem.data's shape, row 0 = north) and of the ``geometries`` (shapely, the run's
    CRS), grown on every side by ``margin`` × its larger side and by at least
    ``min_cells`` cells, clipped to the DEM: (xmin, ymin, xmax, ymax) in m. None when
    there is nothing to zoom to or the box is the whole DEM (then the map shows it)."""
    boxes = []
    if where is not None:
        where = np.asarray(where, dtype=bool)
        if where.shape != dem.shape:
            raise ValueError(f"mask shape {where.shape} differs from the DEM's {dem.shape}")
        rows, cols = np.nonzero(where)
        if rows.size:
            t = dem.transform
            x = (t.c + t.a * cols.min(), t.c + t.a * (cols.max() + 1))
            y = (t.f + t.e * (rows.max() + 1), t.f + t.e * rows.min())
            boxes.append((min(x), min(y), max(x), max(y)))
    for geom in geometries:
        if geom is not None and not geom.is_empty:
            boxes.append(tuple(float(v) for v in geom.bounds))
    if not boxes:
        return None
    xmin, ymin = min(b[0] for b in boxes), min(b[1] for b in boxes)
    xmax, ymax = max(b[2] for b in boxes), max(b[3] for b in boxes)
    dx, dy = dem.cell_size
    grow = margin * max(xmax - xmin, ymax - ymin)
    gx, gy = max(grow, min_cells * dx), max(grow, min_cells * dy)
    bx0, by0, bx1, by1 = dem.bounds
    box = (max(xmin - gx, bx0), max(ymin - gy, by0), min(xmax + gx, bx1), min(ymax + gy, by1))
    if box[0] >= box[2] or box[1] >= box[3]:
        return None  # the geometries lie outside the DEM
    whole = box[0] <= bx0 and box[1] <= by0 and box[2] >= bx1 and box[3] >= by1
    return None if whole else box


def _inset(ax, dem: Raster, shade: np.ndarray, view: Box, flow, legend: bool) -> None:
    """The whole DEM, small (a quarter of the map's larger side), in the corner of ``ax``
    that hides the fewest ``flow`` cells (True where the flow was; lower right first,
    then upper left, then upper right unless the legend is there; never the lower left,
    which names the CRS), with the ``view`` box outlined in red."""
    vx0, vy0, vx1, vy1 = view
    bx0, by0, bx1, by1 = dem.bounds
    vw, vh, dw, dh = vx1 - vx0, vy1 - vy0, bx1 - bx0, by1 - by0
    side = 0.25 * max(vw, vh)  # in map metres
    k = side / max(dw, dh)
    w, h = min(k * dw / vw, 0.45), min(k * dh / vh, 0.45)  # axes fractions
    corners = {"SE": (1 - w, 0.0), "NW": (0.0, 1 - h)}
    if not legend:
        corners["NE"] = (1 - w, 1 - h)

    def hidden(corner: str) -> int:
        if flow is None:
            return 0
        fx, fy = corners[corner]
        xc, yc = np.meshgrid((dem.x_centers - vx0) / vw, (dem.y_centers - vy0) / vh)
        under = (xc >= fx) & (xc <= fx + w) & (yc >= fy) & (yc <= fy + h)
        return int((under & flow).sum())

    corner = min(corners, key=hidden)  # ties: the first
    inset = ax.inset_axes([*corners[corner], w, h])
    inset.imshow(
        shade,
        cmap="gray",
        vmin=0,
        vmax=1,
        origin="upper",
        extent=(bx0, bx1, by0, by1),
        interpolation="nearest",
    )
    inset.plot([vx0, vx1, vx1, vx0, vx0], [vy0, vy0, vy1, vy1, vy0], color="red", lw=1.2)
    inset.set_xlim(bx0, bx1)
    inset.set_ylim(by0, by1)
    inset.set_aspect("equal")
    inset.set_anchor(corner)
    inset.set_xticks([])
    inset.set_yticks([])


def map_figure(
    dem: Raster,
    field: np.ndarray | None,
    title: str,
    label: str,
    *,
    view: Box | None = None,
    cmap: str = "viridis",
    levels: Sequence[float] | None = None,
    outlines: Iterable = (),
    lines: Iterable = (),
    points: Iterable = (),
    alpha: float = 0.75,
    dpi: int = 130,
) -> Figure:
    """The map of ``field`` (dem.data's shape, row 0 = north, NaN = no value) over the DEM
    hillshade, as a matplotlib Figure (Agg canvas), not saved (:func:`plot_map` saves it).

    Axes are georeferenced (extent from the transform, equal aspect, "x (m)" / "y (m)") with
    the CRS named in a corner. ``view`` = (xmin, ymin, xmax, ymax) in m (e.g. from
    :func:`flow_view`): the axes show that box and the whole DEM is drawn as a small inset
    with the box outlined; None: the axes show the whole DEM. ``levels`` = class
    thresholds [l0, l1, ...]: discrete colours for [l0, l1), [l1, l2), ..., [ln, inf);
    values below l0 are not drawn. Without levels the colour scale is continuous.
    ``outlines`` (solid), ``lines`` (dashed) and ``points`` (markers) are geometries,
    (geometry, colour) or (geometry, colour, label) items; labels go in the legend.
    """
    xmin, ymin, xmax, ymax = dem.bounds
    extent = (xmin, xmax, ymin, ymax)
    dx, dy = dem.cell_size
    shown = dem.bounds if view is None else tuple(float(v) for v in view)
    if not (shown[0] < shown[2] and shown[1] < shown[3]):
        raise ValueError(f"view {shown} must be (xmin, ymin, xmax, ymax) with min < max")
    ratio = (shown[3] - shown[1]) / (shown[2] - shown[0])

    fig = Figure(figsize=(8, 8 * max(0.4, min(2.0, ratio))), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    shade = hillshade(dem.data, dx, dy)
    ax.imshow(
        shade,
        cmap="gray",
        vmin=0,
        vmax=1,
        origin="upper",
        extent=extent,
        interpolation="nearest",
    )
    if field is not None:
        _draw_field(fig, ax, dem, field, extent, label, cmap, levels, alpha)
    legend = _draw_geometries(ax, outlines, lines, points)
    _frame(ax, dem, title, shown)
    if legend:
        ax.legend(loc="upper right", fontsize=7)
    if view is not None:
        flow = None if field is None else np.nan_to_num(np.asarray(field, float)) > 0
        _inset(ax, dem, shade, shown, flow, legend)
    fig.tight_layout()
    return fig


def plot_map(path, dem: Raster, field: np.ndarray | None, title: str, label: str, **kw) -> Path:
    """Draw ``field`` (dem.data's shape, row 0 = north, NaN = no value) over the DEM
    hillshade into ``path`` (.png added when there is no suffix); the keywords (``view``,
    ``cmap``, ``levels``, ``outlines``, ``lines``, ``points``, ``alpha``, ``dpi``) are
    :func:`map_figure`'s. Returns the written path."""
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    fig = map_figure(dem, field, title, label, **kw)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


#: Pressure thresholds of hazard zoning (kPa) kept as class limits of an adaptive ppr map
#: when they fall inside its range: 1 kPa (AIMEC's runout threshold, the Austrian yellow
#: zone), 10 kPa (the Austrian red zone), 30 kPa (the Swiss red zone).
PRESSURE_THRESHOLDS_KPA = (1.0, 10.0, 30.0)

#: Levels of a map whose field has no positive cell (nothing is drawn with them).
FALLBACK_LEVELS = {"pft": (0.1, 0.5, 1.0), "pfv": (1.0, 5.0, 10.0), "ppr": (1.0, 10.0, 30.0)}


def _tidy(x: float) -> float:
    return float(f"{x:.12g}")


def _one_two_five(lo: float, hi: float) -> list[float]:
    """The numbers 1, 2, 5 × 10^k in [lo, hi] (lo > 0), increasing."""
    out = []
    for k in range(int(np.floor(np.log10(lo))) - 1, int(np.ceil(np.log10(hi))) + 1):
        out += [_tidy(m * 10.0**k) for m in (1.0, 2.0, 5.0) if lo <= m * 10.0**k <= hi]
    return out


def _spread(candidates: list[float], n: int) -> list[float]:
    """At most ``n`` of the increasing ``candidates``, evenly spaced by index, the last kept."""
    if len(candidates) <= n:
        return list(candidates)
    idx = np.linspace(0, len(candidates) - 1, n).round().astype(int)
    return [candidates[i] for i in dict.fromkeys(idx.tolist())]


def nice_levels(
    values, n: int = 4, thresholds: Sequence[float] = (), low_quantile: float = 0.05
) -> list[float] | None:
    """Class limits for a map of ``values`` (any shape, NaN and cells ≤ 0 ignored), from the
    data: ``n`` round numbers between the ``low_quantile`` of the positive cells (``lo``)
    and their maximum (``hi``), plus the ``thresholds`` inside that range; None when no
    cell is positive.

    The first limit is the largest round number ≤ ``lo`` (so at least 1 − low_quantile of
    the flow's cells are drawn), the others are spread (on a log scale) over the round
    numbers in (first, the 1 − low_quantile quantile] (over (first, ``hi``] when there is
    none), so that a spike does not leave the bulk of the flow in one class. Round
    numbers are 1, 2, 5 × 10^k when ``hi`` / first ≥ 10, else the ticks of a linear scale
    (steps 1, 2, 2.5, 5 × 10^k, matplotlib's MaxNLocator). The limits increase and never
    exceed ``hi``, so the top class always holds the peak.
    """
    from matplotlib.ticker import MaxNLocator

    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    if v.size == 0:
        return None
    lo, hi = float(np.quantile(v, low_quantile)), float(v.max())
    # the classes follow the bulk: a spike (one cell of 5 m over a 1 m flow) must not
    # leave the whole flow in one class
    top = max(float(np.quantile(v, 1.0 - low_quantile)), lo)
    series = _one_two_five(lo / 10.0, hi)
    first = max([c for c in series if c <= lo], default=_tidy(lo))
    if hi / first >= 10.0:
        rest = [c for c in series if first < c <= top] or [c for c in series if first < c <= hi]
    else:
        ticks = MaxNLocator(nbins=n, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
        ticks = [_tidy(t) for t in ticks if t > 0]
        first = max([t for t in ticks if t <= lo], default=first)
        rest = [t for t in ticks if first < t <= hi]
    levels = {first, *_spread(rest, n - 1)}
    levels |= {float(t) for t in thresholds if first <= t <= hi}
    return sorted(levels)


def map_levels(name: str, data, given: Sequence[float] | None) -> list[float]:
    """The class limits of the map of field ``name`` ("pft", "pfv", "ppr"; anything else
    is a thickness in m): ``given`` as it is when the scenario sets them ([output]
    thickness_levels_m, speed_levels_m_s, pressure_levels_kpa), else
    :func:`nice_levels` of ``data`` (with :data:`PRESSURE_THRESHOLDS_KPA` for ppr), else
    (no positive cell) :data:`FALLBACK_LEVELS`."""
    if given is not None:
        return [float(v) for v in given]
    thresholds = PRESSURE_THRESHOLDS_KPA if name == "ppr" else ()
    auto = nice_levels(data, thresholds=thresholds)
    return auto if auto is not None else list(FALLBACK_LEVELS.get(name, FALLBACK_LEVELS["pft"]))
