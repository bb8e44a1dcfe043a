"""GIS input/output: DEM rasters, vector features (shapefile, GeoJSON), CRS checks, outputs.

Conventions (see docs/gis.md):

- ``Raster.data`` is stored as in a north-up file: row 0 is the NORTH edge, column 0 the WEST
  edge; ``Raster.transform`` maps (col, row) of cell corners to (x, y).
- A cell's value belongs to the cell CENTRE (bilinear interpolation between centres);
  ``Raster.grid()`` gives a south-up copy (row 0 = south) for interpolation code.
- Nodata becomes NaN on reading and NaN becomes the nodata value on writing.
- Everything is in the run's projected CRS, in metres; nothing is reprojected.
"""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rasterio
import rasterio.windows
import shapefile
import shapely
from rasterio.crs import CRS
from rasterio.errors import CRSError, RasterioError
from shapely.geometry import (
    LineString,
    MultiLineString,
    MultiPoint,
    MultiPolygon,
    Point,
    Polygon,
    mapping,
    shape,
)
from shapely.validation import explain_validity

from nadare.geometry.grid import Raster, extent_polygon, rasterize_max, rasterize_sum, with_crs

__all__ = [
    "Feature",
    "GisError",
    "Raster",
    "check_overlap",
    "crs_label",
    "extent_polygon",
    "inline_polygon",
    "rasterize_max",
    "rasterize_sum",
    "read_dem",
    "read_features",
    "release_thickness",
    "resolve_crs",
    "same_crs",
    "with_crs",
    "write_geojson",
    "write_raster",
]

# Fraction of a cell within which a crop edge counts as lying on a cell edge (float noise).
_SNAP_TOL = 1e-6


class GisError(ValueError):
    """Bad GIS input; the message names the file (or inline source) and the problem."""


# ---------------------------------------------------------------------------------------------
# CRS helpers
# ---------------------------------------------------------------------------------------------


def same_crs(a: CRS | None, b: CRS | None) -> bool:
    """True when two CRS are the same; an ESRI .prj and its EPSG code count as the same.

    None only equals None.
    """
    if a is None or b is None:
        return a is None and b is None
    if a == b:
        return True
    ea, eb = a.to_epsg(), b.to_epsg()
    return ea is not None and ea == eb


def crs_label(crs: CRS | None) -> str:
    """Short human name: ``EPSG:31287 (MGI / Austria Lambert)``, a WKT name, or ``no CRS``."""
    if crs is None:
        return "no CRS"
    wkt = crs.to_wkt()
    m = re.match(r'\s*\w+\["([^"]*)"', wkt)
    name = m.group(1) if m else ""
    epsg = crs.to_epsg()
    if epsg is not None:
        return f"EPSG:{epsg} ({name})" if name else f"EPSG:{epsg}"
    return name or crs.to_string()[:60]


def _check_metric(crs: CRS, source: str) -> None:
    if crs.is_geographic:
        raise GisError(
            f"{source}: CRS {crs_label(crs)} is geographic (degrees); nadare works in metres, "
            "reproject the inputs to a projected CRS (e.g. the national grid)"
        )
    units = crs.linear_units
    if units and units.lower() not in ("metre", "meter", "m", "unknown"):
        raise GisError(
            f"{source}: CRS {crs_label(crs)} has units '{units}'; nadare works in metres, "
            "reproject the inputs to a metric CRS"
        )


def _read_prj(prj: Path) -> CRS:
    try:
        return CRS.from_wkt(prj.read_text(encoding="utf-8", errors="replace").strip())
    except (CRSError, ValueError) as exc:
        raise GisError(f"{prj}: not a readable WKT coordinate system ({exc})") from exc


# ---------------------------------------------------------------------------------------------
# Rasters
# ---------------------------------------------------------------------------------------------


def _window_for_crop(ds, crop, path: Path) -> rasterio.windows.Window:
    xmin, ymin, xmax, ymax = (float(v) for v in crop)
    if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)) or xmin >= xmax or ymin >= ymax:
        raise GisError(
            f"{path}: crop {tuple(crop)} must be (xmin, ymin, xmax, ymax) with xmin < xmax "
            "and ymin < ymax"
        )
    t = ds.transform
    cols = sorted(((xmin - t.c) / t.a, (xmax - t.c) / t.a))
    rows = sorted(((ymin - t.f) / t.e, (ymax - t.f) / t.e))
    # Snap outward to whole cells (an edge within _SNAP_TOL of a cell edge stays on it).
    c0 = max(math.floor(cols[0] + _SNAP_TOL), 0)
    c1 = min(math.ceil(cols[1] - _SNAP_TOL), ds.width)
    r0 = max(math.floor(rows[0] + _SNAP_TOL), 0)
    r1 = min(math.ceil(rows[1] - _SNAP_TOL), ds.height)
    if c1 <= c0 or r1 <= r0:
        b = ds.bounds
        raise GisError(
            f"{path}: crop {tuple(crop)} does not overlap the DEM, whose bounds are "
            f"({b.left:.2f}, {b.bottom:.2f}, {b.right:.2f}, {b.top:.2f})"
        )
    return rasterio.windows.Window(c0, r0, c1 - c0, r1 - r0)


