"""Build a terrain run from its scenario: surface, structures, erodible cover, release,
gates and the output grid. GIS formats stop here: the solver gets particles, a
:class:`~nadare.geometry.terrain_walls.TerrainWalls` and plain arrays.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import rasterio
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, MultiPolygon, Polygon, box

from nadare.geometry.gates import Gate as GateLine
from nadare.geometry.path import path_coordinate, steepest_descent
from nadare.geometry.structures import Dam, GuideWall, PileRow, StructureError, StructureParticles
from nadare.geometry.terrain import (
    GridSurface,
    Gully,
    InclinedPlane,
    ParabolicSlope,
    PlaneToRunout,
    RaisedSurface,
    Surface,
    Window,
)
from nadare.geometry.terrain_geometry import TerrainGeometry
from nadare.geometry.terrain_walls import SurfaceLattice, TerrainWalls
from nadare.io.gis import (
    GisError,
    Raster,
    attribute_value,
    inline_polygon,
    read_dem,
    read_features,
    release_thickness,
    resolve_crs,
)
from nadare.scenario.inflows import build_inflows
from nadare.scenario.load import ScenarioError
from nadare.scenario.schema import Scenario
from nadare.state import Kind

log = logging.getLogger("nadare")


@dataclass
class SizePart:
    """One part of what building a scenario allocates, estimated before building it:
    ``particles`` it adds to the run, ``build_bytes`` of arrays made on the way (m)."""

    what: str
    particles: float
    build_bytes: float = 0.0


def axis_count(lo: float, hi: float, spacing: float) -> float:
    """Lattice points (i + ½)·l0 in [lo, hi) on one axis, as a float (may be inf)."""
    with np.errstate(over="ignore", invalid="ignore"):
        n = np.floor(hi / spacing - 0.5 - 1e-9) - np.ceil(lo / spacing - 0.5 - 1e-9) + 1
    if not np.isfinite(n):
        return math.inf if hi > lo else 0.0
    return float(max(n, 0.0))


def whole_multiple(length: float, spacing: float) -> bool:
    """Whether length is a whole multiple of spacing (True when the ratio overflows: the
    size checks refuse such a scenario with a better message)."""
    cells = length / spacing
    return not math.isfinite(cells) or abs(cells - round(cells)) <= 1e-6


def check_periodic_width(s: Scenario, width: float) -> None:
    """A periodic terrain width must be a whole multiple of l0 and wider than twice
    the Laplacian radius."""
    l0 = s.numerics.spacing_m
    key = "domain.surface.width_m" if s.domain.surface.kind != "dem" else "the DEM's y extent"
    if not whole_multiple(width, l0):
        raise ScenarioError(
            f"{key} = {width} m is periodic but not a whole multiple of numerics.spacing_m = {l0} m"
        )
    radius = max(s.numerics.re_density, s.re_laplacian) + 0.5
    if width < 2 * radius * l0:
        raise ScenarioError(
            f"{key} = {width} m is too narrow to be periodic: it "
            f"must exceed {2 * radius * l0:.4g} m (twice the "
            "Laplacian radius)"
        )


def build_surface(s: Scenario) -> tuple[Surface, Raster | None, object, list[str]]:
    """The terrain surface, the DEM raster (None for analytic surfaces) and its CRS; a
    nested child's surface is cut to its window (nest.window_m)."""
    surface, dem, crs, notes = _whole_surface(s)
    box = window_box(s)
    if box is None:
        return surface, dem, crs, notes
    cut = Window(surface, box)
    x0, x1, y0, y1 = cut.extent()
    if not (x1 > x0 and (y1 > y0 or s.dimension == 2)):
        raise ScenarioError(
            f"nest.window_m = {list(s.nest.window_m)} does not overlap the terrain "
            f"(x {surface.extent()[0]:.4g} … {surface.extent()[1]:.4g} m"
            + (
                f", y {surface.extent()[2]:.4g} … {surface.extent()[3]:.4g} m)"
                if s.dimension == 3
                else ")"
            )
        )
    return cut, dem, crs, notes


def window_box(s: Scenario) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax) of a nested child's window, or None (m)."""
    w = s.nest.window_m if s.nest is not None else None
    if w is None:
        return None
    if len(w) == 2:
        return float(w[0]), float(w[1]), -math.inf, math.inf
    return float(w[0]), float(w[2]), float(w[1]), float(w[3])


def _whole_surface(s: Scenario) -> tuple[Surface, Raster | None, object, list[str]]:
    surf = s.domain.surface
    width = getattr(surf, "width_m", 0.0)
    if surf.kind == "plane":
        return InclinedPlane(surf.slope_deg, surf.length_m, width), None, None, []
    if surf.kind in ("plane-runout", "gully"):
        profile = PlaneToRunout(
            surf.slope_deg,
            surf.slope_length_m,
            surf.runout_length_m,
            surf.transition_radius_m,
            width,
        )
        if surf.kind == "gully":
            return Gully(profile, surf.channel_width_m, surf.bank_height_m), None, None, []
        return profile, None, None, []
    if surf.kind == "parabola":
        return (
            ParabolicSlope(surf.drop_m, surf.length_m, surf.runout_length_m, width),
            None,
            None,
            [],
        )
    try:
        dem = read_dem(surf.path, tuple(surf.crop_m) if surf.crop_m else None)
    except GisError as exc:
        raise ScenarioError(f"domain.surface.path: {exc}") from None
    x0, y0, dx, dy, z = dem.grid()
    if s.dimension == 2:
        raise ScenarioError("domain.surface.kind = 'dem' needs dimension = 3")
    return GridSurface(x0, y0, dx, dy, z, dem.crs), dem, dem.crs, []


def _output_grid(s: Scenario, surface: Surface, dem: Raster | None) -> Raster:
    """The peak rasters' grid: the DEM's (its cells, CRS and format), or with
    ``output.raster_cell_m`` cells of that size from the DEM's north-west corner over
    its extent (heights of the bed at the centres, NaN off the terrain); analytic
    terrain: cells of raster_cell_m (default 2 l0) over the surface's extent."""
    cell = s.output.raster_cell_m
    if dem is not None and cell is None:
        return dem
    cell = cell or 2 * s.numerics.spacing_m
    if dem is not None:
        xmin, ymin, xmax, ymax = dem.bounds
        top = ymax
        cols = max(1, int(np.ceil((xmax - xmin) / cell - 1e-9)))
        rows = max(1, int(np.ceil((ymax - ymin) / cell - 1e-9)))
    else:
        xmin, xmax, ymin, ymax = surface.extent()
        if s.dimension == 2:
            ymin, ymax = -0.5 * cell, 0.5 * cell
        cols = max(1, int(np.ceil((xmax - xmin) / cell)))
        rows = max(1, int(np.ceil((ymax - ymin) / cell)))
        top = ymin + rows * cell
    transform = rasterio.Affine(cell, 0.0, xmin, 0.0, -cell, top)
    xc = xmin + (np.arange(cols) + 0.5) * cell
    yc = top - (np.arange(rows) + 0.5) * cell
    xx, yy = np.meshgrid(xc, yc)
    z = surface.height(xx.ravel(), None if s.dimension == 2 else yy.ravel()).reshape(xx.shape)
    if dem is not None:
        return Raster(data=z, transform=transform, crs=dem.crs, driver=dem.driver, path=None)
    return Raster(data=z, transform=transform, crs=None, driver="GTiff", path=None)


