"""AvaFrame-style peak files (peakFiles/<release>_<hash10>_C_<simType>_mps_<resType>),
GeoTIFF units and descriptions, and maps zoomed to the flow (issue 18)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin
from shapely.geometry import box
from terrain_inputs import plane_dem, polygon_shapefile, write_scenario

from helpers import run_json
from nadare.analysis.maps import flow_view, map_figure
from nadare.geometry.grid import Raster
from nadare.io.gis import same_crs
from nadare.runner import run
from nadare.scenario.load import scenario_hash
from nadare.scenario.outputs import map_view, peak_file_stem
from nadare.scenario.schema import Scenario

UNITS = {"pft": "m", "pfv": "m/s", "ppr": "kPa"}
DESCRIPTIONS = {
    "pft": "peak flow thickness",
    "pfv": "peak flow velocity",
    "ppr": "peak pressure",
}


def _scenario(dem, rel) -> dict:
    return {
        "name": "peak_files",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant", "wall_viscosity_m2_s": 0.0625},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [{"kind": "layer", "file": str(rel)}],
        "numerics": {"spacing_m": 0.3, "end_time_s": 0.5, "max_dt_s": 0.01},
        "output": {"snapshot_interval_s": 1.0},
    }


@pytest.fixture(scope="module")
def peak_run(tmp_path_factory):
    """A few steps of a 3 m × 3 m release on a 35° GeoTIFF plane (EPSG:32633), from a
    shapefile whose name has a "_" (rel_Kot.shp)."""
    tmp = tmp_path_factory.mktemp("peak")
    dem = plane_dem(tmp / "dem.tif", 35.0, 30.0, 12.0, 0.5, origin=(500.0, 1000.0))
    rel = polygon_shapefile(
        tmp / "rel_Kot.shp",
        [[(502.0, 1004.0), (505.0, 1004.0), (505.0, 1007.0), (502.0, 1007.0)]],
        thickness=[0.6],
    )
    sc = write_scenario(tmp / "peak.toml", _scenario(dem, rel))
    out = run(sc, out=tmp / "out", quiet=True, progress=False, max_steps=4)
    return out, dem


def _avaframe_parts(stem: str) -> list[str]:
    """AvaFrame's rule (fileHandlerUtils.makeSimFromResDF): the stem split on "_" is
    releaseName, simHash, C|D, simType, modelType, resType."""
    return stem.split("_")


def test_peak_file_names_follow_the_avaframe_rule(peak_run):
    out, _ = peak_run
    info = run_json(out)
    files = sorted(p for p in (out / "peakFiles").iterdir() if p.suffix in (".asc", ".tif"))
    assert len(files) == 6  # pft, pfv, ppr as .asc and .tif
    digest = info["scenario_sha256"][:10]
    for f in files:
        parts = _avaframe_parts(f.stem)
        assert len(parts) == 6, f.name
        release, sim_hash, modified, sim_type, model, res_type = parts
        assert release == "rel-Kot"  # the shapefile's stem, "_" -> "-"
        assert re.fullmatch(r"[0-9a-f]{10}", sim_hash) and sim_hash == digest
        assert modified == "C" and sim_type in ("null", "ent") and model == "mps"
        assert res_type in UNITS
    assert {_avaframe_parts(f.stem)[3] for f in files} == {"null"}  # no entrainment
    for ext in ("asc", "tif"):
        assert len(list((out / "peakFiles").glob(f"*_ppr.{ext}"))) == 1
    # run.json lists them (relative paths), deposit is not among them
    listed = info["terrain"]["peak_files"]
    assert sorted(listed) == sorted(f"peakFiles/{f.name}" for f in files)
    assert not any("deposit" in p or "pfd" in p for p in listed)
    manifest = (out / "manifest.json").read_text()
    assert all(p in manifest for p in listed)  # nadare's files (a rerun may replace them)


@pytest.mark.parametrize("res_type", sorted(UNITS))
def test_peak_files_hold_the_rasters_data_on_the_same_grid(peak_run, res_type):
    out, dem = peak_run
    with rasterio.open(dem) as d:
        transform, crs, shape = d.transform, d.crs, (d.height, d.width)
    with rasterio.open(out / "rasters" / f"{res_type}.tif") as r:
        reference = r.read(1)
        assert r.descriptions == (DESCRIPTIONS[res_type],)
        assert r.units == (UNITS[res_type],)
    if res_type == "ppr":
        assert reference.max() > 0.0
    for ext in ("asc", "tif"):
        (path,) = (out / "peakFiles").glob(f"*_{res_type}.{ext}")
        with rasterio.open(path) as r:
            assert r.transform == transform and (r.height, r.width) == shape
            assert same_crs(r.crs, crs), f"{path.name}: {r.crs}"
            np.testing.assert_array_equal(r.read(1), reference)
        if ext == "asc":
            assert path.with_suffix(".prj").exists()


@pytest.mark.parametrize("res_type", sorted(UNITS))
def test_peak_geotiff_says_what_it_holds(peak_run, res_type):
    out, _ = peak_run
    (path,) = (out / "peakFiles").glob(f"*_{res_type}.tif")
    with rasterio.open(path) as r:
        assert r.descriptions == (DESCRIPTIONS[res_type],)
        assert r.units == (UNITS[res_type],)
        tags = r.tags()
    assert tags["quantity"] == DESCRIPTIONS[res_type]
    assert tags["units"] == UNITS[res_type]
    assert tags["source"].startswith("nadare ")
    assert not path.with_suffix(".tif.aux.xml").exists()


def test_run_map_is_drawn(peak_run):
    out, _ = peak_run
    assert (out / "figures" / "map_ppr.png").stat().st_size > 1000


def test_sim_type_and_release_name(tmp_path):
    dem = plane_dem(tmp_path / "dem.tif", 35.0, 30.0, 12.0, 0.5, origin=(500.0, 1000.0))
    data = _scenario(dem, tmp_path / "sub dir" / "my_rel.shp")
    s = Scenario.model_validate(data)
    stem = peak_file_stem(s, "ppr")
    assert stem == f"my-rel_{scenario_hash(s)[:10]}_C_null_mps_ppr"
    eroding = Scenario.model_validate(data | {"erodible": {}, "erosion": {}})
    assert peak_file_stem(eroding, "pft").split("_")[3] == "ent"
    off = Scenario.model_validate(data | {"erodible": {}, "erosion": {"erosion": False}})
    assert peak_file_stem(off, "pft").split("_")[3] == "null"
    inline = data | {
        "release": [{"kind": "layer", "x_m": [1.0, 2.0], "y_m": [1.0, 2.0], "thickness_m": 0.5}]
    }
    stem = peak_file_stem(Scenario.model_validate(inline), "pfv")
    assert stem.split("_")[0] == "peak-files"  # the scenario's name, "_" -> "-"


# ---------------------------------------------------------------------------------------------
# Maps zoomed to the flow
# ---------------------------------------------------------------------------------------------


def _dem() -> Raster:
    """A 60 × 80 DEM of 2 m cells, x 1000–1160 m, y 1880–2000 m."""
    r, c = np.mgrid[0:60, 0:80].astype(float)
    z = 1000.0 + 3.0 * (80 - c) + 10.0 * np.sin(r / 6.0)
    return Raster(z, from_origin(1000.0, 2000.0, 2.0, 2.0), CRS.from_epsg(32633), "GTiff")


def test_map_zooms_to_the_flow_with_an_inset():
    dem = _dem()
    pft = np.zeros(dem.shape)
    pft[40:50, 60:70] = 1.0  # a corner: x 1120–1140 m, y 1900–1920 m
    view = map_view("flow", dem, pft)
    # 20 % of the 20 m box is 4 m < 5 cells = 10 m: the margin is 10 m
    assert view == pytest.approx((1110.0, 1890.0, 1150.0, 1930.0))
    fig = map_figure(dem, np.where(pft > 0, pft, np.nan), "t", "pft (m)", view=view)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((1110.0, 1150.0))
    assert ax.get_ylim() == pytest.approx((1890.0, 1930.0))
    (inset,) = ax.child_axes  # the whole DEM, the zoom box outlined
    assert inset.get_xlim() == pytest.approx((1000.0, 1160.0))
    assert inset.get_ylim() == pytest.approx((1880.0, 2000.0))
    (outline,) = inset.lines
    assert outline.get_xdata().min() == pytest.approx(1110.0)
    assert outline.get_ydata().max() == pytest.approx(1930.0)


def test_map_extent_dem_is_the_whole_dem():
    dem = _dem()
    pft = np.zeros(dem.shape)
    pft[40:50, 60:70] = 1.0
    assert map_view("dem", dem, pft) is None
    fig = map_figure(dem, np.where(pft > 0, pft, np.nan), "t", "pft (m)", view=None)
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((1000.0, 1160.0))
    assert ax.get_ylim() == pytest.approx((1880.0, 2000.0))
    assert not ax.child_axes


def test_flow_view_margin_extents_and_clipping():
    dem = _dem()
    none = np.zeros(dem.shape, dtype=bool)
    assert flow_view(dem, none) is None  # nothing reached: the whole DEM
    big = none.copy()
    big[10:30, 10:60] = True  # x 1020–1120, y 1940–1980: 100 m wide, margin 20 m
    assert flow_view(dem, big) == pytest.approx((1000.0, 1920.0, 1140.0, 2000.0))
    # an extent polygon beyond the cells widens the box
    view = flow_view(dem, big, [box(1020.0, 1900.0, 1030.0, 1950.0)])
    assert view == pytest.approx((1000.0, 1880.0, 1140.0, 2000.0))
    every = np.ones(dem.shape, dtype=bool)
    assert flow_view(dem, every) is None  # the box is the whole DEM
