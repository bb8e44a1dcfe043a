"""Bad terrain input: each case gives one message that names the problem and the place,
and nothing is written."""

from __future__ import annotations

import logging

import pytest
from terrain_inputs import plane_dem, polygon_geojson, polygon_shapefile, write_scenario

from nadare.runner import run
from nadare.scenario.build import build_geometry, build_particles, resolve
from nadare.scenario.load import ScenarioError, load_scenario

SQUARE = [(4.0, 4.0), (7.0, 4.0), (7.0, 7.0), (4.0, 7.0)]


def scenario(dem, release, structures=(), spacing=0.5, limit=2_000_000):
    return {
        "name": "bad",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant"},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [release],
        "structures": list(structures),
        "numerics": {"spacing_m": spacing, "end_time_s": 1.0},
        "limits": {"max_particles": limit},
    }


def build(tmp_path, data):
    s = resolve(load_scenario(write_scenario(tmp_path / "s.toml", data)))
    return build_particles(s, build_geometry(s))


def expect(tmp_path, data, *fragments):
    with pytest.raises(ScenarioError) as err:
        run(write_scenario(tmp_path / "s.toml", data), out=tmp_path / "out", quiet=True)
    for f in fragments:
        assert f in str(err.value), str(err.value)
    assert not (tmp_path / "out").exists()
    return str(err.value)


@pytest.fixture
def dem(tmp_path):
    return plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)


def test_release_outside_the_dem(tmp_path, dem):
    far = [(30.0, 4.0), (33.0, 4.0), (33.0, 7.0), (30.0, 7.0)]
    rel = {"kind": "layer", "coordinates_m": [list(p) for p in far], "thickness_m": 1.0}
    expect(tmp_path, scenario(dem, rel), "release[0]", "not inside the terrain")


def test_release_over_nodata(tmp_path):
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0, nodata_box=(5.0, 5.0, 6.0, 6.0))
    rel = {"kind": "layer", "coordinates_m": [list(p) for p in SQUARE], "thickness_m": 1.0}
    expect(tmp_path, scenario(dem, rel), "release[0]", "no-data")


def test_crs_mismatch_names_both_files(tmp_path, dem):
    shp = polygon_shapefile(tmp_path / "rel.shp", [SQUARE], [1.0], crs="EPSG:31287")
    msg = expect(tmp_path, scenario(dem, {"kind": "layer", "file": str(shp)}), "rel.shp")
    assert "dem.tif" in msg and "31287" in msg and "32633" in msg


def test_dem_without_crs_takes_the_polygons_crs(tmp_path, caplog):
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0, crs=None)
    gj = polygon_geojson(tmp_path / "rel.geojson", [SQUARE], [1.0])
    with caplog.at_level(logging.WARNING, logger="nadare"):
        p = build(tmp_path, scenario(dem, {"kind": "layer", "file": str(gj)}))
    assert p.n > 0
    text = " ".join(r.getMessage() for r in caplog.records)
    assert "dem.tif" in text and "32633" in text


def test_shapefile_without_thickness_and_no_default(tmp_path, dem):
    shp = polygon_shapefile(tmp_path / "rel.shp", [SQUARE], None)
    expect(tmp_path, scenario(dem, {"kind": "layer", "file": str(shp)}), "rel.shp", "thickness")


def test_structure_inside_the_release(tmp_path, dem):
    rel = {"kind": "layer", "coordinates_m": [list(p) for p in SQUARE], "thickness_m": 1.0}
    piles = {
        "kind": "piles",
        "name": "row",
        "center_m": [5.5, 5.5],
        "count": 2,
        "width_m": 0.5,
        "height_m": 1.5,
        "porosity": 0.5,
    }
    expect(tmp_path, scenario(dem, rel, [piles]), "structures[0] (row)", "release[0]")


def test_too_many_particles_suggests_a_spacing(tmp_path, dem):
    rel = {"kind": "layer", "coordinates_m": [list(p) for p in SQUARE], "thickness_m": 1.0}
    expect(
        tmp_path,
        scenario(dem, rel, spacing=0.1, limit=5000),
        "exceed limits.max_particles = 5000",
        "a spacing of about",
    )


def test_missing_dem_file(tmp_path):
    rel = {"kind": "layer", "coordinates_m": [list(p) for p in SQUARE], "thickness_m": 1.0}
    expect(tmp_path, scenario(tmp_path / "nope.tif", rel), "domain.surface.path", "nope.tif")