def _polygons(item, what: str) -> tuple[list[tuple[Polygon, float | None]], object, str]:
    """Polygons (with their thickness, m, where known) of a release entry."""
    if getattr(item, "file", None):
        try:
            features, crs = read_features(item.file)
            pairs = release_thickness(
                features, item.thickness_m, item.thickness_attribute, source=item.file
            )
        except GisError as exc:
            raise ScenarioError(f"{what}: {exc}") from None
        return pairs, crs, item.file
    if getattr(item, "coordinates_m", None):
        try:
            poly = inline_polygon(item.coordinates_m, source=f"{what}.coordinates_m")
        except GisError as exc:
            raise ScenarioError(str(exc)) from None
        return [(poly, getattr(item, "thickness_m", None))], None, f"{what}.coordinates_m"
    return [], None, what


def _structures(s: Scenario, base: Surface, files_crs: list):
    """Dams (raise the bed) and particle structures (piles, walls) of the scenario."""
    dams: list[tuple[int, Dam]] = []
    solids: list[tuple[int, object]] = []
    for i, st in enumerate(s.structures):
        where = f"structures[{i}] ({st.name})"
        if not st.enabled:
            continue
        try:
            if st.kind == "piles":
                solids.append(
                    (
                        i,
                        PileRow(
                            name=st.name,
                            width=st.width_m,
                            height=st.height_m,
                            shape=st.shape,
                            start=tuple(st.start_m) if st.start_m else None,
                            end=tuple(st.end_m) if st.end_m else None,
                            center=tuple(st.center_m) if st.center_m else None,
                            direction_deg=st.direction_deg,
                            count=st.count,
                            gap=st.gap_m,
                            porosity=st.porosity,
                        ),
                    )
                )
            elif st.kind == "wall":
                line = _in_window(np.asarray(st.line_m, float), base)
                if line is not None:
                    solids.append((i, GuideWall(st.name, line, st.height_m, st.side)))
            else:
                if st.file:
                    try:
                        features, crs = read_features(st.file)
                    except GisError as exc:
                        raise ScenarioError(f"{where}: {exc}") from None
                    files_crs.append((st.file, crs))
                    lines = [f for f in features if isinstance(f.geometry, LineString)]
                    if not lines:
                        raise ScenarioError(f"{where}: {st.file} holds no line")
                    crest = np.asarray(lines[0].geometry.coords, float)
                    slope = lines[0].attributes.get("slope", st.slope_deg)
                    dams.append((i, Dam(st.name, crest, float(slope), st.height_m)))
                elif st.crest_m:
                    crest = np.asarray(st.crest_m, float)
                    dams.append((i, Dam(st.name, crest, st.slope_deg, st.height_m)))
                else:
                    raise ScenarioError(f"{where}: a dam needs crest_m or file")
        except (StructureError, ValueError) as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(f"{where}: {exc}") from None
    return dams, solids


def _uncut(surface: Surface) -> Surface:
    """The surface without a nested child's window: structures stand on the whole terrain
    (a guide wall's body lies beside the channel's edge, which may be the window's)."""
    if isinstance(surface, RaisedSurface) and isinstance(surface.base, Window):
        return RaisedSurface(surface.base.base, surface.raises)
    return surface.base if isinstance(surface, Window) else surface


def _in_window(line: np.ndarray, surface: Surface) -> np.ndarray | None:
    """A guide wall's line cut to a nested child's window (the whole line elsewhere);
    None when no part of it is inside."""
    if not isinstance(surface, Window):
        return line
    x0, x1, y0, y1 = surface.extent()
    part = LineString(line).intersection(box(x0, y0, x1, y1))
    if part.is_empty or part.length <= 0:
        return None
    if part.geom_type != "LineString":  # in and out of the window: its longest piece
        part = max(getattr(part, "geoms", [part]), key=lambda g: g.length)
    out = np.asarray(part.coords, float)
    whole = LineString(line)
    if whole.project(shapely.Point(out[0])) > whole.project(shapely.Point(out[-1])):
        out = out[::-1].copy()  # keep the line's direction: it says the wall's side
    return out


def _base_fn(surface: Surface, dim: int):
    if dim == 3:
        return lambda x, y: surface.height(np.asarray(x, float), np.asarray(y, float))
    return lambda x, y: surface.height(np.asarray(x, float))


def build_terrain(
    s: Scenario,
    layers: int,
    margin: float,
    check: Callable[[list[SizePart]], None] | None = None,
) -> TerrainGeometry:
    """The geometry of a terrain scenario (raises ScenarioError naming the key): the
    surface, the structures on it, the snow cover, the release, the walls near it, the
    gates, the output grid and the path.

    ``check`` is called with the estimated sizes (:class:`SizePart`) before the DEM is
    read and again before any lattice array is made; it raises to refuse them."""
    dim = s.dimension
    if check is not None:
        check(dem_size(s))
    base, dem, crs, notes = build_surface(s)
    _check_fits(s, base)
    files_crs: list = []
    dams, solids = _structures(s, base, files_crs)
    surface: Surface = RaisedSurface(base, [d.surface for _, d in dams]) if dams else base
    _check_probes(s, surface)
    cover = _cover_input(s, notes) if s.erodible is not None else None
    releases = _release_polygons(s)
    if check is not None:
        pairs_of = {i: pairs for i, pairs, _, _ in releases}
        check(terrain_size(s, surface, dem, layers, margin, solids, cover, pairs_of))
    grid_step = min(dem.cell_size) if dem is not None else s.numerics.spacing_m / 2
    lattice = SurfaceLattice(surface, s.numerics.spacing_m, dim, grid_step)
    built = _build_structures(s, solids, dams, base, surface, layers, notes)
    cover_part = _build_cover(s, cover, lattice, files_crs, notes)
    crs = _run_crs(s, dem, crs, files_crs, releases, notes)
    fluid, release_outlines = _build_releases(
        s, lattice, surface, dem, releases, cover_part, built, notes
    )
    static = _static_particles(s, built, cover_part)
    inflows = build_inflows(s, surface)
    _lay_buffers(s, inflows, fluid, static[:2])
    buffers = [f.initial_particles() for f in inflows]
    fluid = np.concatenate([fluid, *(b[0] for b in buffers)])
    # the flow's place before it starts: the release and the inflows' full buffers
    anchor = np.concatenate([fluid, *(f.footprint() for f in inflows)])
    walls = TerrainWalls(
        lattice,
        layers,
        s.numerics.wall_layers,
        margin,
        tile_cells=s.domain.tile_cells,
        periodic_width=(surface.extent()[3] if "y" in s.domain.periodic else 0.0),
        structure_of=built.structure_of if dams else None,
        exclude=_prepared(built.footprints),
    )
    path = _path(s, anchor, lattice, dim)
    geo = TerrainGeometry(
        surface=surface,
        lattice=lattice,
        walls=walls,
        fluid=fluid,
        static=static[0],
        static_kind=static[1],
        static_depth=static[2],
        static_structure=static[3],
        structure_names=[st.name for st in s.structures],
        gates=_gates(s, anchor),
        grid=_output_grid(s, surface, dem),
        crs=crs,
        path=path,
        release_polygons=release_outlines,
        structure_outlines=built.outlines,
        warnings=notes,
        release_top=float(anchor[:, -1].max()),
        inflows=inflows,
        inflow_particles=sum(b[2].size for b in buffers),
        inflow_ids=np.concatenate([b[2] for b in buffers]) if buffers else None,
        inflow_velocity=np.concatenate([b[1] for b in buffers]) if buffers else None,
    )
    top = anchor[np.argmax(anchor[:, -1])][None, :-1]
    geo.release_start = float(path_coordinate(path, top)[0])
    for note in notes:
        log.warning(note)
    return geo


