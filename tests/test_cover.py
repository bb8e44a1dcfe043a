"""The erodible snow cover (``[erodible]``, scenario/terrain.py): laid only over its
polygons' plan boxes, yet the same particles as layers over the whole terrain clipped to
the polygons; its thickness per polygon from the file's attribute (AvaFrame ENT) unless
erodible.thickness_m is given; polygons of different thickness, and releases lying on
them. Build only (no run); inputs are written by the tests themselves."""

from __future__ import annotations

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin
from scipy.spatial import cKDTree
from shapely.geometry import Polygon
from terrain_inputs import UTM, plane_dem, polygon_geojson, polygon_shapefile, write_scenario

from nadare.scenario import terrain as terrain_module
from nadare.scenario.load import load_scenario
from nadare.state import Kind

#: A cover polygon (m) on the small DEMs below.
ENT = [(6.0, 4.0), (14.0, 3.0), (16.0, 9.0), (9.0, 11.0), (5.0, 8.0)]


def bumpy_dem(path, length=24.0, width=16.0, cell=1.0):
    """A GeoTIFF DEM (EPSG:32633, cell centres from 0 to length × width, m): a 35° plane
    falling along +x with bumps of ±1 m, so the surface normal leans in x and y."""
    cols, rows = int(round(length / cell)) + 1, int(round(width / cell)) + 1
    xc = np.arange(cols) * cell
    yc = (rows - 1 - np.arange(rows)) * cell  # row 0 = north
    xx, yy = np.meshgrid(xc, yc)
    z = np.tan(np.radians(35.0)) * (length - xx) + np.sin(xx / 3.0) * np.cos(yy / 2.5)
    transform = from_origin(-cell / 2, (rows - 1) * cell + cell / 2, cell, cell)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float64",
        crs=UTM,
        transform=transform,
        nodata=-9999.0,
    ) as ds:
        ds.write(z, 1)
    return path


def scenario(tmp_path, dem, erodible, spacing=0.25, release=None):
    """A 3D terrain scenario on ``dem`` with the given [erodible] table, loaded."""
    release = release or {"kind": "layer", "x_m": [1.0, 3.0], "y_m": [1.0, 3.0]}
    release.setdefault("thickness_m", 0.5)
    data = {
        "name": "cover",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant"},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [release],
        "erodible": erodible,
        "numerics": {"spacing_m": spacing, "end_time_s": 1.0},
        "output": {"figures": False},
    }
    return load_scenario(write_scenario(tmp_path / "s.toml", data))


def build(s, sizes=None):
    """The terrain geometry of ``s`` (build only); ``sizes`` collects the size estimate."""
    check = sizes.extend if sizes is not None else None
    return terrain_module.build_terrain(s, 3, 1.0, check=check)


def cover_of(geo):
    """(positions, depths (m)) of the erodible particles, in build order."""
    er = geo.static_kind == Kind.ERODIBLE
    return geo.static[er], geo.static_depth[er]


def brute_force(geo, parts):
    """Cover particles laid over the whole terrain and kept inside each part
    [(polygon or None, layers)], as the builder did before the plan-box restriction:
    the thickest part wins where they overlap; (positions, depths)."""
    lat = geo.lattice
    xmin, xmax, ymin, ymax = geo.surface.extent()
    order = sorted(parts, key=lambda p: p[1])
    pos, depth = [], []
    for _, n in order:
        lay = lat.layers(np.array([xmin, ymin]), np.array([xmax, ymax]), 1, n, above=True)
        x, y = lay.position[:, 0], lay.position[:, 1]
        most = np.zeros(x.size, int)
        for other, m in order:
            inside = np.ones(x.size, bool) if other is None else shapely.contains_xy(other, x, y)
            most[inside] = m
        keep = most == n
        pos.append(lay.position[keep])
        depth.append((n - lay.layer[keep] + 0.5) * lat.spacing)
    return np.concatenate(pos), np.concatenate(depth)


