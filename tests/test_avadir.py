"""AvaFrame avalanche directories in (issue 18): ``nadare run AVADIR`` and
``nadare import AVADIR`` on small directories the tests write (DEM + REL + ENT + DAM +
LINES, with and without .prj, plus inputs nadare does not use)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import rasterio
import shapefile
from terrain_inputs import UTM, plane_dem, polygon_shapefile
from typer.testing import CliRunner

from nadare import runner
from nadare.cli import app
from nadare.scenario.avadir import FLUID_BUDGET, choose_spacing
from nadare.scenario.load import ScenarioError, load_scenario

SLOPE_DEG = 35.0
LENGTH, WIDTH = 60.0, 20.0


def _height(x: float) -> float:
    """The test DEM's height (m) at x (m): a plane falling along +x."""
    return float(np.tan(np.radians(SLOPE_DEG)) * (LENGTH - x))


def _prj(path: Path) -> None:
    path.with_suffix(".prj").write_text(rasterio.crs.CRS.from_string(UTM).to_wkt())


def _line_file(path: Path, points, z=None, slope=None) -> Path:
    """A (PolyLineZ when z is given) line shapefile with a .prj; ``slope`` attribute."""
    kind = shapefile.POLYLINEZ if z is not None else shapefile.POLYLINE
    with shapefile.Writer(str(path.with_suffix("")), shapeType=kind) as w:
        w.field("name", "C")
        if slope is not None:
            w.field("slope", "N", decimal=2)
        if z is not None:
            w.linez([[[x, y, zz] for (x, y), zz in zip(points, z, strict=True)]])
        else:
            w.line([[list(p) for p in points]])
        w.record(path.stem, *([slope] if slope is not None else []))
    _prj(path)
    return path


def _point_file(path: Path, xy) -> Path:
    with shapefile.Writer(str(path.with_suffix("")), shapeType=shapefile.POINT) as w:
        w.field("name", "C")
        w.point(*xy)
        w.record(path.stem)
    _prj(path)
    return path


def avalanche_directory(
    root: Path, dem_prj: bool = True, releases: int = 1, extras: bool = True
) -> Path:
    """A small avalanche directory: a 35° plane DEM (1 m cells), a 4 m × 4 m release of
    0.4 m, an entrainment area of 0.3 m below it, a dam crest across the slope (2 m above
    the bed, faces at 50°), the AIMEC path line, and (``extras``) RES, SECREL, POINTS and
    com2AB's path, which nadare does not use."""
    inputs = root / "Inputs"
    for sub in ("REL", "ENT", "DAM", "LINES", "RES", "SECREL", "POINTS"):
        (inputs / sub).mkdir(parents=True, exist_ok=True)
    plane_dem(inputs / "slope.asc", SLOPE_DEG, LENGTH, WIDTH, 1.0, crs=None)
    if dem_prj:
        _prj(inputs / "slope.asc")
    for i in range(releases):
        y0 = 4.0 + 6.0 * i
        polygon_shapefile(
            inputs / "REL" / f"rel{'ABC'[i]}.shp",
            [[(6.0, y0), (10.0, y0), (10.0, y0 + 4.0), (6.0, y0 + 4.0)]],
            thickness=[0.4],
        )
    polygon_shapefile(
        inputs / "ENT" / "ent.shp",
        [[(12.0, 2.0), (20.0, 2.0), (20.0, 18.0), (12.0, 18.0)]],
        thickness=[0.3],
    )
    crest = [(40.0, 1.0), (40.0, 19.0)]
    _line_file(inputs / "DAM" / "dam.shp", crest, z=[_height(40.0) + 2.0] * 2, slope=50.0)
    _line_file(inputs / "LINES" / "path_aimec.shp", [(2.0, 6.0), (58.0, 6.0)])
    if extras:
        _line_file(inputs / "LINES" / "pathAB.shp", [(2.0, 6.0), (58.0, 6.0)])
        polygon_shapefile(inputs / "RES" / "forest.shp", [[(30.0, 0.0), (35.0, 0.0), (35.0, 5.0)]])
        polygon_shapefile(
            inputs / "SECREL" / "sec.shp",
            [[(30.0, 10.0), (35.0, 10.0), (35.0, 15.0)]],
            thickness=[0.5],
        )
        _point_file(inputs / "POINTS" / "split.shp", (45.0, 6.0))
    return root


def test_directory_maps_to_a_scenario(tmp_path):
    root = avalanche_directory(tmp_path / "avaTest")
    s = load_scenario(root)
    inputs = (root / "Inputs").resolve()
    assert s.name == "avaTest"
    assert s.domain.surface.path == str(inputs / "slope.asc")
    assert [r.file for r in s.release] == [str(inputs / "REL" / "relA.shp")]
    assert s.erodible.file == str(inputs / "ENT" / "ent.shp")
    # the ENT thickness attribute (0.3 m), not the schema's default
    assert s.erodible.thickness_m == pytest.approx(0.3)
    assert s.erosion is not None and s.erosion.erosion and s.erosion.deposition
    assert [(d.kind, d.file) for d in s.structures] == [("dam", str(inputs / "DAM" / "dam.shp"))]
    assert s.output.path_file == str(inputs / "LINES" / "path_aimec.shp")
    assert s.material.rheology == "bingham-dilatant"
    # l0 = thickness / k, the largest k ≤ 4 within the budget: a 6.4 m³ release → 4 layers
    assert s.numerics.spacing_m == pytest.approx(0.1)
    warned = "\n".join(s.imported.warnings)
    for name in ("forest.shp", "sec.shp", "split.shp", "pathAB.shp"):
        assert name in warned, warned
    assert s.imported.avalanche_directory == str(root.resolve())