def _check_fits(s: Scenario, base: Surface) -> None:
    """The lattice fits on the terrain; a periodic width is a whole number of spacings."""
    l0 = s.numerics.spacing_m
    xmin, xmax, ymin, ymax = base.extent()
    spans = [xmax - xmin] + ([ymax - ymin] if s.dimension == 3 else [])
    if not min(spans) >= 0.5 * l0:
        size = " × ".join(f"{v:.4g}" for v in spans)
        raise ScenarioError(
            f"numerics.spacing_m = {l0} m is larger than the terrain ({size} m): no "
            "lattice column fits on it"
        )
    if "y" in s.domain.periodic:
        check_periodic_width(s, ymax)


def _check_probes(s: Scenario, surface: Surface) -> None:
    """Each probe lies over the terrain (plan inside the surface, where it has data)
    and not deeper under the bed than its radius (it would reach no particle)."""
    dim = s.dimension
    xmin, xmax, ymin, ymax = surface.extent()
    height = _base_fn(surface, dim)
    for i, pr in enumerate(s.probes):
        plan, z = pr.point_m[: dim - 1], pr.point_m[-1]
        inside = xmin <= plan[0] <= xmax and (dim == 2 or ymin <= plan[1] <= ymax)
        with np.errstate(invalid="ignore"):
            bed = float(np.ravel(height(plan[:1], plan[1:] if dim == 3 else None))[0])
        if not inside or not math.isfinite(bed):
            where = f"x ∈ [{xmin:.6g}, {xmax:.6g}]" + (
                f", y ∈ [{ymin:.6g}, {ymax:.6g}]" if dim == 3 else ""
            )
            raise ScenarioError(
                f"probes.{i}.point_m ({pr.name}): {pr.point_m} lies outside the terrain "
                f"({where} m, where the surface has data)"
            )
        radius = pr.radius_m or s.numerics.re_density * s.numerics.spacing_m
        if z < bed - radius:
            raise ScenarioError(
                f"probes.{i}.point_m ({pr.name}): z = {z:g} m is {bed - z:.4g} m under the "
                f"bed (z = {bed:.6g} m there), deeper than its radius {radius:.4g} m"
            )


def _release_polygons(s: Scenario) -> list[tuple[int, list, object, str]]:
    """(release index, [(polygon, thickness)], CRS, source) of each polygon release."""
    out = []
    for i, r in enumerate(s.release):
        if r.kind == "layer" and (r.file or r.coordinates_m):
            pairs, rcrs, src = _polygons(r, f"release[{i}]")
            out.append((i, pairs, rcrs, src))
    return out


@dataclass
class _BuiltStructures:
    """The particles of piles and walls (with their structure index), the outlines for
    maps, the footprints the terrain walls leave out, and which dam raises the bed."""

    parts: list[StructureParticles]
    ids: list[int]
    outlines: list
    footprints: list
    structure_of: Callable


def _build_structures(
    s: Scenario, solids, dams, base: Surface, surface: Surface, layers: int, notes
) -> _BuiltStructures:
    """Piles and guide walls standing on ``surface`` (the bed, raised by the dams)."""
    l0 = s.numerics.spacing_m
    height = _base_fn(_uncut(surface), s.dimension)
    built = _BuiltStructures([], [], [], [], lambda x, y: None)
    for i, solid in solids:
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if isinstance(solid, PileRow):
                    # Structures stand on the intact terrain (no particles below ground):
                    # cutting the bed under a footprint leaves porous corners at its faces.
                    p = solid.particles(l0, height, 0.0, s.numerics.wall_layers)
                    built.outlines.extend(solid.footprints())
                else:
                    # A guide wall reaches below ground and the terrain inside its body is
                    # left out, so the corner at its foot is closed (the face is vertical
                    # and across-slope layers are not slanted there).
                    p = solid.particles(l0, height, layers * l0, layers, s.numerics.wall_layers)
                    built.outlines.append(LineString(solid.line))
                    built.footprints.append(solid.footprint(l0, layers))
            for w in caught:
                notes.append(f"structures[{i}] ({s.structures[i].name}): {w.message}")
        except (StructureError, ValueError) as exc:
            raise ScenarioError(f"structures[{i}] ({s.structures[i].name}): {exc}") from None
        built.parts.append(p)
        built.ids.append(i)

    def structure_of(x, y):
        out = np.full(np.size(x), -1, dtype=np.int32)
        if not dams:
            return out
        b = base.height(x, y)
        for i, d in dams:
            top = d.surface(x, y, base.height)
            out[np.nan_to_num(top, nan=-np.inf) > b + 1e-6] = i
        return out

    built.structure_of = structure_of
    for _i, d in dams:
        try:
            built.outlines.append(d.footprint(base.height, l0))
        except Exception:  # an outline is only for maps
            built.outlines.append(LineString(d.crest[:, :2]))
    return built


#: The erodible cover's thickness (m, normal to the slope) where neither
#: erodible.thickness_m nor the file's thickness attribute gives one.
COVER_THICKNESS_M = 0.25


@dataclass
class _CoverInput:
    """The erodible cover as the scenario gives it, before anything is built: its
    ``parts`` (polygon or None for the whole terrain / erodible.x_m, thickness in m, the
    key or attribute the thickness comes from), the file's CRS and the source named in
    messages."""

    parts: list[tuple[Polygon | None, float, str]]
    crs: object
    source: str