def test_cover_equals_layers_over_the_whole_terrain_clipped(tmp_path):
    """(a) On a bumpy 35° DEM, a 3-layer cover in a polygon (and one reaching past the
    DEM's edge) is bitwise the set of particles of layers over the whole terrain kept
    inside the polygon: the plan-box restriction drops none. Without widening the box by
    the layers' lean, particles would be lost (the check is not empty)."""
    dem = bumpy_dem(tmp_path / "dem.tif")
    edge = [(18.0, 10.0), (30.0, 10.0), (30.0, 20.0), (18.0, 20.0)]  # past x, y max
    shp = polygon_shapefile(tmp_path / "ent.shp", [ENT, edge], [0.75, 0.75])
    geo = build(scenario(tmp_path, dem, {"file": str(shp)}))
    pos, depth = cover_of(geo)
    region = shapely.union_all([Polygon(ENT), Polygon(edge)])
    ref_pos, ref_depth = brute_force(geo, [(region, 3)])
    assert pos.shape[0] > 1000
    np.testing.assert_array_equal(pos, ref_pos)
    np.testing.assert_array_equal(depth, ref_depth)
    # the bounding box alone (not widened) misses particles whose column stands outside
    b = region.bounds
    lay = geo.lattice.layers(np.array(b[:2]), np.array(b[2:]), 1, 3, above=True)
    inside = shapely.contains_xy(region, lay.position[:, 0], lay.position[:, 1])
    assert inside.sum() < pos.shape[0]


def test_interval_cover_equals_the_whole_terrain_clipped(tmp_path):
    """(a) erodible.x_m: laid over the interval's columns only, the same particles as
    layers over the whole terrain kept in x_m."""
    dem = bumpy_dem(tmp_path / "dem.tif")
    geo = build(scenario(tmp_path, dem, {"x_m": [8.0, 12.0], "thickness_m": 0.75}))
    pos, depth = cover_of(geo)
    lat = geo.lattice
    xmin, xmax, ymin, ymax = geo.surface.extent()
    lay = lat.layers(np.array([xmin, ymin]), np.array([xmax, ymax]), 1, 3, above=True)
    keep = (lay.position[:, 0] >= 8.0) & (lay.position[:, 0] < 12.0)
    np.testing.assert_array_equal(pos, lay.position[keep])
    np.testing.assert_array_equal(depth, (3 - lay.layer[keep] + 0.5) * lat.spacing)


@pytest.mark.parametrize("kind", ["shp", "geojson"])
def test_thickness_from_the_file_and_the_key_overriding_it(tmp_path, kind):
    """(b) An ENT file with thickness = 0.3 m at l0 = 0.1 m gives 3 layers (the build notes
    say where the thickness came from); erodible.thickness_m = 0.5 m overrides it (5
    layers) with a note naming both values."""
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)
    square = [(6.0, 4.0), (9.0, 4.0), (9.0, 7.0), (6.0, 7.0)]
    if kind == "shp":
        ent = polygon_shapefile(tmp_path / "ent.shp", [square], [0.3])
    else:
        ent = polygon_geojson(tmp_path / "ent.geojson", [square], [0.3])
    geo = build(scenario(tmp_path, dem, {"file": str(ent)}, spacing=0.1))
    _, depth = cover_of(geo)
    np.testing.assert_allclose(np.unique(depth), [0.05, 0.15, 0.25])
    assert any("0.3 m" in w and "'thickness' attribute" in w for w in geo.warnings), geo.warnings
    assert not any("overrides" in w for w in geo.warnings)

    geo = build(scenario(tmp_path, dem, {"file": str(ent), "thickness_m": 0.5}, spacing=0.1))
    _, depth = cover_of(geo)
    np.testing.assert_allclose(np.unique(depth), [0.05, 0.15, 0.25, 0.35, 0.45])
    note = [w for w in geo.warnings if "overrides" in w]
    assert len(note) == 1 and "0.5 m" in note[0] and "(0.3 m)" in note[0], geo.warnings
    assert ent.name in note[0] and "erodible.thickness_m" in note[0]


