"""The nested run's map (docs/nesting.md): the parent's peak flow thickness over the
whole terrain, the parent's path, and the child's window and feed line, so that a
reader of the child's report sees where the child sits in the parent's avalanche."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
from shapely.geometry import LineString, box

from nadare.analysis.maps import map_levels, plot_map
from nadare.geometry.grid import Raster
from nadare.geometry.terrain import Window
from nadare.geometry.terrain_geometry import TerrainGeometry
from nadare.io.gis import GisError, read_features
from nadare.scenario.schema import Scenario


def parent_field(parent: Path, name: str = "pft") -> tuple[Raster, np.ndarray]:
    """The parent's peak raster ``name`` (pft, ppr, …: its grid, and the values, NaN
    where dry), read from ``parent``/rasters/<name>.* (raises OSError or GisError)."""
    files = sorted((parent / "rasters").glob(f"{name}.*"))
    files = [f for f in files if f.suffix != ".prj"]
    if not files:
        raise OSError(f"{parent}: no rasters/{name}.* (was the parent run with output.figures?)")
    try:
        with rasterio.open(files[0]) as ds:
            data = ds.read(1).astype(float)
            grid = Raster(np.zeros_like(data), ds.transform, ds.crs, ds.driver)
    except rasterio.errors.RasterioError as exc:
        raise GisError(f"{files[0]}: {exc}") from None
    return grid, np.where(data > 0, data, np.nan)


def parent_path(parent: Path) -> LineString | None:
    """The parent's path (its path.geojson), or None when it wrote none."""
    try:
        features, _ = read_features(parent / "path.geojson")
    except (OSError, GisError):
        return None
    lines = [f.geometry for f in features if isinstance(f.geometry, LineString)]
    return lines[0] if lines else None


def draw_nest_map(out: Path, s: Scenario, terrain: TerrainGeometry) -> Path:
    """figures/map_nest.png of a 3D child: the parent's pft over the hillshade of the
    uncut terrain on the parent's grid, the parent's path (dashed), the child's window and
    its structures (solid), and the inflow lines."""
    parent = Path(s.nest.parent_out)
    grid, field = parent_field(parent)
    outlines, lines = _overlay(grid, terrain, "this run's window")
    path = parent_path(parent)
    if path is not None:
        lines.append((path, "white", "the parent's path"))
    title = f"{s.name}: parent's pft and path, this run's window"
    return plot_map(
        out,
        grid,
        field,
        title,
        "parent's pft (m)",
        levels=map_levels("pft", field, s.output.thickness_levels_m),
        outlines=outlines,
        lines=lines,
    )


def draw_parent_child_map(
    out: Path, s: Scenario, terrain: TerrainGeometry, grid: Raster, ppr: np.ndarray
) -> Path:
    """figures/map_ppr_nest.png: peak pressure (kPa) on one map, the parent's outside
    this run's window and this run's inside it (its ``ppr`` on ``grid``, sampled at the
    parent's cell centres), with the window, the structures and the inflow lines."""
    base, field = parent_field(Path(s.nest.parent_out), "ppr")
    window = _window_of(terrain)
    if window is not None:
        x0, x1, y0, y1 = terrain.surface.extent()
        gx, gy = np.meshgrid(base.x_centers, base.y_centers)
        inside = (gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1)
        mine = Raster(np.where(ppr > 0, ppr, 0.0), grid.transform, grid.crs, grid.driver)
        child = mine.value_at(gx[inside], gy[inside])
        field[inside] = np.where(child > 0, child, np.nan)
    outlines, lines = _overlay(base, terrain, "this run's window (nadare inside)")
    return plot_map(
        out,
        base,
        field,
        f"{s.name}: peak pressure, com1DFA outside the window, nadare inside",
        "ppr (kPa)",
        levels=map_levels("ppr", field, s.output.pressure_levels_kpa),
        outlines=outlines,
        lines=lines,
    )


def _overlay(grid: Raster, terrain: TerrainGeometry, window_label: str) -> tuple[list, list]:
    """Puts the uncut terrain's heights on ``grid`` (for the hillshade) and returns the
    outlines (structures, and the window labelled ``window_label``) and the inflow lines
    of a child's map."""
    whole = terrain.surface
    while hasattr(whole, "base"):  # the terrain without the window and the dams
        whole = whole.base
    gx, gy = np.meshgrid(grid.x_centers, grid.y_centers)
    grid.data = np.asarray(whole.height(gx.ravel(), gy.ravel()), float).reshape(gx.shape)
    outlines = []
    if _window_of(terrain) is not None:
        x0, x1, y0, y1 = terrain.surface.extent()
        outlines.append((box(x0, y0, x1, y1), "red", window_label))
    outlines += [(g, "black") for g in terrain.structure_outlines]
    lines = [(LineString(f.gate.line), "red", f"inflow '{f.name}'") for f in terrain.inflows]
    return outlines, lines


def _window_of(terrain: TerrainGeometry) -> Window | None:
    """The child's Window under its surface (under the dams' RaisedSurface), if any."""
    surface = terrain.surface
    while surface is not None and not isinstance(surface, Window):
        surface = getattr(surface, "base", None)
    return surface