def _cover_input(s: Scenario, notes: list[str]) -> _CoverInput:
    """The erodible cover's polygons and their thickness (m): from erodible.file (AvaFrame
    ENT: a thickness attribute per polygon), erodible.coordinates_m, or the whole terrain
    / erodible.x_m; the thickness is erodible.thickness_m where given, else the file's
    attribute, else COVER_THICKNESS_M (with a note)."""
    e = s.erodible
    if e.file:
        try:
            features, crs = read_features(e.file)
        except GisError as exc:
            raise ScenarioError(f"erodible.file: {exc}") from None
        return _CoverInput(_cover_thickness(e, features, notes), crs, e.file)
    thickness, key = e.thickness_m, "erodible.thickness_m"
    if thickness is None:
        thickness, key = COVER_THICKNESS_M, "erodible.thickness_m (not set: the default)"
        notes.append(
            f"erodible.thickness_m is not set and no file gives a thickness: the erodible "
            f"cover is {thickness:g} m thick"
        )
    if e.coordinates_m:
        try:
            poly = inline_polygon(e.coordinates_m, source="erodible.coordinates_m")
        except GisError as exc:
            raise ScenarioError(str(exc)) from None
        return _CoverInput([(poly, thickness, key)], None, "erodible.coordinates_m")
    return _CoverInput([(None, thickness, key)], None, "erodible")


def _cover_thickness(e, features: list, notes: list[str]) -> list[tuple[Polygon, float, str]]:
    """(polygon, thickness m, where it comes from) of each polygon of erodible.file:
    erodible.thickness_m where given (a note names the file's values it overrides), else
    the feature's erodible.thickness_attribute value, else COVER_THICKNESS_M (a note
    names the features). MultiPolygons are split into their parts."""
    src, attr, key = e.file, e.thickness_attribute, e.thickness_m
    where = f"erodible.file ({src})"
    for i, f in enumerate(features):
        if not isinstance(f.geometry, Polygon | MultiPolygon):
            kind = "an empty shape" if f.geometry is None else f"a {f.geometry.geom_type}"
            raise ScenarioError(
                f"{where}: feature #{i} (counting from 0) is {kind}; an erodible area "
                "must be a polygon"
            )
    missing = {i for i, f in enumerate(features) if attribute_value(f.attributes, attr) is None}
    try:
        pairs = release_thickness(
            features, key if key is not None else COVER_THICKNESS_M, attr, source=where
        )
    except GisError as exc:  # names the file, the feature and the attribute
        raise ScenarioError(str(exc)) from None
    if key is not None:
        other = sorted({t for _, t in pairs if abs(t - key) > 1e-9 * key})
        if other:
            values = ", ".join(f"{t:g}" for t in other)
            notes.append(
                f"erodible.thickness_m = {key:g} m overrides the '{attr}' attribute of {src} "
                f"({values} m): the erodible cover is {key:g} m thick"
            )
        return [(p, float(key), "erodible.thickness_m") for p, _ in pairs]
    # the feature of each polygon (release_thickness splits MultiPolygons into parts)
    owner = [
        i
        for i, f in enumerate(features)
        for _ in (f.geometry.geoms if isinstance(f.geometry, MultiPolygon) else [f.geometry])
    ]
    label = f"the '{attr}' attribute of {src}"
    fallback = f"erodible.thickness_m (not set; {src} has no '{attr}' value: the default)"
    out = [
        (p, float(t), fallback if i in missing else label)
        for (p, t), i in zip(pairs, owner, strict=True)
    ]
    if missing:
        first = sorted(missing)[:10]
        shown = ", ".join(f"#{i}" for i in first) + (" …" if len(missing) > 10 else "")
        notes.append(
            f"erodible: {len(missing)} of the {len(features)} features of {src} ({shown}, "
            f"counting from 0) have no '{attr}' value and erodible.thickness_m is not set: "
            f"the erodible cover is {COVER_THICKNESS_M:g} m thick there"
        )
    counts: dict[float, int] = {}
    for _, t, source in out:
        if source == label:
            counts[t] = counts.get(t, 0) + 1
    if counts:
        given = ", ".join(
            f"{t:g} m ({n} polygon{'s' if n > 1 else ''})" for t, n in sorted(counts.items())
        )
        notes.append(f"erodible: the cover's thickness is {label}: {given}")
    return out