def read_dem(path, crop: tuple[float, float, float, float] | None = None) -> Raster:
    """Read a DEM (GeoTIFF or ESRI ASCII grid) as a north-up float64 Raster, nodata -> NaN.

    The CRS comes from the file, or from a ``.prj`` next to an ``.asc``. ``crop`` =
    (xmin, ymin, xmax, ymax) in the DEM's CRS, snapped outward to whole cells and clipped to
    the DEM. Only band 1 is read. South-up / east-to-west files are flipped to north-up.
    """
    path = Path(path)
    if not path.exists():
        raise GisError(f"{path}: DEM file does not exist")
    if path.is_dir():
        raise GisError(f"{path}: is a directory, not a DEM file")
    try:
        # AAIGRID_DATATYPE: read ASCII grids in double precision (GDAL defaults to float32).
        with rasterio.Env(AAIGRID_DATATYPE="Float64"), rasterio.open(path) as ds:
            t = ds.transform
            if t.b != 0 or t.d != 0:
                raise GisError(
                    f"{path}: the DEM's geotransform is rotated or sheared ({tuple(t)[:6]}); "
                    "only axis-aligned grids are supported — warp it to a north-up grid first "
                    "(e.g. gdalwarp)"
                )
            if t.a == 0 or t.e == 0 or ds.count < 1:
                raise GisError(f"{path}: not a georeferenced raster (no cell size)")
            window = _window_for_crop(ds, crop, path) if crop is not None else None
            band = ds.read(1, window=window, masked=True)
            transform = ds.window_transform(window) if window is not None else t
            crs = ds.crs
            driver = ds.driver
    except RasterioError as exc:
        raise GisError(f"{path}: not a readable raster ({exc})") from exc
    if crs is None and path.with_suffix(".prj").exists():
        # GDAL normally reads the .prj of an ASCII grid; when it did not, read it ourselves.
        crs = _read_prj(path.with_suffix(".prj"))
    data = np.ma.filled(band.astype(np.float64), np.nan)
    data[~np.isfinite(data)] = np.nan
    a, e = transform.a, transform.e
    if a < 0:  # east-to-west columns
        data = data[:, ::-1]
        transform = rasterio.Affine(-a, 0.0, transform.c + a * data.shape[1], 0.0, e, transform.f)
    if transform.e > 0:  # south-up rows
        data = data[::-1]
        transform = rasterio.Affine(
            transform.a, 0.0, transform.c, 0.0, -transform.e, transform.f + e * data.shape[0]
        )
    data = np.ascontiguousarray(data)
    where = f" within crop {tuple(crop)}" if crop is not None else ""
    if not np.isfinite(data).any():
        raise GisError(f"{path}: the DEM contains only nodata{where}")
    if min(data.shape) < 2:
        raise GisError(
            f"{path}: the DEM{where} is {data.shape[0]} x {data.shape[1]} cells; at least 2 x 2 "
            "are needed"
        )
    out_driver = driver if driver in ("GTiff", "AAIGrid") else "GTiff"
    return Raster(data, transform, crs, out_driver, path)