def test_overrides_apply_to_a_directory(tmp_path):
    root = avalanche_directory(tmp_path / "avaTest", extras=False)
    s = load_scenario(root, ["numerics.spacing_m=0.2", "erodible.thickness_m=0.4"])
    assert s.numerics.spacing_m == 0.2 and s.erodible.thickness_m == 0.4
    assert s.imported.warnings == []


def test_import_prints_the_scenario_that_run_would_run(tmp_path):
    root = avalanche_directory(tmp_path / "avaTest")
    res = CliRunner().invoke(app, ["import", str(root)])
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert "# spacing l0 = 0.1 m" in text
    assert "# warning: Inputs/RES/forest.shp: ignored" in text
    case = tmp_path / "elsewhere" / "case.toml"
    case.parent.mkdir()
    case.write_text(text)
    tomllib.loads(text)
    # the file (absolute paths) loads to the same scenario as the directory
    assert load_scenario(case).model_dump() == load_scenario(root).model_dump()


def test_dem_without_prj_takes_the_shapefiles_crs(tmp_path):
    root = avalanche_directory(tmp_path / "avaNoPrj", dem_prj=False, extras=False)
    checked = runner.check(load_scenario(root, ["numerics.spacing_m=0.2"]))
    ((_, _, geo),) = checked
    assert geo.terrain.crs is not None and geo.terrain.crs.to_epsg() == 32633
    assert any("has no CRS" in w for w in geo.terrain.warnings), geo.terrain.warnings


def test_run_writes_into_outputs_nadare_with_its_warnings(tmp_path):
    root = avalanche_directory(tmp_path / "avaTest")
    out = runner.run(
        root,
        overrides=["numerics.spacing_m=0.2", "numerics.end_time_s=0.2", "output.figures=false"],
        quiet=True,
        progress=False,
    )
    assert out == (root / "Outputs" / "nadare").resolve() or out == root / "Outputs" / "nadare"
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "completed", info["reason"]
    assert any("forest.shp" in w for w in info["warnings"])
    saved = tomllib.loads((out / "scenario.toml").read_text())
    assert saved["numerics"]["spacing_m"] == 0.2
    assert saved["erodible"]["thickness_m"] == pytest.approx(0.3)
    assert saved["imported"]["avalanche_directory"] == str(root.resolve())
    assert len(list((out / "peakFiles").glob("*_ppr.asc"))) == 1


def test_several_release_files_are_variants_with_their_peak_files_together(tmp_path):
    from nadare.scenario.load import expand_variants
    from nadare.variants import LocalExecutor, run_comparison

    root = avalanche_directory(tmp_path / "avaTwo", releases=2, extras=False)
    s = load_scenario(root)
    assert [v.name for v in s.variants] == ["relA", "relB"]
    (_, a), (_, b) = expand_variants(s)
    assert a.release[0].file.endswith("relA.shp") and b.release[0].file.endswith("relB.shp")
    fast = ["numerics.spacing_m=0.2", "numerics.end_time_s=0.05", "output.figures=false"]
    out = run_comparison(
        load_scenario(root, fast), runner.default_results(s), LocalExecutor(1), threads=1
    )
    assert out == root.resolve() / "Outputs" / "nadare"
    # AIMEC reads one module's runs from Outputs/<module>/peakFiles: both releases there
    names = sorted(p.name.split("_")[0] for p in (out / "peakFiles").glob("*_ppr.asc"))
    assert names == ["relA", "relB"]


@pytest.mark.parametrize(
    ("break_it", "message"),
    [
        (lambda i: (i / "slope.asc").unlink(), "no DEM"),
        (lambda i: plane_dem(i / "other.tif", 30.0, 10.0, 10.0, 1.0), "2 rasters could be the DEM"),
        (lambda i: [p.unlink() for p in (i / "REL").iterdir()], "no release area"),
        (
            lambda i: (
                [p.unlink() for p in (i / "REL").iterdir()]
                and polygon_shapefile(
                    i / "REL" / "relB.shp", [[(6.0, 4.0), (10.0, 4.0), (10.0, 8.0)]]
                )
            ),
            "has no 'thickness' value",
        ),
        (
            lambda i: polygon_shapefile(
                i / "ENT" / "ent2.shp", [[(6.0, 4.0), (10.0, 4.0), (10.0, 8.0)]], [0.2]
            ),
            "2 shapefiles",
        ),
    ],
)
def test_bad_directories_say_what_is_wrong(tmp_path, break_it, message):
    root = avalanche_directory(tmp_path / "avaBad", extras=False)
    break_it(root / "Inputs")
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(root)
    assert "avaBad" in str(info.value)