@dataclass
class _CoverPart:
    """The erodible cover of one thickness: ``layers`` particle layers over ``region``
    (the union of its polygons; None: the whole terrain, or erodible.x_m = ``x_m``)."""

    layers: int
    region: object = None
    x_m: tuple[float, float] | None = None

    def inside(self, plan: np.ndarray) -> np.ndarray:
        """Whether plan points (m, (x, y); y = 0 in 2D) lie in the part."""
        if self.region is not None:
            return shapely.contains_xy(self.region, plan[:, 0], plan[:, 1])
        if self.x_m is not None:
            return (plan[:, 0] >= self.x_m[0]) & (plan[:, 0] < self.x_m[1])
        return np.ones(plan.shape[0], bool)

    def plan_box(self, extent, spacing: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """The plan box (m) whose lattice columns can hold a particle of the part: its
        bounds widened by (layers + 1) · l0 (a layered particle lies within
        (layers − ½) · l0 · sinθ of its column's foot, in plan), within the terrain's
        ``extent`` (xmin, xmax, ymin, ymax)."""
        xmin, xmax, ymin, ymax = extent
        lo = np.array([xmin, ymin][: dim - 1], float)
        hi = np.array([xmax, ymax][: dim - 1], float)
        reach = (self.layers + 1) * spacing
        if self.region is not None:
            b = self.region.bounds
            lo = np.maximum(lo, np.array(b[:2][: dim - 1]) - reach)
            hi = np.minimum(hi, np.array(b[2:][: dim - 1]) + reach)
        elif self.x_m is not None:
            lo[0] = max(lo[0], self.x_m[0] - reach)
            hi[0] = min(hi[0], self.x_m[1] + reach)
        return lo, hi


def _cover_parts(s: Scenario, cover: _CoverInput, count: Callable) -> list[_CoverPart]:
    """The cover's parts, one per number of layers (``count(thickness m, where)``), the
    thinnest first; polygons with the same number of layers are one part."""
    by_layers: dict = {}
    for poly, thickness, where in cover.parts:
        by_layers.setdefault(count(thickness, where), []).append(poly)
    x_m = tuple(s.erodible.x_m) if s.erodible.x_m is not None else None
    out = []
    for n in sorted(by_layers):
        polys = by_layers[n]
        if polys[0] is None:
            out.append(_CoverPart(n, None, x_m))
            continue
        region = shapely.union_all(polys)
        shapely.prepare(region)
        out.append(_CoverPart(n, region))
    return out


@dataclass
class _Cover:
    """The erodible snow cover: its particles (position, depth) and its parts (one per
    number of layers, the thinnest first)."""

    position: np.ndarray | None = None
    depth: np.ndarray | None = None
    parts: list[_CoverPart] = field(default_factory=list)

    def layers_at(self, plan: np.ndarray) -> np.ndarray:
        """The cover's number of particle layers at plan points (m; 0: no cover there);
        where parts overlap, the thickest."""
        out = np.zeros(plan.shape[0], int)
        for part in self.parts:  # the thinnest first: a thicker part overrides it
            out[part.inside(plan)] = part.layers
        return out


def _build_cover(
    s: Scenario, cover: _CoverInput | None, lattice: SurfaceLattice, files_crs: list, notes
) -> _Cover:
    """Layers of erodible particles over the whole terrain, an x interval or the cover
    polygons, layers = thickness / l0 per polygon (the thickest where they overlap). Each
    part is laid only over its plan box (:meth:`_CoverPart.plan_box`), so the cost follows
    the cover's area, not the terrain's; the particles are those of layers over the whole
    terrain kept inside the part."""
    if cover is None:
        return _Cover()
    l0, dim, e = s.numerics.spacing_m, s.dimension, s.erodible
    if cover.crs is not None or e.file:
        files_crs.append((cover.source, cover.crs))
    out = _Cover(parts=_cover_parts(s, cover, lambda t, where: _layers(t, l0, where, notes)))
    extent = lattice.surface.extent()
    position, depth = [], []
    for part in out.parts:
        lo, hi = part.plan_box(extent, l0, dim)
        lay = lattice.layers(lo, hi, 1, part.layers, above=True, every_step=True)
        keep = out.layers_at(_plan(lay.position, dim)) == part.layers
        position.append(lay.position[keep])
        depth.append((part.layers - lay.layer[keep] + 0.5) * l0)
    out.position = np.concatenate(position)
    out.depth = np.concatenate(depth)
    return out


def _run_crs(s: Scenario, dem, crs, files_crs: list, releases, notes):
    """The run's CRS: the DEM's, checked against every vector file's (docs/gis.md)."""
    for i, _, rcrs, src in releases:
        if s.release[i].file:
            files_crs.append((src, rcrs))
    if dem is not None and files_crs:
        try:
            crs, more = resolve_crs(dem, files_crs)
        except GisError as exc:
            raise ScenarioError(str(exc)) from None
        notes.extend(more)
    return crs


def _build_releases(s, lattice, surface, dem, releases, cover: _Cover, built, notes):
    """The fluid particles of every release (layers above the bed, or above the cover
    where it lies) and their outlines; refuses an empty release and one that a
    structure stands in."""
    l0 = s.numerics.spacing_m
    pairs_of = {i: pairs for i, pairs, _, _ in releases}
    blocks, outlines = [], []
    for i, r in enumerate(s.release):
        where = f"release[{i}]"
        pairs = pairs_of.get(i)
        pts, polys = _release_particles(s, r, where, lattice, (surface, dem), pairs, cover, notes)
        outlines.extend(polys)
        if pts.shape[0] == 0:
            raise ScenarioError(
                f"{where}: holds no particle at numerics.spacing_m = {l0} m (is it on the "
                "terrain, and thicker than half a spacing?)"
            )
        for p_i, sp in zip(built.ids, built.parts, strict=True):
            if sp.n and _overlaps(sp.position, pts, 0.75 * l0):
                raise ScenarioError(
                    f"structures[{p_i}] ({s.structures[p_i].name}) stands inside {where}: "
                    "move the structure or the release"
                )
        blocks.append(pts)
    return np.concatenate(blocks) if blocks else np.zeros((0, s.dimension)), outlines


def _release_particles(s, r, where, lattice, terrain, pairs, cover: _Cover, notes):
    """(particles, outlines) of one release: a box, an x(/y) interval or the polygons
    ``pairs`` [(polygon, thickness)]; ``terrain``: (surface, DEM or None)."""
    l0, dim = s.numerics.spacing_m, s.dimension
    surface, dem = terrain
    fill = (cover,)
    if r.kind == "box":
        lo, hi = np.asarray(r.min_m, float), np.asarray(r.max_m, float)
        pts = _layer_fill(lattice, lo[:-1], hi[:-1], 1, 10**6, *fill)
        pts = pts[(pts[:, -1] >= lo[-1]) & (pts[:, -1] < hi[-1])]
        return pts, [box(lo[0], lo[1], hi[0], hi[1]) if dim == 3 else None]
    if r.x_m is not None:
        n = _layers(r.thickness_m, l0, f"{where}.thickness_m", notes)
        lo = np.array([r.x_m[0]] + ([r.y_m[0]] if dim == 3 else []))
        hi = np.array([r.x_m[1]] + ([r.y_m[1]] if dim == 3 else []))
        pts = _layer_fill(lattice, lo, hi, 1, n, *fill)
        return pts, ([box(lo[0], lo[1], hi[0], hi[1])] if dim == 3 else [])
    blocks, polys = [], []
    for k, (poly, thick) in enumerate(pairs):
        if thick is None:
            raise ScenarioError(f"{where}: feature {k} has no thickness")
        _check_inside(poly, surface, dem, f"{where} feature {k}")
        bx = np.array(poly.bounds)
        n = _layers(thick, l0, f"{where} feature {k} thickness", notes)
        pts = _layer_fill(lattice, bx[:2], bx[2:] + 1e-9, 1, n, *fill)
        plan = _plan(pts, dim)
        blocks.append(pts[shapely.contains_xy(poly, plan[:, 0], plan[:, 1])])
        polys.append(poly)
    return (np.concatenate(blocks) if blocks else np.zeros((0, dim))), polys


def _static_particles(s: Scenario, built: _BuiltStructures, cover: _Cover):
    """(position, kind, depth, structure index) of the structures' particles, then the
    cover's, less the cover within 0.75 l0 of a structure."""
    l0, dim = s.numerics.spacing_m, s.dimension
    pos, kind, depth, owner = [], [], [], []
    struct = StructureParticles.concatenate(built.parts) if built.parts else None
    if struct is not None and struct.n:
        pos.append(struct.position)
        kind.append(struct.kind.astype(np.int8))
        depth.append(struct.depth)
        owner.append(
            np.concatenate(
                [np.full(p.n, i, np.int32) for i, p in zip(built.ids, built.parts, strict=True)]
            )
        )
    if cover.position is not None:
        n = cover.position.shape[0]
        pos.append(cover.position)
        kind.append(np.full(n, Kind.ERODIBLE, np.int8))
        depth.append(cover.depth)
        owner.append(np.full(n, -1, np.int32))
    if not pos:
        return np.zeros((0, dim)), np.zeros(0, np.int8), np.zeros(0), np.zeros(0, np.int32)
    sp, sk, sd, ss = (np.concatenate(a) for a in (pos, kind, depth, owner))
    if struct is not None and struct.n and np.any(sk == Kind.ERODIBLE):
        cov = sk == Kind.ERODIBLE
        hit = np.zeros(sp.shape[0], bool)
        hit[cov] = _near(struct.position, sp[cov], 0.75 * l0)
        sp, sk, sd, ss = sp[~hit], sk[~hit], sd[~hit], ss[~hit]
    return sp, sk, sd, ss


# -- sizes, estimated before anything is built ------------------------------------------

#: Bytes per element of the arrays that building a block of layered particles makes
#: (columns, positions, normals, layer indices and their copies), per coordinate.
_LAYER_BYTES = 8 * 6


def dem_size(s: Scenario) -> list[SizePart]:
    """The DEM's grid as read (from the file's header, before reading it); nothing when
    the header cannot be read (read_dem then says what is wrong with the file)."""
    surf = s.domain.surface
    if surf.kind != "dem":
        return []
    try:
        with rasterio.open(surf.path) as ds:
            rows, cols = float(ds.height), float(ds.width)
            dx, dy = abs(ds.transform.a), abs(ds.transform.e)
            if surf.crop_m and dx > 0 and dy > 0:
                x0, y0, x1, y1 = surf.crop_m
                b = ds.bounds
                cols = min(cols, max(0.0, (min(x1, b.right) - max(x0, b.left)) / dx + 2))
                rows = min(rows, max(0.0, (min(y1, b.top) - max(y0, b.bottom)) / dy + 2))
    except (rasterio.errors.RasterioError, OSError, ValueError, TypeError):
        return []
    # data, its south-up copy, the surface's copy, no-data mask and the output rasters
    return [
        SizePart(
            f"the DEM ({rows:.0f} × {cols:.0f} cells, domain.surface.path)",
            0.0,
            rows * cols * 8 * 10,
        )
    ]


def _length(t: np.ndarray, h: np.ndarray) -> float:
    dh = np.nan_to_num(np.diff(h), nan=0.0, posinf=0.0, neginf=0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.sum(np.hypot(np.diff(t), dh)))


def _clip_box(surface: Surface, lo, hi, dim: int):
    """A plan box [lo, hi] clipped to the surface's extent; None when empty."""
    xmin, xmax, ymin, ymax = surface.extent()
    lo = np.maximum(np.asarray(lo, float)[: dim - 1], [xmin, ymin][: dim - 1])
    hi = np.minimum(np.asarray(hi, float)[: dim - 1], [xmax, ymax][: dim - 1])
    return None if np.any(hi <= lo) else (lo, hi)


def _column_count(surface: Surface, lo, hi, spacing: float, dim: int) -> float:
    """Columns of the surface-fitted lattice over the plan box [lo, hi]: the arc lengths
    across it (sampled on a few lines) over l0."""
    box = _clip_box(surface, lo, hi, dim)
    if box is None:
        return 0.0
    lo, hi = box
    xs = np.linspace(lo[0], hi[0], 129)
    if dim == 2:
        return _length(xs, surface.height(xs)) / spacing
    ys = np.linspace(lo[1], hi[1], 129)
    ax = max(_length(xs, surface.height(xs, np.full_like(xs, y))) for y in ys[::32])
    ay = max(_length(ys, surface.height(np.full_like(ys, x), ys)) for x in xs[::32])
    return (ax / spacing) * (ay / spacing)


def _height_range(surface: Surface, lo, hi, dim: int) -> tuple[float, float]:
    box = _clip_box(surface, lo, hi, dim)
    if box is None:
        return 0.0, 0.0
    lo, hi = box
    xs = np.linspace(lo[0], hi[0], 33)
    if dim == 2:
        h = surface.height(xs)
    else:
        xx, yy = np.meshgrid(xs, np.linspace(lo[1], hi[1], 33))
        h = surface.height(xx.ravel(), yy.ravel())
    h = h[np.isfinite(h)]
    return (float(h.min()), float(h.max())) if h.size else (0.0, 0.0)


def _count_layers(thickness: float, spacing: float) -> float:
    with np.errstate(over="ignore"):
        return float(max(1.0, np.rint(thickness / spacing)))


def terrain_size(
    s: Scenario,
    surface: Surface,
    dem: Raster | None,
    layers: int,
    margin: float,
    solids: list,
    cover: _CoverInput | None,
    release_pairs: dict,
) -> list[SizePart]:
    """What building a terrain run allocates, estimated from the surface and the shapes
    before any lattice array is made: the lattice tables over the terrain, the output
    grid, the releases, the terrain walls near them, the erodible cover and the
    structures (particles counted as the builder makes them; an estimate)."""
    with np.errstate(all="ignore"):  # absurd sizes overflow to inf: check_size refuses them
        return _terrain_size(s, surface, dem, layers, margin, solids, cover, release_pairs)


def _terrain_size(s, surface, dem, layers, margin, solids, cover, release_pairs):
    l0, dim = s.numerics.spacing_m, s.dimension
    parts = _table_sizes(s, surface, dem)
    cover_parts = _cover_parts(s, cover, lambda t, _: _count_layers(t, l0)) if cover else []
    release_cols, wall_count = 0.0, 0.0
    for i, r in enumerate(s.release):
        part, boxes, cols = _release_size(s, i, r, surface, release_pairs, len(cover_parts))
        parts.append(part)
        release_cols += cols
        wall_count += _walls_near(s, surface, boxes, margin) * layers
    parts.append(
        SizePart("terrain walls near the release", wall_count, wall_count * dim * _LAYER_BYTES)
    )
    parts.append(_tiles_size(s, margin, release_cols))
    if cover_parts:
        parts.append(_cover_size(s, surface, cover_parts))
    parts += [_structure_size(s, i, solid, layers) for i, solid in solids]
    return parts


def _table_sizes(s, surface, dem) -> list[SizePart]:
    """The surface lattice's lookup tables and the output rasters (unless they are the
    DEM's own grid)."""
    l0, dim = s.numerics.spacing_m, s.dimension
    xmin, xmax, ymin, ymax = surface.extent()
    step = min(dem.cell_size) if dem is not None else l0 / 2
    with np.errstate(over="ignore"):
        nx = np.ceil((xmax - xmin) / step) + 1
        ny = np.ceil((ymax - ymin) / step) + 1 if dim == 3 else 1.0
    parts = [
        SizePart(
            f"the terrain's lattice tables ({_n(nx)} × {_n(ny)} points {step:.3g} m apart "
            "over domain.surface; analytic surfaces: numerics.spacing_m / 2)",
            0.0,
            nx * ny * 8 * 16,
        )
    ]
    if dem is None or s.output.raster_cell_m is not None:
        cell = s.output.raster_cell_m or 2 * l0
        with np.errstate(over="ignore"):
            cols = np.ceil((xmax - xmin) / cell)
            rows = np.ceil((ymax - ymin) / cell) if dim == 3 else 1.0
        parts.append(
            SizePart(
                f"the output rasters ({_n(rows)} × {_n(cols)} cells of {cell:.3g} m, "
                "output.raster_cell_m)",
                0.0,
                rows * cols * 8 * 12,
            )
        )
    return parts


def _release_size(s, i, r, surface, release_pairs, cover_parts: int):
    """(size of release[i], its plan boxes, its lattice columns); ``cover_parts``: the
    cover's numbers of layers (the release's layers are made once more for each)."""
    l0, dim = s.numerics.spacing_m, s.dimension
    twice = 1.0 + cover_parts
    if r.kind == "box":
        xmin, xmax, ymin, ymax = surface.extent()
        hmin, hmax = _height_range(surface, [xmin, ymin][: dim - 1], [xmax, ymax][: dim - 1], dim)
        lo, hi = r.min_m[:-1], r.max_m[:-1]
        last = min(np.ceil((hmax - hmin + 1.0) / l0) + 1, 4000)
        blo, bhi = _height_range(surface, lo, hi, dim)
        with np.errstate(over="ignore", invalid="ignore"):
            inside = (min(r.max_m[-1], bhi + last * l0) - max(r.min_m[-1], blo)) / l0
        count = _column_count(surface, lo, hi, l0, dim)
        part = SizePart(
            f"release[{i}]",
            count * float(np.clip(inside, 0, last)),
            count * last * dim * _LAYER_BYTES * twice,
        )
        return part, [(lo, hi)], count
    if r.x_m is not None:
        lo = [r.x_m[0]] + ([r.y_m[0]] if dim == 3 else [])
        hi = [r.x_m[1]] + ([r.y_m[1]] if dim == 3 else [])
        shapes = [(lo, hi, _count_layers(r.thickness_m, l0), 1.0)]
    else:
        shapes = []
        for poly, thick in release_pairs.get(i, []):
            if thick is None or poly.is_empty:
                continue
            x0, y0, x1, y1 = poly.bounds
            area = (x1 - x0) * (y1 - y0)
            frac = poly.area / area if area > 0 else 1.0
            shapes.append(([x0, y0], [x1, y1], _count_layers(thick, l0), frac))
    count = built = columns = 0.0
    for lo, hi, n, frac in shapes:
        cols = _column_count(surface, lo, hi, l0, dim)
        columns += cols
        count += cols * n * frac
        built += cols * n * dim * _LAYER_BYTES * twice
    return SizePart(f"release[{i}]", count, built), [(lo, hi) for lo, hi, _, _ in shapes], columns


def _walls_near(s, surface, boxes, margin) -> float:
    """Lattice columns of the terrain walls within the margin (and half a tile) of the
    release's boxes (across the whole width when periodic)."""
    l0, dim = s.numerics.spacing_m, s.dimension
    reach = margin + 0.5 * s.domain.tile_cells * l0
    _, _, ymin, ymax = surface.extent()
    columns = 0.0
    for lo, hi in boxes:
        lo = np.asarray(lo[: dim - 1], float) - reach
        hi = np.asarray(hi[: dim - 1], float) + reach
        if "y" in s.domain.periodic:
            lo[1], hi[1] = ymin, ymax
        columns += _column_count(surface, lo, hi, l0, dim)
    return columns


def _tiles_size(s, margin, release_cols) -> SizePart:
    """The tiles within the margin of each fluid particle's tile."""
    dim = s.dimension
    tile = s.domain.tile_cells * s.numerics.spacing_m
    periodic = "y" in s.domain.periodic
    with np.errstate(over="ignore"):
        offsets = (2 * np.ceil(margin / tile) + 1) ** (1 if periodic or dim == 2 else 2)
        base_tiles = max(1.0, release_cols / s.domain.tile_cells ** (dim - 1))
    return SizePart(
        "the terrain tiles within the neighbour margin (numerics.neighbor_skin)",
        0.0,
        offsets * base_tiles * 8 * 2 * 4,
    )


def _cover_size(s, surface, cover_parts: list[_CoverPart]) -> SizePart:
    """The erodible cover: each part's layers over the lattice columns of its plan box
    (the box the builder lays them over), times the fraction of the box it covers."""
    l0, dim = s.numerics.spacing_m, s.dimension
    count = built = 0.0
    for part in cover_parts:
        lo, hi = part.plan_box(surface.extent(), l0, dim)
        cols = _column_count(surface, lo, hi, l0, dim)
        frac = 1.0
        if part.region is not None and dim == 3 and np.all(hi > lo):
            plan = box(lo[0], lo[1], hi[0], hi[1])
            frac = min(1.0, part.region.intersection(plan).area / max(plan.area, 1e-300))
        elif part.x_m is not None:
            inside = min(part.x_m[1], hi[0]) - max(part.x_m[0], lo[0])
            frac = max(0.0, inside) / max(hi[0] - lo[0], 1e-300)
        count += cols * part.layers * frac
        built += cols * part.layers * dim * _LAYER_BYTES
    return SizePart("the erodible cover (erodible: its thickness over its area)", count, built)


def _structure_size(s, i, solid, layers) -> SizePart:
    """A pile row (piles × cross-section × height) or a guide wall (length × layers)."""
    l0 = s.numerics.spacing_m
    label = f"structures[{i}] ({s.structures[i].name})"
    up = max(1.0, math.floor(solid.height / l0 + 0.5))
    if isinstance(solid, PileRow):
        across = max(1.0, float(np.rint(solid.width / l0)))
        per = across * across * (math.pi / 4 if solid.shape == "round" else 1.0)
        count = float(solid.n_piles) * per * up
    else:
        line = np.asarray(solid.line, float)
        length = float(np.sum(np.hypot(*(line[1:] - line[:-1]).T)))
        count = length / l0 * layers * (up + layers)
    return SizePart(label, count, count * 8 * 16)


def _n(value: float) -> str:
    return f"{value:.0f}" if value < 1e15 else f"{value:.3g}"


def _layers(thickness: float, spacing: float, where: str, notes: list[str]) -> int:
    """Whole particle layers for a thickness (at least one); a note when it rounds by more
    than 5 % (the represented thickness is what the volume and the rasters see)."""
    n = max(1, int(round(thickness / spacing)))
    if abs(n * spacing - thickness) > 0.05 * thickness:
        note = (
            f"{where} = {thickness:g} m is represented by {n} layer(s) of l0 = {spacing:g} m "
            f"= {n * spacing:g} m"
        )
        if note not in notes:
            notes.append(note)
    return n


def _prepared(geoms: list):
    if not geoms:
        return None
    g = shapely.union_all(geoms)
    shapely.prepare(g)
    return g


def _plan(position: np.ndarray, dim: int) -> np.ndarray:
    """(x, y) of particles (y = 0 in 2D), for filtering by polygons: a layered particle's
    own plan position is within layers·l0·sinθ of its column's foot, close enough."""
    if dim == 3:
        return position[:, :2]
    return np.column_stack([position[:, 0], np.zeros(len(position))])


def _layer_fill(lattice, lo, hi, first: int, last: int, cover: _Cover) -> np.ndarray:
    """Release layers first..last above the bed over the plan box [lo, hi) (m); where the
    cover lies they start above it (above its own number of layers at each place)."""
    if last >= 10**6:  # a box: as many layers as fit below its top
        span = float(np.nanmax(lattice.h) - np.nanmin(lattice.h)) + 1.0
        last = int(np.ceil(span / lattice.spacing)) + 1
        last = min(last, 4000)
    if not cover.parts:
        return lattice.layers(lo, hi, first, last, above=True).position
    bare = lattice.layers(lo, hi, first, last, above=True)
    blocks = [bare.position[cover.layers_at(_plan(bare.position, lattice.dim)) == 0]]
    for part in cover.parts:
        n = part.layers
        covered = lattice.layers(lo, hi, first + n, last + n, above=True)
        blocks.append(covered.position[cover.layers_at(_plan(covered.position, lattice.dim)) == n])
    return np.concatenate(blocks)


def _check_inside(poly, surface: Surface, dem: Raster | None, where: str) -> None:
    xmin, xmax, ymin, ymax = surface.extent()
    if not box(xmin, ymin, xmax, ymax).contains(poly):
        b = [round(v, 3) for v in poly.bounds]
        raise ScenarioError(
            f"{where}: the release polygon {b} is not inside the terrain "
            f"[{xmin:.3f}, {ymin:.3f}, {xmax:.3f}, {ymax:.3f}] m"
        )
    if dem is not None:
        xs = np.linspace(poly.bounds[0], poly.bounds[2], 40)
        ys = np.linspace(poly.bounds[1], poly.bounds[3], 40)
        xx, yy = np.meshgrid(xs, ys)
        inside = shapely.contains_xy(poly, xx.ravel(), yy.ravel())
        h = surface.height(xx.ravel()[inside], yy.ravel()[inside])
        if np.any(~np.isfinite(h)):
            raise ScenarioError(
                f"{where}: part of the release lies over no-data cells of the DEM "
                f"({int(np.sum(~np.isfinite(h)))} of {h.size} sample points)"
            )


def _near(a: np.ndarray, b: np.ndarray, radius: float) -> np.ndarray:
    """For each point of b, whether a point of a lies within radius."""
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros(b.shape[0], bool)
    d, _ = cKDTree(a).query(b, k=1, distance_upper_bound=radius)
    return np.isfinite(d)


def _overlaps(a: np.ndarray, b: np.ndarray, radius: float) -> bool:
    return bool(_near(a, b, radius).any())


def _lay_buffers(s: Scenario, inflows, fluid: np.ndarray, static) -> None:
    """Lay each inflow's buffer on the snow cover; it may not overlap a release or a
    structure (docs/nesting.md). Then the cover under the buffers becomes bed
    (_fix_cover_under_buffers, in place). ``static``: (positions, kinds) of the static
    particles."""
    l0 = s.numerics.spacing_m
    position, kind = static
    cover = position[kind == Kind.ERODIBLE]
    for i, f in enumerate(inflows):
        f.lay_on(cover)
        zone = f.footprint()
        for what, pts in (("a release", fluid), ("a structure or the snow cover", position)):
            if _overlaps(pts, zone, 0.75 * l0):
                raise ScenarioError(
                    f"inflows.{i} ({f.name}): its buffer zone ({f.buffer:.3g} m upstream of "
                    f"the line) overlaps {what}; move the line, or the release or structure"
                )
    _fix_cover_under_buffers(s, inflows, position, kind)


def _fix_cover_under_buffers(s: Scenario, inflows, position, kind) -> None:
    """The snow cover under an inflow's buffer is bed, not cover: its kind becomes WALL
    (in place), so that it is never eroded, and each inflow counts its share
    (``cover_as_bed``, in run.json; docs/nesting.md, "The cover under the buffer"). The
    parent's flow through the line already holds the snow it entrained above the line; a
    child that eroded the cover under its buffer as well took that snow in twice
    (measured: 0.81 m³, half of the child's surplus at the pile line in
    examples/nest_piles). "Under the buffer": upstream of the line by less than the
    buffer's length along the bed plus one l0, and within one l0 of the line's ends."""
    l0, dim = s.numerics.spacing_m, s.dimension
    cover = kind == Kind.ERODIBLE
    for f in inflows:
        signed, along = f.gate.frame(position[:, : dim - 1], dim)
        margin = l0 / f.gate.length if dim == 3 else 0.0
        under = (
            cover
            & (signed < 0.0)
            & (signed > -(f.buffer + l0))
            & (along > -margin)
            & (along < 1.0 + margin)
        )
        kind[under] = Kind.WALL
        cover &= ~under
        f.cover_as_bed = int(under.sum())


def _gates(s: Scenario, fluid: np.ndarray) -> list[GateLine]:
    """Gate lines, oriented so that the release lies upstream (a particle counts when it
    crosses away from the release side, whichever way the line was drawn)."""
    out = []
    for i, g in enumerate(s.gates):
        if s.dimension == 2:
            line = GateLine.at_x(g.name, g.x_m).line
        else:
            line = np.asarray(g.line_m, float)
            a, b = line
            c = fluid[:, :2].mean(axis=0)
            side = (b[1] - a[1]) * (c[0] - a[0]) - (b[0] - a[0]) * (c[1] - a[1])
            if side > 0:  # the release is on the counting (downstream) side: flip
                line = line[::-1].copy()
        gate = GateLine(g.name, line, g.hydrograph_segments, g.outflow)
        if g.outflow:
            _check_upstream(gate, fluid, s.dimension, i)
        out.append(gate)
    return out


def _check_upstream(gate: GateLine, fluid: np.ndarray, dim: int, i: int) -> None:
    """An outflow section must have all the released fluid upstream of it (what is
    downstream would leave the run at the first step)."""
    side, along = gate.frame(fluid[:, : dim - 1], dim)
    below = (side >= 0) & ((along >= 0) & (along <= 1) if dim == 3 else True)
    if below.any():
        raise ScenarioError(
            f"gates.{i}.outflow ({gate.name}): {int(below.sum())} released particles lie "
            "downstream of the outflow line; move the line below the release"
        )


def _path(s: Scenario, fluid: np.ndarray, lattice: SurfaceLattice, dim: int) -> np.ndarray:
    """The path polyline (plan): given, from a file, or made (docs/terrain.md)."""
    if s.output.path_m:
        return np.asarray(s.output.path_m, float)[:, : dim - 1]
    if s.output.path_file:
        try:
            features, _ = read_features(s.output.path_file)
        except GisError as exc:
            raise ScenarioError(f"output.path_file: {exc}") from None
        lines = [f.geometry for f in features if isinstance(f.geometry, LineString)]
        if not lines:
            raise ScenarioError(f"output.path_file: {s.output.path_file} holds no line")
        return np.asarray(lines[0].coords, float)[:, :2]
    xmin, xmax, ymin, ymax = lattice.surface.extent()
    if dim == 2:
        return np.array([[xmin], [xmax]])
    if s.domain.surface.kind != "dem":
        yc = float(np.median(fluid[:, 1]))
        return np.array([[xmin, yc], [xmax, yc]])
    return steepest_descent(lattice, fluid[np.argmax(fluid[:, -1]), :2])