def write_raster(
    path,
    data: np.ndarray,
    like: Raster,
    nodata=-9999.0,
    dtype="float32",
    *,
    description: str | None = None,
    units: str | None = None,
) -> Path:
    """Write ``data`` (like.data's shape, row 0 = north) on like's grid, CRS and format.

    NaN -> ``nodata``. The suffix is set to the driver's (.tif / .asc; .tiff is kept).
    GeoTIFF: deflate-compressed; ``description`` (what the values are, e.g. "peak
    pressure") and ``units`` (e.g. "kPa") become band 1's description and unit and the
    dataset tags ``quantity`` / ``units``, with ``source`` = "nadare <version>" (QGIS and
    ``gdalinfo`` show them). ASCII grid: a .prj sidecar (full WKT) when the CRS is known,
    and a stale .prj removed when it is not; the format holds no tags, so ``description``
    and ``units`` are not written. Returns the written path.
    """
    path = Path(path)
    data = np.asarray(data, dtype=np.float64)
    if data.shape != like.shape:
        raise GisError(f"{path}: data shape {data.shape} differs from the grid's {like.shape}")
    if like.driver == "AAIGrid":
        path = path.with_suffix(".asc")
    elif path.suffix.lower() not in (".tif", ".tiff"):
        path = path.with_suffix(".tif")
    path.parent.mkdir(parents=True, exist_ok=True)
    out = np.where(np.isfinite(data), data, nodata).astype(dtype)
    profile = dict(
        driver=like.driver,
        width=data.shape[1],
        height=data.shape[0],
        count=1,
        dtype=dtype,
        crs=like.crs,
        transform=like.transform,
        nodata=nodata,
    )
    if like.driver == "GTiff":
        profile["compress"] = "deflate"
    else:
        # Enough digits to round-trip the binary values, no more.
        profile["SIGNIFICANT_DIGITS"] = 9 if np.dtype(dtype).itemsize <= 4 else 17
    try:
        with rasterio.open(path, "w", **profile) as ds:
            ds.write(out, 1)
            if like.driver == "GTiff":
                # stored in the GeoTIFF's GDAL metadata tag (no .aux.xml sidecar)
                from nadare import __version__

                tags = {"source": f"nadare {__version__}"}
                if description:
                    ds.set_band_description(1, description)
                    tags["quantity"] = description
                if units:
                    ds.set_band_unit(1, units)
                    tags["units"] = units
                ds.update_tags(**tags)
    except RasterioError as exc:
        raise GisError(f"{path}: could not write the raster ({exc})") from exc
    if like.driver == "AAIGrid":
        prj = path.with_suffix(".prj")
        if like.crs is not None:
            # GDAL writes an ESRI-flavoured .prj that loses the EPSG identity; write the full
            # WKT instead (QGIS, GDAL and ArcGIS read it) so the CRS reads back identical.
            prj.write_text(like.crs.to_wkt(), encoding="utf-8")
        elif prj.exists():
            prj.unlink()
    return path


# ---------------------------------------------------------------------------------------------
# Vector features
# ---------------------------------------------------------------------------------------------


@dataclass
class Feature:
    """One vector feature: a shapely geometry (z kept where the file has it) and attributes."""

    geometry: Any
    attributes: dict[str, Any] = field(default_factory=dict)


def _with_z(coords, z) -> list[tuple[float, ...]]:
    if z is None:
        return [tuple(p[:2]) for p in coords]
    return [(p[0], p[1], zz) for p, zz in zip(coords, z, strict=True)]


def _shape_geometry(shp, has_z: bool):
    """pyshp shape -> shapely geometry, keeping z (pyshp's __geo_interface__ drops it)."""
    st = shp.shapeType
    if st == shapefile.NULL:
        return None
    pts = shp.points
    z = list(shp.z) if has_z and hasattr(shp, "z") and len(shp.z) == len(pts) else None
    if st in (shapefile.POINT, shapefile.POINTZ, shapefile.POINTM):
        return Point(_with_z(pts, z)[0])
    if st in (shapefile.MULTIPOINT, shapefile.MULTIPOINTZ, shapefile.MULTIPOINTM):
        return MultiPoint(_with_z(pts, z))
    coords = _with_z(pts, z)
    starts = list(shp.parts) + [len(pts)]
    parts = [coords[starts[k] : starts[k + 1]] for k in range(len(starts) - 1)]
    if st in (shapefile.POLYLINE, shapefile.POLYLINEZ, shapefile.POLYLINEM):
        lines = [LineString(p) for p in parts if len(p) >= 2]
        return lines[0] if len(lines) == 1 else MultiLineString(lines)
    if st in (shapefile.POLYGON, shapefile.POLYGONZ, shapefile.POLYGONM):
        # Shapefile rings: outer rings clockwise, holes counter-clockwise.
        rings = [p for p in parts if len(p) >= 4]
        outer = [r for r in rings if not shapely.LinearRing(r).is_ccw]
        holes = [r for r in rings if shapely.LinearRing(r).is_ccw]
        if not outer:  # wrongly oriented file: take every ring as an outer ring
            outer, holes = rings, []
        shells = [Polygon(r) for r in outer]
        own: list[list] = [[] for _ in shells]
        for h in holes:
            probe = Polygon(h).representative_point()
            k = next((k for k, s in enumerate(shells) if s.contains(probe)), None)
            if k is None:
                shells.append(Polygon(h))
                own.append([])
            else:
                own[k].append(h)
        polys = [Polygon(outer_r, own[k]) for k, outer_r in enumerate(outer)]
        polys += shells[len(outer) :]
        return polys[0] if len(polys) == 1 else MultiPolygon(polys)
    raise GisError(f"unsupported shapefile shape type {shp.shapeTypeName}")


