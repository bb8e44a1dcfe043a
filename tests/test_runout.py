"""Runout as AvaFrame's AIMEC measures it (peak pressure ≥ a threshold, along the path),
the front's runout, and the maps' class limits chosen from the data (issue 18)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from rasterio.transform import from_origin
from terrain_inputs import plane_dem, polygon_shapefile, write_scenario

from nadare.analysis.maps import PRESSURE_THRESHOLDS_KPA, map_levels, nice_levels
from nadare.geometry.grid import Raster
from nadare.runner import run
from nadare.scenario.outputs import front_runout, ppr_runout

SLOPE = 30.0  # ° of the synthetic plane, z = tan(SLOPE) (L − x)
LENGTH = 60.0  # m


def _plane(cell: float = 1.0) -> tuple[Raster, object]:
    """A 60 m × 20 m grid of ``cell`` (lower-left corner 0, 0) and its plane's height."""
    cols, rows = int(LENGTH / cell), int(20.0 / cell)
    grid = Raster(np.zeros((rows, cols)), from_origin(0.0, 20.0, cell, cell), None, "GTiff")

    def height(x, y=None):
        return math.tan(math.radians(SLOPE)) * (LENGTH - np.asarray(x, dtype=float))

    return grid, height


def test_ppr_runout_on_a_plane_has_the_closed_form_answer():
    """ppr = 50 kPa for x < 30 m, 0.5 kPa beyond: the 1 kPa runout is at 30 m (± half a
    cell) from the path's start; α from the release's top is the plane's slope."""
    cell = 1.0
    grid, height = _plane(cell)
    x = np.asarray(grid.x_centers)
    ppr = np.where(x < 30.0, 50.0, 0.5)[None, :].repeat(grid.shape[0], axis=0)
    path = np.array([[0.0, 10.0], [LENGTH, 10.0]])
    release_start = 5.0  # the release's top lies 5 m down the path
    top = float(height(release_start))
    out = ppr_runout(path, grid, ppr, 1.0, height, release_start, top)
    assert out["runout_ppr_m"] == pytest.approx(30.0, abs=cell / 2)
    assert out["runout_ppr_from_release_m"] == pytest.approx(out["runout_ppr_m"] - 5.0)
    assert out["travel_angle_ppr_deg"] == pytest.approx(SLOPE, abs=1e-9)
    px, py, pz = out["runout_ppr_point"]
    assert py == pytest.approx(10.0) and pz == pytest.approx(float(height(px)))
    assert out["runout_pressure_kpa"] == 1.0 and out["runout_half_width_m"] == 300.0
    # a higher threshold than any cell: no runout, the threshold still reported
    none = ppr_runout(path, grid, ppr, 100.0, height, release_start, top)
    assert none["runout_ppr_m"] is None and none["runout_pressure_kpa"] == 100.0
    # cells farther from the path than the half width do not count
    far = ppr.copy()
    far[0, 45] = 80.0  # row 0: y = 19.5 m, 9.5 m from the path
    assert ppr_runout(path, grid, far, 1.0, height, half_width_m=20.0)[
        "runout_ppr_m"
    ] == pytest.approx(45.5)
    assert ppr_runout(path, grid, far, 1.0, height, half_width_m=5.0)[
        "runout_ppr_m"
    ] == pytest.approx(29.5)


def test_ppr_runout_2d_path_is_x():
    grid, height = _plane(0.5)
    grid = Raster(np.zeros((1, 120)), from_origin(0.0, 0.25, 0.5, 0.5), None, "GTiff")
    x = np.asarray(grid.x_centers)
    ppr = np.where(x < 20.0, 5.0, 0.0)[None, :]
    out = ppr_runout(np.array([[2.0]]), grid, ppr, 1.0, height, 0.0, float(height(2.0)))
    assert out["runout_ppr_m"] == pytest.approx(18.0, abs=0.25)
    assert out["travel_angle_ppr_deg"] == pytest.approx(SLOPE)
    assert out["runout_half_width_m"] is None and len(out["runout_ppr_point"]) == 2


def _is_round(v: float) -> bool:
    """At most two significant digits (1, 2, 5 × 10^k, or a linear scale's tick: 1.2, 3.5)."""
    return float(f"{v:.2g}") == v


