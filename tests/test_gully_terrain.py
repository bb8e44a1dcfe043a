"""The built-in gully-terrain scenario: its shipped inputs are what the script makes, the
terrain is what docs/gully.md says (a ~90 m drop gully flattening into a runout), and the
scenario builds (tests/test_run_outputs.py steps every built-in)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np

from nadare.io.gis import read_dem
from nadare.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "src/nadare/scenario/builtin/gully-terrain"


def _script():
    spec = importlib.util.spec_from_file_location(
        "make_gully_terrain", ROOT / "scripts/make_gully_terrain.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_shipped_inputs_are_what_the_script_makes(tmp_path):
    made = _script().make(tmp_path)
    shipped, fresh = read_dem(SHIPPED / "dem.tif"), read_dem(made["dem"])
    assert shipped.crs == fresh.crs and shipped.crs.to_epsg() == 6676
    assert shipped.transform == fresh.transform
    np.testing.assert_array_equal(shipped.data, fresh.data)
    for name in ("release", "cover", "path"):
        a = json.loads((SHIPPED / f"{name}.geojson").read_text())
        b = json.loads(made[name].read_text())
        assert a == b, name


def test_terrain_is_a_90m_gully_into_a_runout():
    m = _script()
    dem = read_dem(SHIPPED / "dem.tif")
    assert not np.isnan(dem.data).any()
    x0, x1 = m.RELEASE[0], m.RELEASE[1]
    # drop from the release's centre to the lowest point: "~90 m" (SPEC §5, case 2)
    drop = m.surface(np.array([(x0 + x1) / 2]), np.array([m.Y_AXIS]))[0] - dem.data.min()
    assert 80.0 < drop < 100.0
    # the thalweg is the lowest line of every cross-section in the gully
    col = int((100.0) / m.CELL)
    section = dem.data[:, col]
    row_axis = int((m.WIDTH - m.Y_AXIS) / m.CELL)
    assert abs(int(np.argmin(section)) - row_axis) <= 1
    # the side walls stand D0 above the thalweg at one half-width; the runout is flat
    assert section.max() - section.min() > m.D0
    assert np.ptp(dem.data[:, -20:]) < 1e-6


def test_gully_scenario_particles():
    from nadare.scenario.build import estimate, resolve

    s = load_scenario("gully-terrain")
    assert [v.name for v in s.variants] == ["full", "bingham"]
    p = estimate(resolve(s))
    # 20 m × 12 m in plan, 1.5 m thick at l0 = 0.75 m: 2 layers on ~27 m of 42° slope
    assert 1000 < p["fluid"] < 1500
    assert p["erodible"] > 4000  # the cover over 120 m × 20 m (and up the side walls)