def test_no_thickness_anywhere_falls_back_with_a_note(tmp_path):
    """Neither erodible.thickness_m nor a file attribute: 0.25 m, and a note says so (a
    file feature without the attribute, and an inline polygon)."""
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)
    square = [(6.0, 4.0), (9.0, 4.0), (9.0, 7.0), (6.0, 7.0)]
    ent = polygon_shapefile(tmp_path / "ent.shp", [square], None)
    geo = build(scenario(tmp_path, dem, {"file": str(ent)}))
    np.testing.assert_allclose(np.unique(cover_of(geo)[1]), [0.125])
    assert any("no 'thickness' value" in w and "0.25 m" in w for w in geo.warnings)
    inline = {"coordinates_m": [list(p) for p in square]}
    geo = build(scenario(tmp_path, dem, inline))
    np.testing.assert_allclose(np.unique(cover_of(geo)[1]), [0.125])
    assert any("erodible.thickness_m is not set" in w and "0.25 m" in w for w in geo.warnings)


def test_polygons_of_different_thickness(tmp_path):
    """(c) Two overlapping polygons, 0.25 m and 0.75 m thick (1 and 3 layers at
    l0 = 0.25 m): each has its own layers, the thicker wins where they overlap — the same
    particles as layers over the whole terrain clipped to each — and a release laid
    across both starts on top of the cover at every place (its first layer (n + ½) l0
    above the bed, n the cover's layers there). The size estimate counts the cover."""
    dem = bumpy_dem(tmp_path / "dem.tif")
    thin = [(3.0, 2.0), (12.0, 2.0), (12.0, 12.0), (3.0, 12.0)]
    thick = [(10.0, 4.0), (18.0, 4.0), (18.0, 10.0), (10.0, 10.0)]
    gj = polygon_geojson(tmp_path / "ent.geojson", [thin, thick], [0.25, 0.75])
    release = {"kind": "layer", "x_m": [8.0, 14.0], "y_m": [5.0, 9.0], "thickness_m": 0.5}
    sizes = []
    geo = build(scenario(tmp_path, dem, {"file": str(gj)}, release=release), sizes)
    pos, depth = cover_of(geo)
    ref_pos, ref_depth = brute_force(geo, [(Polygon(thin), 1), (Polygon(thick), 3)])
    np.testing.assert_array_equal(pos, ref_pos)
    np.testing.assert_array_equal(depth, ref_depth)
    in_thick = shapely.contains_xy(Polygon(thick), pos[:, 0], pos[:, 1])
    np.testing.assert_allclose(np.unique(depth[in_thick]), [0.125, 0.375, 0.625])
    np.testing.assert_allclose(np.unique(depth[~in_thick]), [0.125])
    # the release: 2 layers above 1 or 3 cover layers (or none, outside both polygons)
    fluid = geo.fluid
    lat = geo.lattice
    x, y = fluid[:, 0], fluid[:, 1]
    nrm = lat.normal(x, y)
    above = (fluid[:, 2] - geo.surface.height(x, y)) * nrm[:, 2]  # normal distance, m
    k = np.rint(above / lat.spacing - 0.5).astype(int)  # 0 = the layer on the bed
    over_thick = shapely.contains_xy(Polygon(thick), x, y)
    over_thin = shapely.contains_xy(Polygon(thin), x, y) & ~over_thick
    assert over_thick.any() and over_thin.any()
    assert set(k[over_thick]) == {3, 4} and set(k[over_thin]) == {1, 2}
    # no release particle sits on a cover particle
    assert cKDTree(pos).query(fluid, k=1)[0].min() > 0.5 * lat.spacing
    estimate = next(p for p in sizes if p.what.startswith("the erodible cover"))
    assert 0.7 < estimate.particles / pos.shape[0] < 1.5, (estimate.particles, pos.shape[0])


def test_cover_file_with_a_line_is_refused(tmp_path):
    """A cover file must hold polygons: a line is named with the file and the key."""
    import shapefile

    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)
    with shapefile.Writer(str(tmp_path / "line"), shapeType=shapefile.POLYLINE) as w:
        w.field("name", "C")
        w.line([[[1.0, 1.0], [5.0, 5.0]]])
        w.record("l")
    with pytest.raises(terrain_module.ScenarioError) as err:
        build(scenario(tmp_path, dem, {"file": str(tmp_path / "line.shp")}))
    msg = str(err.value)
    assert "erodible.file" in msg and "line.shp" in msg and "polygon" in msg, msg