@pytest.mark.parametrize(
    "low, high", [(30.0, 300.0), (1.0, 3.0), (1.2, 1.8), (0.01, 40.0), (0.002, 0.004)]
)
def test_adaptive_levels_are_round_increasing_and_inside_the_data(low, high):
    values = np.random.default_rng(1).uniform(low, high, 2000)
    values = np.concatenate([values, np.zeros(500), np.full(10, np.nan)])  # ignored
    lv = nice_levels(values)
    assert lv and all(b > a for a, b in zip(lv, lv[1:], strict=False))
    positive = values[np.isfinite(values) & (values > 0)]
    assert lv[-1] <= positive.max()
    assert lv[0] <= np.quantile(positive, 0.05)  # at least 95 % of the flow is drawn
    assert lv[0] >= np.quantile(positive, 0.05) / 2.5 - 1e-12
    assert len(lv) <= 4 and all(_is_round(v) for v in lv), lv


def test_pressure_levels_keep_the_hazard_thresholds_inside_the_range():
    ppr = np.random.default_rng(2).lognormal(np.log(20.0), 1.0, 3000)  # ≈ 4 … 100 kPa
    lv = map_levels("ppr", ppr, None)
    inside = [t for t in PRESSURE_THRESHOLDS_KPA if lv[0] <= t <= ppr.max()]
    assert inside and set(inside) <= set(lv)
    assert all(b > a for a, b in zip(lv, lv[1:], strict=False)) and lv[-1] <= ppr.max()


def test_levels_given_are_used_as_they_are_and_empty_data_falls_back():
    data = np.full((4, 4), 80.0)
    assert map_levels("ppr", data, [1, 10, 30]) == [1.0, 10.0, 30.0]
    assert map_levels("pft", np.zeros((3, 3)), None) == [0.1, 0.5, 1.0]
    assert map_levels("deposit", np.full(3, np.nan), None) == [0.1, 0.5, 1.0]
    assert nice_levels(np.zeros(5)) is None


def test_front_runout_reads_the_largest_front_s(tmp_path):
    table = tmp_path / "timeseries.csv"
    table.write_text("t,front_s,travel_angle_deg\n0,0,nan\n1,4.5,33\n2,7.5,31\n3,7.0,30\n")
    assert front_runout(table) == {"runout_front_m": 7.5, "travel_angle_front_deg": 31.0}
    (tmp_path / "x.csv").write_text("t,front\n0,1\n")
    assert front_runout(tmp_path / "x.csv")["runout_front_m"] is None


def test_terrain_run_json_has_both_runouts_and_the_timeseries_figure(tmp_path):
    """A few steps of a 3 m × 3 m release on a 35° plane (as tests/test_peak_files.py)."""
    dem = plane_dem(tmp_path / "dem.tif", 35.0, 30.0, 12.0, 0.5, origin=(500.0, 1000.0))
    rel = polygon_shapefile(
        tmp_path / "rel.shp",
        [[(502.0, 1004.0), (505.0, 1004.0), (505.0, 1007.0), (502.0, 1007.0)]],
        thickness=[0.6],
    )
    scenario = {
        "name": "runout",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant", "wall_viscosity_m2_s": 0.0625},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [{"kind": "layer", "file": str(rel)}],
        "numerics": {"spacing_m": 0.3, "end_time_s": 0.5, "max_dt_s": 0.01},
        # a tiny threshold: after four steps the flow is slow
        "output": {"snapshot_interval_s": 1.0, "runout_pressure_kpa": 1e-6},
    }
    sc = write_scenario(tmp_path / "runout.toml", scenario)
    out = run(sc, out=tmp_path / "out", quiet=True, progress=False, max_steps=4)
    terrain = json.loads((out / "run.json").read_text())["terrain"]
    assert terrain["runout_pressure_kpa"] == 1e-6
    assert terrain["runout_front_m"] is not None and terrain["runout_ppr_m"] is not None
    assert terrain["runout_ppr_m"] > terrain["release_top_path_m"]
    assert terrain["runout_ppr_from_release_m"] == pytest.approx(
        terrain["runout_ppr_m"] - terrain["release_top_path_m"]
    )
    assert 0.0 < terrain["travel_angle_ppr_deg"] < 90.0
    assert (out / "figures" / "timeseries.png").stat().st_size > 1000
    assert (out / "figures" / "map_ppr.png").stat().st_size > 1000
    text = (out / "report.md").read_text()
    assert "runout, front of the flow" in text and "AIMEC" in text


def test_a_spike_does_not_put_the_whole_flow_in_one_class():
    """avaKot after 3 s: pft about 0.5–1.5 m everywhere and one cell of 5.3 m; the
    classes follow the bulk (not 0.1 / 0.2 / 5 m, where every cell fell in 0.2–5 m)."""
    rng = np.random.default_rng(3)
    pft = np.concatenate([rng.uniform(0.3, 1.6, 1500), [5.3]])
    lv = nice_levels(pft)
    inside = [(pft >= a) & (pft < b) for a, b in zip(lv, lv[1:], strict=False)]
    assert max(c.mean() for c in inside) < 0.8, lv
    assert lv[-1] <= 5.3