def _read_shapefile(path: Path) -> tuple[list[Feature], CRS | None]:
    cpg = path.with_suffix(".cpg")
    encoding = "utf-8"
    if cpg.exists():
        enc = cpg.read_text(errors="replace").strip().lower()
        encoding = {"utf8": "utf-8", "utf-8": "utf-8"}.get(enc, enc or "utf-8")
    for ext in (".shx", ".dbf"):
        if not path.with_suffix(ext).exists():
            raise GisError(f"{path}: the shapefile's {ext} file is missing (copy all its files)")
    try:
        with shapefile.Reader(str(path), encoding=encoding, encodingErrors="replace") as r:
            has_z = r.shapeType in (
                shapefile.POINTZ,
                shapefile.POLYLINEZ,
                shapefile.POLYGONZ,
                shapefile.MULTIPOINTZ,
            )
            features = []
            for i, sr in enumerate(r.iterShapeRecords()):
                try:
                    geom = _shape_geometry(sr.shape, has_z)
                except GisError as exc:
                    raise GisError(f"{path}: feature #{i}: {exc}") from exc
                if geom is None or geom.is_empty:
                    raise GisError(f"{path}: feature #{i} (counting from 0) has no geometry")
                features.append(Feature(geom, dict(sr.record.as_dict())))
    except GisError:
        raise
    except (shapefile.ShapefileException, OSError, LookupError, struct.error) as exc:
        raise GisError(f"{path}: not a readable shapefile ({exc})") from exc
    prj = path.with_suffix(".prj")
    crs = _read_prj(prj) if prj.exists() else None
    return features, crs


def _geojson_crs(member, path: Path) -> CRS | None:
    if member is None:
        return None
    try:
        kind = member.get("type")
        props = member.get("properties", {})
        if kind == "name":
            name = str(props["name"])
            if "CRS84" in name.upper():
                return CRS.from_epsg(4326)
            return CRS.from_user_input(name)
        if kind == "EPSG":
            return CRS.from_epsg(int(props["code"]))
    except (AttributeError, KeyError, TypeError, ValueError, CRSError) as exc:
        raise GisError(f"{path}: unreadable 'crs' member {member!r} ({exc})") from exc
    raise GisError(f"{path}: unsupported 'crs' member {member!r} (use type 'name' with an EPSG)")


def _read_geojson(path: Path) -> tuple[list[Feature], CRS | None]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GisError(f"{path}: not a readable GeoJSON file ({exc})") from exc
    if not isinstance(doc, dict) or "type" not in doc:
        raise GisError(f"{path}: not a GeoJSON object (no 'type')")
    if doc["type"] == "FeatureCollection":
        raw = doc.get("features")
        if not isinstance(raw, list):
            raise GisError(f"{path}: FeatureCollection without a 'features' list")
    elif doc["type"] == "Feature":
        raw = [doc]
    else:
        raw = [{"type": "Feature", "geometry": doc, "properties": {}}]
    features = []
    for i, f in enumerate(raw):
        g = f.get("geometry") if isinstance(f, dict) else None
        if not g:
            raise GisError(f"{path}: feature #{i} (counting from 0) has no geometry")
        try:
            geom = shape(g)
        except (AttributeError, KeyError, TypeError, ValueError, shapely.errors.GEOSException) as e:
            raise GisError(f"{path}: feature #{i}: invalid geometry ({e})") from e
        if geom.is_empty:
            raise GisError(f"{path}: feature #{i} (counting from 0) has an empty geometry")
        features.append(Feature(geom, dict(f.get("properties") or {})))
    if "crs" in doc:
        crs = _geojson_crs(doc["crs"], path)
    else:
        crs = CRS.from_epsg(4326)  # RFC 7946: no crs member = WGS 84 lon/lat
        if features:
            xmin, ymin, xmax, ymax = shapely.total_bounds([f.geometry for f in features])
            if xmin < -180 or xmax > 180 or ymin < -90 or ymax > 90:
                raise GisError(
                    f"{path}: no 'crs' member, so RFC 7946 means lon/lat (EPSG:4326), but the "
                    f"coordinates reach ({xmin:.1f}, {ymin:.1f}, {xmax:.1f}, {ymax:.1f}) — "
                    "projected metres. Re-export it with its CRS (QGIS: uncheck RFC 7946) or "
                    "use a shapefile with a .prj"
                )
    return features, crs