def test_a_folder_without_inputs_is_not_a_scenario(tmp_path):
    with pytest.raises(ScenarioError, match="avalanche directory"):
        load_scenario(tmp_path)
    res = subprocess.run(
        [sys.executable, "-m", "nadare", "import", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "no Inputs/ folder" in res.stderr


def test_spacing_is_the_thickness_over_a_whole_number_of_layers():
    # a small release: four layers
    assert choose_spacing(1000.0, 1.0) == (0.25, 4)
    # budget l = (V / N)^(1/3) = 0.3 m for 2,700 m³: floor(1.0 / 0.3) = 3 layers
    assert choose_spacing(2700.0, 1.0) == (pytest.approx(1.0 / 3.0, rel=1e-3), 3)
    assert 2700.0 / (1.0 / 3.0) ** 3 <= FLUID_BUDGET * 1.001
    # a large release keeps one layer whatever the count
    assert choose_spacing(1.0e8, 1.0) == (1.0, 1)


# -------------------------------------------------- the first run on a real DEM (issue 18)


def test_defaults_for_a_dem_come_from_the_dem(tmp_path):
    from nadare.scenario.build import estimate, resolve

    root = avalanche_directory(tmp_path / "avaTest", extras=False)
    s = resolve(load_scenario(root, ["numerics.spacing_m=0.2"]))
    # the blow-up speed from the DEM's relief (60 m of 35° plane), not a 3000 m mountain
    relief = np.tan(np.radians(SLOPE_DEG)) * LENGTH
    assert s.numerics.fail_speed_m_s == pytest.approx(10 * np.sqrt(2 * 9.81 * relief), rel=1e-3)
    # ν_wall: the snow scenarios' value, with no warning
    assert s.material.wall_viscosity_m2_s == 0.0625
    from nadare.scenario.build import wall_drag_warning

    assert wall_drag_warning(s) is None
    glued = resolve(load_scenario(root, ["material.wall_viscosity_m2_s=625"]))
    assert "glues the snow to the bed" in wall_drag_warning(glued)
    # peak speed of the step estimate: the energy line of a slide at φ = 24° from the
    # release top (x = 6 m) to the path's end (x = 58 m) on the 35° plane
    ((_, sr, geo),) = runner.check(load_scenario(root, ["numerics.spacing_m=0.2"]))
    e = estimate(sr, geo)
    head = (np.tan(np.radians(SLOPE_DEG)) - np.tan(np.radians(24.0))) * (58.0 - 6.0)
    assert e["peak_speed_m_s"] == pytest.approx(np.sqrt(2 * 9.81 * head), rel=0.05)


def test_a_dem_run_can_choose_its_raster_cell(tmp_path):
    """output.raster_cell_m on a DEM run: cells of that size from the DEM's north-west
    corner over its extent, in the DEM's format and CRS (default: the DEM's own grid)."""
    root = avalanche_directory(tmp_path / "avaCell", extras=False)
    dem_path = root / "Inputs" / "slope.asc"
    with rasterio.open(dem_path) as ds:
        dem_shape, dem_bounds = ds.shape, ds.bounds
    ((_, _, own),) = runner.check(load_scenario(root, ["numerics.spacing_m=0.2"]))
    assert own.terrain.grid.shape == dem_shape
    ((_, _, fine),) = runner.check(
        load_scenario(root, ["numerics.spacing_m=0.2", "output.raster_cell_m=0.5"])
    )
    g = fine.terrain.grid
    assert g.shape == (2 * dem_shape[0], 2 * dem_shape[1]) and g.cell_size == (0.5, 0.5)
    assert g.bounds == pytest.approx(
        (dem_bounds.left, dem_bounds.bottom, dem_bounds.right, dem_bounds.top)
    )
    assert g.driver == "AAIGrid"
    # the bed's height at the cell centres (the plane, away from the dam)
    xc, yc = g.x_centers[10], g.y_centers[4]
    assert g.data[4, 10] == pytest.approx(_height(xc), abs=1e-6)
    assert np.isfinite(yc)


def test_a_raster_cell_far_too_small_for_a_dem_is_refused_before_it_is_built(tmp_path):
    root = avalanche_directory(tmp_path / "avaTiny", extras=False)
    with pytest.raises(ScenarioError, match="output rasters"):
        runner.check(load_scenario(root, ["output.raster_cell_m=1e-5"]))


def test_validate_says_what_it_chose_for_a_directory(tmp_path):
    root = avalanche_directory(tmp_path / "avaVal")
    res = CliRunner().invoke(app, ["validate", str(root), "--set", "numerics.spacing_m=0.2"])
    assert res.exit_code == 0, res.output
    assert "AvaFrame avalanche directory" in res.stderr and "spacing l0 = 0.1 m" in res.stderr
    assert "warning: Inputs/RES/forest.shp: ignored" in res.stderr
    assert "then --set: numerics.spacing_m=0.2" in res.stderr
    assert "avaVal: valid (3D, l0 = 0.2 m)" in res.stdout
    assert "Δt at a peak speed of" in res.stdout
