"""GIS layer: DEM reading/writing, vector features, CRS rules, rasterizing, maps.

Every input is written into tmp_path; nothing here reads shared/.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapefile
from rasterio.crs import CRS
from rasterio.transform import from_origin
from shapely.geometry import LineString, Point, Polygon

from nadare.analysis.maps import hillshade, plot_map
from nadare.io.gis import (
    GisError,
    Raster,
    extent_polygon,
    inline_polygon,
    rasterize_max,
    rasterize_sum,
    read_dem,
    read_features,
    release_thickness,
    resolve_crs,
    same_crs,
    with_crs,
    write_geojson,
    write_raster,
)

LAMBERT = CRS.from_epsg(31287)  # MGI / Austria Lambert (the avaKot example)
SWISS = CRS.from_epsg(2056)
# ESRI-flavoured WKT as ArcGIS/QGIS write it in a shapefile .prj (no EPSG authority).
ESRI_PRJ = (
    'PROJCS["MGI_Austria_Lambert",GEOGCS["GCS_MGI",DATUM["D_MGI",SPHEROID["Bessel_1841",'
    '6377397.155,299.1528128]],PRIMEM["Greenwich",0.0],UNIT["Degree",0.0174532925199433]],'
    'PROJECTION["Lambert_Conformal_Conic"],PARAMETER["False_Easting",400000.0],'
    'PARAMETER["False_Northing",400000.0],PARAMETER["Central_Meridian",13.3333333333333],'
    'PARAMETER["Standard_Parallel_1",49.0],PARAMETER["Standard_Parallel_2",46.0],'
    'PARAMETER["Latitude_Of_Origin",47.5],UNIT["Meter",1.0]]'
)
X0, YTOP, CELL = 176973.4375, 378821.5, 5.0  # binary-exact origin, 5 m cells
ROWS, COLS = 4, 5


def dem_values() -> np.ndarray:
    """Elevation rising to the south (row index) and east: z = 1000 + 10*row + col."""
    r, c = np.mgrid[0:ROWS, 0:COLS]
    return 1000.0 + 10.0 * r + c


def write_asc(path: Path, values: np.ndarray, nodata=-9999, prj: str | None = None) -> Path:
    rows, cols = values.shape
    yll = YTOP - rows * CELL
    lines = [
        f"ncols {cols}",
        f"nrows {rows}",
        f"xllcorner {X0}",
        f"yllcorner {yll}",
        f"cellsize {CELL}",
        f"NODATA_value {nodata}",
    ]
    lines += [" ".join(repr(float(v)) for v in row) for row in values]
    path.write_text("\n".join(lines) + "\n")
    if prj is not None:
        path.with_suffix(".prj").write_text(prj)
    return path


def write_tif(path: Path, values: np.ndarray, crs=LAMBERT, transform=None, nodata=-9999.0):
    rows, cols = values.shape
    transform = transform or from_origin(X0, YTOP, CELL, CELL)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=cols,
        height=rows,
        count=1,
        dtype="float64",
        crs=crs,
        transform=transform,
        nodata=nodata,
    ) as ds:
        ds.write(values, 1)
    return path


def write_shp(path: Path, polygons, fields=(), records=(), prj: str | None = ESRI_PRJ) -> Path:
    with shapefile.Writer(str(path), shapeType=shapefile.POLYGON) as w:
        w.field("Name", "C", size=20)
        for name, kind in fields:
            w.field(name, kind, size=11, decimal=3)
        for k, poly in enumerate(polygons):
            ring = list(poly.exterior.coords)
            w.poly([ring[::-1] if poly.exterior.is_ccw else ring])  # outer rings clockwise
            w.record(f"area{k}", *(records[k] if records else ()))
    if prj is not None:
        path.with_suffix(".prj").write_text(prj)
    return path


def square(x, y, s) -> Polygon:
    return Polygon([(x, y), (x + s, y), (x + s, y + s), (x, y + s)])


# ---------------------------------------------------------------------------------------------
# DEM reading
# ---------------------------------------------------------------------------------------------


def test_asc_with_prj_and_nodata(tmp_path):
    values = dem_values()
    values[0, 0] = -9999
    asc = write_asc(tmp_path / "dem.asc", values, prj=ESRI_PRJ)
    dem = read_dem(asc)
    assert dem.driver == "AAIGrid"
    assert dem.data.dtype == np.float64
    assert np.isnan(dem.data[0, 0]) and np.isnan(dem.data).sum() == 1
    assert dem.data[3, 4] == 1034.0  # row 0 = north, as in the file
    assert same_crs(dem.crs, LAMBERT)
    assert dem.transform == from_origin(X0, YTOP, CELL, CELL)
    assert dem.cell_size == (5.0, 5.0)
    assert dem.bounds == (X0, YTOP - 20.0, X0 + 25.0, YTOP)
    np.testing.assert_allclose(dem.x_centers, X0 + 2.5 + 5.0 * np.arange(5))
    np.testing.assert_allclose(dem.y_centers, YTOP - 2.5 - 5.0 * np.arange(4))


def test_asc_without_prj_has_no_crs_and_bad_prj_is_named(tmp_path):
    asc = write_asc(tmp_path / "dem.asc", dem_values())
    assert read_dem(asc).crs is None
    asc.with_suffix(".prj").write_text("this is not WKT")
    with pytest.raises(GisError, match=r"dem\.prj"):
        read_dem(asc)


def test_asc_keeps_decimals_in_double_precision(tmp_path):
    values = dem_values() + 0.123456789
    dem = read_dem(write_asc(tmp_path / "dem.asc", np.round(values, 9)))
    np.testing.assert_allclose(dem.data, values, rtol=0, atol=1e-9)


def test_grid_is_south_up_cell_centres(tmp_path):
    dem = read_dem(write_tif(tmp_path / "dem.tif", dem_values()))
    x0, y0, dx, dy, z = dem.grid()
    assert (x0, y0, dx, dy) == (X0 + 2.5, YTOP - 20.0 + 2.5, 5.0, 5.0)
    assert z.flags.c_contiguous and z.dtype == np.float64
    assert z[0, 0] == 1030.0  # south-west cell
    assert z[ROWS - 1, 0] == 1000.0  # north-west cell
    # Bilinear between centres: halfway between the two northmost centres of column 0 and 1.
    v = dem.value_at(x0 + 2.5, y0 + 3 * dy)
    assert v == pytest.approx(1000.5)
    assert np.isnan(dem.value_at(X0, YTOP))  # the corner is outside the hull of the centres


def test_south_up_file_is_flipped_to_north_up(tmp_path):
    values = dem_values()
    south_up = rasterio.Affine(CELL, 0, X0, 0, CELL, YTOP - ROWS * CELL)
    dem = read_dem(write_tif(tmp_path / "s.tif", values[::-1].copy(), transform=south_up))
    assert dem.transform == from_origin(X0, YTOP, CELL, CELL)
    np.testing.assert_array_equal(dem.data, values)


@pytest.mark.parametrize(
    "crop, window",
    [
        # Inside cell edges: snapped outward to whole cells.
        ((X0 + 8.0, YTOP - 14.0, X0 + 14.0, YTOP - 8.0), (slice(1, 3), slice(1, 3))),
        # Exactly on cell edges: kept.
        ((X0 + 5.0, YTOP - 15.0, X0 + 15.0, YTOP - 5.0), (slice(1, 3), slice(1, 3))),
        # Reaching beyond the DEM: clipped.
        ((X0 - 100, YTOP - 7.0, X0 + 7.0, YTOP + 100), (slice(0, 2), slice(0, 2))),
    ],
)
def test_crop_snaps_outward(tmp_path, crop, window):
    values = dem_values()
    dem = read_dem(write_tif(tmp_path / "dem.tif", values), crop=crop)
    np.testing.assert_array_equal(dem.data, values[window])
    r0, c0 = window[0].start, window[1].start
    assert dem.transform == from_origin(X0 + CELL * c0, YTOP - CELL * r0, CELL, CELL)
    xmin, ymin, xmax, ymax = dem.bounds
    assert xmin <= max(crop[0], X0) and ymax >= min(crop[3], YTOP)


def test_crop_errors(tmp_path):
    tif = write_tif(tmp_path / "dem.tif", dem_values())
    with pytest.raises(GisError, match=r"dem\.tif.*does not overlap"):
        read_dem(tif, crop=(0, 0, 10, 10))
    with pytest.raises(GisError, match=r"dem\.tif.*2 x 2"):
        read_dem(tif, crop=(X0 + 1, YTOP - 9, X0 + 2, YTOP - 1))  # a single column
    with pytest.raises(GisError, match=r"dem\.tif.*xmin < xmax"):
        read_dem(tif, crop=(X0 + 10, YTOP - 10, X0, YTOP))


def test_bad_dem_files_are_named(tmp_path):
    with pytest.raises(GisError, match=r"missing\.tif.*does not exist"):
        read_dem(tmp_path / "missing.tif")
    junk = tmp_path / "junk.tif"
    junk.write_text("not a raster")
    with pytest.raises(GisError, match=r"junk\.tif.*not a readable raster"):
        read_dem(junk)
    empty = write_tif(tmp_path / "empty.tif", np.full((3, 3), -9999.0))
    with pytest.raises(GisError, match=r"empty\.tif.*only nodata"):
        read_dem(empty)
    rotated = rasterio.Affine(CELL, 1.0, X0, 0.0, -CELL, YTOP)
    rot = write_tif(tmp_path / "rot.tif", dem_values(), transform=rotated)
    with pytest.raises(GisError, match=r"rot\.tif.*rotated"):
        read_dem(rot)


# ---------------------------------------------------------------------------------------------
# Raster writing
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix, driver", [(".tif", "GTiff"), (".asc", "AAIGrid")])
@pytest.mark.parametrize("crs", [LAMBERT, CRS.from_wkt(ESRI_PRJ), None])
def test_write_raster_round_trip(tmp_path, suffix, driver, crs):
    src = tmp_path / f"dem{suffix}"
    if suffix == ".tif":
        write_tif(src, dem_values(), crs=crs)
    else:
        write_asc(src, dem_values(), prj=crs.to_wkt() if crs is not None else None)
    like = read_dem(src)
    assert like.driver == driver
    field = np.arange(ROWS * COLS, dtype=float).reshape(ROWS, COLS) * 0.25
    field[1, 2] = np.nan
    # Wrong suffix on purpose: the driver of `like` decides it.
    out = write_raster(tmp_path / "out" / "pft.png", field, like)
    assert out.suffix == suffix and out.exists()
    back = read_dem(out)
    assert back.driver == driver
    assert back.transform == like.transform
    if crs is None:
        assert back.crs is None
    else:
        assert back.crs == like.crs
    assert np.isnan(back.data[1, 2]) and np.isnan(back.data).sum() == 1
    np.testing.assert_array_equal(np.nan_to_num(back.data), np.nan_to_num(field))
    with rasterio.open(out) as ds:
        assert ds.nodata == -9999.0
        if driver == "GTiff":
            assert ds.profile["compress"] == "deflate"


def test_write_asc_sidecar_for_run_crs_and_shape_check(tmp_path):
    like = read_dem(write_asc(tmp_path / "dem.asc", dem_values()))  # no CRS in the file
    out = write_raster(tmp_path / "pfv", like.data, with_crs(like, LAMBERT))
    assert out.with_suffix(".prj").exists()
    assert read_dem(out).crs == LAMBERT
    out = write_raster(tmp_path / "pfv.asc", like.data, like)  # now without CRS
    assert not out.with_suffix(".prj").exists()  # stale sidecar removed
    with pytest.raises(GisError, match=r"bad\.tif.*shape"):
        write_raster(tmp_path / "bad.tif", np.zeros((2, 2)), like)


# ---------------------------------------------------------------------------------------------
# Vector features
# ---------------------------------------------------------------------------------------------


def test_shapefile_polygons_thickness_and_crs(tmp_path):
    shp = write_shp(
        tmp_path / "rel.shp",
        [square(0, 0, 10), square(20, 0, 5)],
        fields=[("thickness", "N")],
        records=[(1.5,), (None,)],
    )
    features, crs = read_features(shp)
    assert same_crs(crs, LAMBERT)
    assert [f.geometry.area for f in features] == [100.0, 25.0]
    assert features[0].attributes["Name"] == "area0"
    rel = release_thickness(features, default=0.8, source=str(shp))
    assert [t for _, t in rel] == [1.5, 0.8]  # second falls back on the default
    with pytest.raises(GisError, match=r"rel\.shp.*#1.*'area1'.*thickness"):
        release_thickness(features, default=None, source=str(shp))


def test_shapefile_without_thickness_field_and_without_prj(tmp_path):
    shp = write_shp(tmp_path / "noattr.shp", [square(0, 0, 10)], prj=None)
    features, crs = read_features(shp)
    assert crs is None
    with pytest.raises(GisError, match=r"noattr\.shp: feature #0.*no 'thickness'"):
        release_thickness(features, default=None, source=str(shp))
    assert release_thickness(features, default=1.0, source=str(shp))[0][1] == 1.0
    with pytest.raises(GisError, match=r"noattr\.shp.*must be > 0"):
        release_thickness(features, default=-1.0, source=str(shp))


def test_shapefile_polygon_with_hole(tmp_path):
    outer = [(0, 0), (0, 10), (10, 10), (10, 0), (0, 0)]  # clockwise
    hole = [(4, 4), (6, 4), (6, 6), (4, 6), (4, 4)]  # counter-clockwise
    path = tmp_path / "hole.shp"
    with shapefile.Writer(str(path), shapeType=shapefile.POLYGON) as w:
        w.field("id", "N")
        w.poly([outer, hole])
        w.record(1)
    (f,), _ = read_features(path)
    assert f.geometry.geom_type == "Polygon"
    assert f.geometry.area == 96.0
    assert not f.geometry.contains(Point(5, 5))


def test_polylinez_keeps_crest_z(tmp_path):
    path = tmp_path / "dam.shp"
    with shapefile.Writer(str(path), shapeType=shapefile.POLYLINEZ) as w:
        w.field("slope", "N", decimal=3)
        w.linez([[(0.0, 0.0, 1184.0), (0.0, 100.0, 1140.0), (30.0, 170.0, 1120.0)]])
        w.record(60.0)
    path.with_suffix(".prj").write_text(ESRI_PRJ)
    (f,), crs = read_features(path)
    assert f.geometry.geom_type == "LineString" and f.geometry.has_z
    assert [c[2] for c in f.geometry.coords] == [1184.0, 1140.0, 1120.0]
    assert f.attributes["slope"] == 60.0
    with pytest.raises(GisError, match=r"dam\.shp.*LineString.*polygon"):
        release_thickness([f], default=1.0, source=str(path))


def test_pointz(tmp_path):
    path = tmp_path / "pt.shp"
    with shapefile.Writer(str(path), shapeType=shapefile.POINTZ) as w:
        w.field("id", "N")
        w.pointz(1.0, 2.0, 3.0)
        w.record(1)
    (f,), _ = read_features(path)
    assert f.geometry.coords[0] == (1.0, 2.0, 3.0)


def test_bad_vector_files_are_named(tmp_path):
    with pytest.raises(GisError, match=r"nope\.shp.*does not exist"):
        read_features(tmp_path / "nope.shp")
    shp = write_shp(tmp_path / "half.shp", [square(0, 0, 1)])
    shp.with_suffix(".dbf").unlink()
    with pytest.raises(GisError, match=r"half\.shp.*\.dbf.*missing"):
        read_features(shp)
    kml = tmp_path / "a.kml"
    kml.write_text("<kml/>")
    with pytest.raises(GisError, match=r"a\.kml.*unsupported"):
        read_features(kml)
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(GisError, match=r"bad\.geojson.*not a readable GeoJSON"):
        read_features(bad)


def test_geojson_crs_rules(tmp_path):
    poly = {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}
    fc = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": poly}]}
    plain = tmp_path / "plain.geojson"
    plain.write_text(json.dumps(fc))
    (f,), crs = read_features(plain)
    assert crs == CRS.from_epsg(4326)  # RFC 7946 default
    assert f.attributes == {} and f.geometry.area == 0.5

    legacy = tmp_path / "legacy.json"
    legacy.write_text(
        json.dumps(
            fc | {"crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2056"}}}
        )
    )
    assert read_features(legacy)[1] == SWISS

    projected = {"type": "Polygon", "coordinates": [[[6e5, 2e5], [6e5 + 9, 2e5], [6e5, 2e5 + 9]]]}
    noncrs = tmp_path / "projected.geojson"
    noncrs.write_text(json.dumps({"type": "Feature", "geometry": projected, "properties": {}}))
    with pytest.raises(GisError, match=r"projected\.geojson.*no 'crs' member"):
        read_features(noncrs)


def test_geojson_write_read_back(tmp_path):
    items = [
        (square(0, 0, 10), {"t": np.float64(12.5), "name": "extent", "bad": float("nan")}),
        (LineString([(0, 0, 1000), (5, 5, 1010)]), {"n": np.int64(3)}),
    ]
    out = write_geojson(tmp_path / "extent", items, LAMBERT)
    assert out.suffix == ".geojson"
    doc = json.loads(out.read_text())
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::31287"
    features, crs = read_features(out)
    assert crs == LAMBERT
    assert features[0].geometry.equals(items[0][0])
    assert features[0].attributes == {"t": 12.5, "name": "extent", "bad": None}
    assert features[1].geometry.has_z and features[1].attributes == {"n": 3}
    # Unknown CRS: "crs": null reads back as None.
    assert read_features(write_geojson(tmp_path / "u.geojson", items, None))[1] is None


def test_inline_polygon_validation():
    p = inline_polygon([[0, 0], [10, 0], [10, 5], [0, 5]])
    assert p.area == 50.0
    with pytest.raises(GisError, match="at least 3"):
        inline_polygon([[0, 0], [1, 1], [0, 0]])
    with pytest.raises(GisError, match="zero area"):
        inline_polygon([[0, 0], [1, 1], [2, 2]])
    with pytest.raises(GisError, match="invalid polygon"):
        inline_polygon([[0, 0], [2, 2], [2, 0], [0, 2]])  # bow-tie
    with pytest.raises(GisError, match=r"\[x, y\]"):
        inline_polygon([[0, 0], [1], [2, 2]])


# ---------------------------------------------------------------------------------------------
# CRS resolution
# ---------------------------------------------------------------------------------------------


def _raster(crs, path="dem.asc") -> Raster:
    return Raster(dem_values(), from_origin(X0, YTOP, CELL, CELL), crs, "AAIGrid", Path(path))


def test_dem_without_crs_takes_vector_crs_with_warning():
    esri = CRS.from_wkt(ESRI_PRJ)
    crs, warnings = resolve_crs(_raster(None), [("rel.shp", esri), ("dam.shp", LAMBERT)])
    assert same_crs(crs, LAMBERT)
    assert len(warnings) == 1
    assert "dem.asc" in warnings[0] and "rel.shp" in warnings[0] and "31287" in warnings[0]


def test_crs_mismatch_names_both_files_and_both_crs():
    with pytest.raises(GisError) as err:
        resolve_crs(_raster(LAMBERT, "terrain/dem.tif"), [("rel.shp", SWISS)])
    msg = str(err.value)
    assert "terrain/dem.tif" in msg and "rel.shp" in msg and "31287" in msg and "2056" in msg
    with pytest.raises(GisError) as err:
        resolve_crs(_raster(None), [("rel.shp", LAMBERT), ("ent.geojson", SWISS)])
    msg = str(err.value)
    assert "rel.shp" in msg and "ent.geojson" in msg and "2056" in msg


def test_vector_without_crs_assumed_in_dem_crs():
    crs, warnings = resolve_crs(_raster(LAMBERT), [("rel.shp", None), ("dam.shp", LAMBERT)])
    assert crs == LAMBERT
    assert len(warnings) == 1 and "rel.shp" in warnings[0] and "assuming" in warnings[0]
    crs, warnings = resolve_crs(_raster(None), [("rel.shp", None)])
    assert crs is None and any("no CRS" in w for w in warnings)


def test_geographic_run_crs_rejected():
    with pytest.raises(GisError, match="geographic"):
        resolve_crs(_raster(None), [("rel.geojson", CRS.from_epsg(4326))])


# ---------------------------------------------------------------------------------------------
# Rasterizing, extent
# ---------------------------------------------------------------------------------------------


def test_rasterize_max_and_sum_against_hand_count():
    like = _raster(LAMBERT)  # 4 rows x 5 cols of 5 m, row 0 = north
    # (x offset, y offset from the top-left corner, value)
    pts = [
        (1.0, -1.0, 2.0),  # row 0, col 0
        (4.9, -4.9, 5.0),  # row 0, col 0
        (7.0, -1.0, 1.0),  # row 0, col 1
        (24.0, -19.0, 3.0),  # row 3, col 4 (south-east)
        (24.0, -19.5, 4.0),  # row 3, col 4
        (30.0, -1.0, 9.0),  # outside (east)
        (1.0, 1.0, 9.0),  # outside (north)
        (12.0, -12.0, np.nan),  # NaN value: ignored
    ]
    x = np.array([X0 + p[0] for p in pts])
    y = np.array([YTOP + p[1] for p in pts])
    v = np.array([p[2] for p in pts])
    mx = rasterize_max(x, y, v, like)
    sm = rasterize_sum(x, y, v, like)
    assert mx.shape == sm.shape == (ROWS, COLS)
    assert mx[0, 0] == 5.0 and mx[0, 1] == 1.0 and mx[3, 4] == 4.0
    assert np.isfinite(mx).sum() == 3
    assert sm[0, 0] == 7.0 and sm[0, 1] == 1.0 and sm[3, 4] == 7.0
    assert sm.sum() == 15.0 and (sm == 0).sum() == ROWS * COLS - 3
    counts = rasterize_sum(x, y, 1.0, like)  # scalar value broadcast
    assert counts[0, 0] == 2 and counts[3, 4] == 2 and counts[2, 2] == 1
    assert counts.sum() == 6  # the two outside points are not counted


def test_extent_polygon_contains_points():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 50, 400)
    y = rng.uniform(0, 20, 400) + 0.3 * x
    ext = extent_polygon(x, y, radius=2.0)
    assert ext.is_valid and not ext.is_empty
    assert all(ext.contains(Point(a, b)) for a, b in zip(x, y, strict=True))
    far = Point(25, 100)
    assert not ext.contains(far)
    assert ext.area < (50 + 4) * (20 + 15 + 4)  # not just a bounding box
    two = extent_polygon([0.0, 100.0], [0.0, 0.0], radius=1.0)
    assert two.geom_type == "MultiPolygon" and two.area == pytest.approx(2 * np.pi, rel=0.15)
    assert extent_polygon([], [], radius=1.0).is_empty


# ---------------------------------------------------------------------------------------------
# Maps
# ---------------------------------------------------------------------------------------------


def test_hillshade_lit_from_north_west():
    r, c = np.mgrid[0:6, 0:6].astype(float)
    facing_nw = r + c  # rises to the south-east: the slope faces north-west
    facing_se = -(r + c)
    flat = np.zeros((6, 6))
    nw = hillshade(facing_nw, 1.0, 1.0)
    se = hillshade(facing_se, 1.0, 1.0)
    assert np.all(nw > 0.9) and np.all(se < 0.3)
    np.testing.assert_allclose(hillshade(flat, 1.0, 1.0), np.sin(np.radians(45)))
    holes = facing_nw.copy()
    holes[2, 3] = np.nan
    hs = hillshade(holes, 1.0, 1.0)
    assert np.isnan(hs[2, 3]) and np.isfinite(hs).sum() == 35
    np.testing.assert_allclose(hs[np.isfinite(hs)], nw[0, 0])  # neighbours keep their shade


def test_plot_map_writes_png(tmp_path):
    dem = _raster(LAMBERT)
    field = np.where(dem.data > 1015, dem.data - 1010, np.nan)
    out = plot_map(
        tmp_path / "figs" / "ppr",
        dem,
        field,
        "Peak pressure",
        "ppr (kPa)",
        levels=[1.0, 10.0, 20.0],
        outlines=[(square(X0 + 2, YTOP - 12, 8), "red", "release")],
        lines=[(LineString([(X0, YTOP - 1), (X0 + 20, YTOP - 18)]), "white")],
        points=[Point(X0 + 12, YTOP - 10)],
    )
    assert out.suffix == ".png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000
    plain = plot_map(tmp_path / "dem.png", dem, None, "DEM", "")
    assert plain.exists()
    with pytest.raises(ValueError, match="increasing"):
        plot_map(tmp_path / "x.png", dem, field, "t", "l", levels=[10.0, 1.0])