def read_features(path) -> tuple[list[Feature], CRS | None]:
    """Read an ESRI shapefile (.shp; CRS from the .prj, None if missing) or GeoJSON.

    GeoJSON (.geojson/.json): CRS from a legacy ``crs`` member (``null`` = unknown -> None),
    else EPSG:4326 (RFC 7946). Z of PointZ/PolyLineZ/PolygonZ is kept (dam crests).
    """
    path = Path(path)
    if not path.exists():
        raise GisError(f"{path}: vector file does not exist")
    suffix = path.suffix.lower()
    if suffix == ".shp":
        return _read_shapefile(path)
    if suffix in (".geojson", ".json"):
        return _read_geojson(path)
    raise GisError(f"{path}: unsupported vector format '{suffix}' (use .shp or .geojson)")


def _check_polygon(poly, source: str):
    if poly.is_empty or poly.convex_hull.area <= 0:
        raise GisError(f"{source}: polygon has zero area (its points are collinear)")
    if not poly.is_valid:
        raise GisError(f"{source}: invalid polygon ({explain_validity(poly)})")
    if poly.area <= 0:
        raise GisError(f"{source}: polygon has zero area")
    return poly


def inline_polygon(coords: list[list[float]], source: str = "inline polygon") -> Polygon:
    """Polygon from [[x, y], ...] (closing point optional); ≥3 points, valid, non-zero area."""
    try:
        pts = [tuple(float(v) for v in p) for p in coords]
    except (TypeError, ValueError) as exc:
        raise GisError(f"{source}: coordinates must be a list of [x, y] pairs ({exc})") from exc
    if any(len(p) not in (2, 3) for p in pts):
        raise GisError(f"{source}: every point must be [x, y] (or [x, y, z])")
    if not all(math.isfinite(v) for p in pts for v in p):
        raise GisError(f"{source}: coordinates must be finite numbers")
    if len(pts) > 1 and pts[0][:2] == pts[-1][:2]:
        pts = pts[:-1]
    if len({p[:2] for p in pts}) < 3:
        raise GisError(f"{source}: a polygon needs at least 3 distinct points, got {len(pts)}")
    return _check_polygon(Polygon(pts), source)


def _feature_name(f: Feature, i: int) -> str:
    name = next((f.attributes[k] for k in f.attributes if k.lower() == "name"), None)
    return f"feature #{i} (counting from 0)" + (f" '{name}'" if name not in (None, "") else "")


def attribute_value(attrs: dict[str, Any], name: str):
    """A feature's attribute ``name`` (matched case-insensitively when not exact); None
    where it is missing, blank or NaN (a shapefile's empty numeric field)."""
    if name in attrs:
        value = attrs[name]
    else:
        low = name.lower()
        value = next((v for k, v in attrs.items() if k.lower() == low), None)
    if isinstance(value, str):
        value = value.strip() or None
    if isinstance(value, float) and math.isnan(value):
        value = None
    return value


def release_thickness(
    features: list[Feature],
    default: float | None,
    attribute: str = "thickness",
    source: str = "",
) -> list[tuple[Polygon, float]]:
    """(polygon, thickness) per polygon of each feature: the ``attribute`` value, else ``default``.

    Thickness is measured normal to the slope (AvaFrame convention) and must be > 0.
    MultiPolygons are split into their parts (same thickness).
    """
    src = source or "release"
    out: list[tuple[Polygon, float]] = []
    if not features:
        raise GisError(f"{src}: no features")
    for i, f in enumerate(features):
        where = f"{src}: {_feature_name(f, i)}"
        g = f.geometry
        if not isinstance(g, Polygon | MultiPolygon):
            raise GisError(f"{where}: is a {g.geom_type}, a release area must be a polygon")
        value = attribute_value(f.attributes, attribute)
        if value is not None:
            try:
                value = float(value)
            except ValueError as exc:
                raise GisError(f"{where}: '{attribute}' = {value!r} is not a number") from exc
            if math.isnan(value):
                value = None
        if value is None:
            if default is None:
                raise GisError(
                    f"{where}: has no '{attribute}' value and no default thickness is set "
                    f"(add a '{attribute}' attribute or set a thickness in the scenario)"
                )
            value = float(default)
        if not (math.isfinite(value) and value > 0):
            raise GisError(f"{where}: thickness {value} m must be > 0")
        for part in g.geoms if isinstance(g, MultiPolygon) else [g]:
            out.append((_check_polygon(part, where), value))
    return out


def resolve_crs(dem: Raster, vectors: list[tuple[str, CRS | None]]) -> tuple[CRS | None, list[str]]:
    """The run's CRS and warnings, from the DEM's CRS and the vector files' (path, crs).

    - DEM and vector files (and vector files between themselves) must agree -> else GisError
      naming both files and both CRS.
    - A DEM without CRS takes the common vector CRS (warning naming both files).
    - Vector files without CRS are assumed to be in the run's CRS (warning).
    - A geographic (degree) or non-metric run CRS is an error.
    """
    warnings: list[str] = []
    dem_name = str(dem.path) if dem.path is not None else "the DEM"
    known = [(str(p), c) for p, c in vectors if c is not None]
    unknown = [str(p) for p, c in vectors if c is None]
    if dem.crs is not None:
        run_crs, run_from = dem.crs, dem_name
    elif known:
        run_crs, run_from = known[0][1], known[0][0]
    else:
        run_crs, run_from = None, ""
    for p, c in known:
        if p != run_from and not same_crs(c, run_crs):
            raise GisError(
                f"CRS mismatch: {run_from} is in {crs_label(run_crs)} but {p} is in "
                f"{crs_label(c)}; reproject one of them (nadare does not reproject)"
            )
    if dem.crs is None and run_crs is not None:
        warnings.append(
            f"{dem_name} has no CRS; taking {crs_label(run_crs)} from "
            + ", ".join(p for p, _ in known)
        )
    if unknown:
        target = crs_label(run_crs) if run_crs is not None else "the DEM's coordinates"
        for p in unknown:
            warnings.append(f"{p} has no CRS (.prj missing); assuming it is in {target}")
    if run_crs is None:
        warnings.append(
            f"no CRS in {dem_name} or any vector file; coordinates are used as given and "
            "outputs carry no CRS"
        )
    else:
        _check_metric(run_crs, run_from)
    return run_crs, warnings


def check_overlap(dem: Raster, features: list[Feature], source: str) -> list[str]:
    """Warnings for features lying (partly) outside the DEM — the usual sign of a wrong CRS."""
    if not features:
        return []
    xmin, ymin, xmax, ymax = dem.bounds
    box = shapely.box(xmin, ymin, xmax, ymax)
    out = []
    for i, f in enumerate(features):
        if not box.intersects(f.geometry):
            out.append(f"{source}: {_feature_name(f, i)} lies entirely outside the DEM")
        elif not box.covers(f.geometry):
            out.append(f"{source}: {_feature_name(f, i)} extends beyond the DEM")
    return out


# ---------------------------------------------------------------------------------------------
# GeoJSON output
# ---------------------------------------------------------------------------------------------


def _json_value(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict | list | tuple | str | int | float | bool) or v is None:
        return v
    return str(v)


def write_geojson(path, items: list[tuple[Any, dict]], crs: CRS | None) -> Path:
    """Write a FeatureCollection of (geometry, properties); coordinates in ``crs``.

    A legacy ``crs`` member (``urn:ogc:def:crs:EPSG::<code>``, or the WKT when there is no
    EPSG code) lets QGIS/GDAL place the file; EPSG:4326 omits it (RFC 7946); an unknown CRS
    writes ``"crs": null``. The suffix becomes .geojson unless it is .json.
    """
    path = Path(path)
    if path.suffix.lower() not in (".geojson", ".json"):
        path = path.with_suffix(".geojson")
    features = []
    for geom, props in items:
        features.append(
            {
                "type": "Feature",
                "properties": {str(k): _json_value(v) for k, v in (props or {}).items()},
                "geometry": mapping(geom) if geom is not None and not geom.is_empty else None,
            }
        )
    doc: dict[str, Any] = {"type": "FeatureCollection"}
    if crs is None:
        doc["crs"] = None
    else:
        epsg = crs.to_epsg()
        if epsg != 4326:
            name = f"urn:ogc:def:crs:EPSG::{epsg}" if epsg is not None else crs.to_wkt()
            doc["crs"] = {"type": "name", "properties": {"name": name}}
    doc["features"] = features
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, allow_nan=False), encoding="utf-8")
    return path
