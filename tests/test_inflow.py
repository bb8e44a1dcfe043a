"""Inflow sections (issue 17, docs/nesting.md): a uniform inflow into an inclined
channel reaches the steady film that its hydrograph describes, the volume that enters is
the hydrograph's integral, the snow count balances at every step, and a resumed run is
the same run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from terrain_inputs import bingham_sheet, write_scenario

from helpers import csv_rows as rows
from helpers import run_json, table
from nadare.geometry.gates import Gate
from nadare.geometry.inflow import INFLOW_ID_FLAG, InflowDrive, InflowSection
from nadare.geometry.terrain import InclinedPlane
from nadare.runner import run
from nadare.state import Kind, Particles

G = 9.81
L0, H, NU, THETA = 0.1, 0.5, 1.0, 30.0
#: Nusselt film (Bird, Stewart & Lightfoot 2002 §2.2): U = g sinθ h² / (3ν)
U_FILM = G * math.sin(math.radians(THETA)) * H**2 / (3 * NU)


def film(end: float, **inflow) -> dict:
    """2D Newtonian film on a 30° plane fed at x = 1 m with h = 0.5 m and the film's
    velocity, measured at x = 5 m, leaving at x = 8 m."""
    return {
        "name": "fed",
        "dimension": 2,
        "material": {"rheology": "newtonian", "density_kg_m3": 1000.0, "viscosity_m2_s": NU},
        "domain": {
            "kind": "terrain",
            "surface": {"kind": "plane", "slope_deg": THETA, "length_m": 12.0},
        },
        "inflows": [{"name": "feed", "x_m": 1.0, "depth_m": H, "velocity_m_s": U_FILM, **inflow}],
        "gates": [
            {"name": "mid", "x_m": 5.0, "hydrograph_segments": 1},
            {"name": "out", "x_m": 8.0, "outflow": True},
        ],
        "numerics": {"spacing_m": L0, "end_time_s": end, "max_dt_s": 0.005},
        "output": {
            "snapshot_interval_s": 100.0,
            "timeseries_interval_s": 0.0,
            "checkpoint_interval_s": 5.0,
            "figures": False,
        },
    }


def test_buffer_is_laid_on_the_lattice_and_moves_with_the_prescribed_flux():
    """Unit: on a 30° plane the initial buffer is 5 columns × 5 rows one l0 apart along
    and normal to the bed; after Δt = l0/u one column has entered and a new one is laid."""
    plane = InclinedPlane(THETA, 12.0)
    q = H * U_FILM
    section = InflowSection(
        "f", Gate.at_x("f", 1.0), plane, L0, 2, InflowDrive([0.0], [[H]], [[q]]), 5 * L0
    )
    pos, vel, ids = section.initial_particles()
    assert pos.shape == (25, 2) and np.all(ids & INFLOW_ID_FLAG)
    th = math.radians(THETA)
    tangent = np.array([math.cos(th), -math.sin(th)])
    normal = np.array([math.sin(th), math.cos(th)])
    base = np.array([1.0, plane.height(np.array([1.0]))[0]])
    s, n = (pos - base) @ tangent, (pos - base) @ normal
    np.testing.assert_allclose(np.unique(np.round(s / L0, 9)), [-4.5, -3.5, -2.5, -1.5, -0.5])
    np.testing.assert_allclose(np.unique(np.round(n / L0, 9)), [0.5, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_allclose(vel, np.tile(U_FILM * tangent, (25, 1)), rtol=1e-9)
    p = Particles.from_arrays(pos, np.full(25, Kind.FLUID, np.int8))
    p.id[:] = ids
    p.position += 0.3 * L0  # the step moved them anyhow: the section puts them back
    assert section.update(p, L0 / U_FILM)
    assert section.entered == 5 and section.inflow == 30 and p.n == 30
    assert section.ids.size == 25  # the released column is no longer tracked
    s = (p.position - base) @ tangent
    np.testing.assert_allclose(np.sort(np.unique(np.round(s / L0, 6))), np.arange(-4.5, 1, 1))


def test_uniform_inflow_reaches_the_film_it_describes(tmp_path):
    """h and U at x = 5 m, averaged over the last 6 s of 24 s, within 5 % of the
    inflow's (the Nusselt film); the volume that entered is Q t within 2 %; flowing +
    outflow − inflow is constant at every step."""
    end = 24.0
    out = run(write_scenario(tmp_path / "s.toml", film(end)), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    ts = table(out)
    balance = ts["fluid"] + ts["deposited"] + ts["lost"] + ts["outflow"] - ts["inflow"]
    assert np.all(balance == balance[0]) and balance[0] == 0
    assert ts["outflow"][-1] > 0  # the film went through the whole window
    hyd = rows(out / "hydrographs" / "mid.csv")
    t = np.array([float(r["t_s"]) for r in hyd])
    late = t > end - 6.0
    depth = np.array([float(r["mean_depth_m"]) for r in hyd])[late].mean()
    speed = np.array([float(r["velocity_m_s"]) for r in hyd])[late].mean()
    assert depth == pytest.approx(H, rel=0.05)
    assert speed == pytest.approx(U_FILM, rel=0.05)
    entered = info["terrain"]["inflows"]["feed"]["entered_volume_m3"]
    assert entered == pytest.approx(H * U_FILM * end, rel=0.02)
    # what passed the middle gate by the end is what entered, less what is still between
    volume_mid = float(hyd[-1]["volume_m3"])
    assert 0 < volume_mid < entered


def test_a_resumed_fed_run_is_the_same_run(tmp_path):
    from nadare.resume import resume

    case = write_scenario(tmp_path / "s.toml", film(3.0))
    whole = run(case, out=tmp_path / "whole", quiet=True)
    part = run(case, out=tmp_path / "part", quiet=True, max_steps=150)
    assert run_json(part)["status"] == "interrupted"
    resume(part, quiet=True, progress=False)
    a, b = table(whole), table(part)
    for name in ("fluid", "inflow", "kinetic_energy", "max_speed"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert rows(whole / "hydrographs" / "mid.csv") == rows(part / "hydrographs" / "mid.csv")


def test_inflow_keys_are_checked(tmp_path):
    from nadare.scenario.load import ScenarioError, load_scenario

    sc = film(1.0)
    del sc["inflows"][0]["velocity_m_s"]
    with pytest.raises(ScenarioError, match=r"inflows\.0\.depth_m.*go together"):
        load_scenario(write_scenario(tmp_path / "a.toml", sc))
    sc = film(1.0, hydrograph_file="nowhere.csv")
    with pytest.raises(ScenarioError, match=r"inflows\.0.*either depth_m"):
        load_scenario(write_scenario(tmp_path / "b.toml", sc))
    sc = film(1.0)
    sc["release"] = [{"kind": "layer", "x_m": [0.6, 0.9], "thickness_m": 0.3}]
    with pytest.raises(ScenarioError, match=r"inflows\.0 \(feed\).*overlaps a release"):
        run(write_scenario(tmp_path / "d.toml", sc), out=tmp_path / "d", quiet=True)
    sc = film(1.0)
    sc["inflows"][0]["x_m"] = 0.2  # the 0.5 m buffer would start off the terrain
    with pytest.raises(ScenarioError, match=r"inflows\.0 \(feed\).*off the terrain"):
        run(write_scenario(tmp_path / "c.toml", sc), out=tmp_path / "c", quiet=True)


def sheet(end: float) -> dict:
    """2D Bingham sheet released on a 30° plane (x = 1–4 m, 0.5 m thick), counted at
    x = 8 m."""
    gates = [{"name": "feed", "x_m": 5.0, "hydrograph_segments": 1}, {"name": "line", "x_m": 8.0}]
    output = {"snapshot_interval_s": 100.0, "timeseries_interval_s": 0.02, "figures": False}
    return bingham_sheet("parent", end, L0, gates, output)


def child_of(parent_file, **nest) -> dict:
    """The child of sheet(): no release, fed at x = 5 m by the parent's gate there."""
    child = sheet(3.0)
    child["name"] = "child"
    del child["release"]
    child["gates"] = [{"name": "line", "x_m": 8.0}]
    child["inflows"] = [{"name": "feed", "x_m": 5.0}]
    child["nest"] = {"parent_file": str(parent_file), "gate": "feed", "inflow": "feed", **nest}
    return child


def _window_mean(at: np.ndarray, t: np.ndarray, v: np.ndarray, window: float) -> np.ndarray:
    """The curve v(t), linear between its rows, averaged over [t − window/2, t + window/2]
    at each time of ``at`` (21 samples per window)."""
    offsets = np.linspace(-0.5 * window, 0.5 * window, 21)
    return np.interp(at[:, None] + offsets[None, :], t, v).mean(axis=1)


def test_a_child_fed_by_its_parent_reproduces_the_passing_curve(tmp_path):
    """Nesting consistency at the parent's own l0 ([nest]): a child run without the
    release, fed at x = 5 m by the parent's hydrograph there, passes the same volume at
    x = 8 m against time as the parent, within 5 % of the total passed. The parent runs
    first, beside the child; a second child run reuses it.

    Both curves are compared as averages over the inflow's smoothing window (0.1 s): the
    child is fed by the parent's flux averaged over that window, so it cannot follow the
    parent's curve more finely. Here 5 % is 4 particles; pointwise the curves differed by
    up to 5 particles (a lag of 0.04 s at 2.4 s) after a change of round-off alone
    (2026-12-22, the half-storage pressure product), against 3 before."""
    parent_file = write_scenario(tmp_path / "p.toml", sheet(3.0))
    case = write_scenario(tmp_path / "c.toml", child_of(parent_file))
    child = run(case, out=tmp_path / "runs" / "child", quiet=True)
    assert run_json(child)["status"] == "completed"
    (parent,) = (tmp_path / "runs").glob("parent-*")
    started = run_json(parent)["started"]
    a, b = table(parent, "gates.csv"), table(child, "gates.csv")
    total = a["line_volume"][-1]
    assert total > 0.5  # most of the 1.5 m² release has passed
    window = 0.1  # s, the inflow's smoothing_s (its default)
    child_curve = _window_mean(a["t"], b["t"], b["line_volume"], window)
    parent_curve = _window_mean(a["t"], a["t"], a["line_volume"], window)
    assert np.abs(child_curve - parent_curve).max() <= 0.05 * total
    fed = run_json(child)["terrain"]["inflows"]["feed"]["entered_volume_m3"]
    passed = float(rows(parent / "hydrographs" / "feed.csv")[-1]["volume_m3"])
    assert fed == pytest.approx(passed, rel=0.03)
    run(case, out=tmp_path / "runs" / "child", quiet=True)
    assert run_json(parent)["started"] == started  # reused, not run again


def test_a_finer_child_in_a_window_takes_in_its_parents_flow(tmp_path):
    """A child at half its parent's l0 (0.05 m), on a window of the plane (x = 4 – 9.5 m)
    with an outflow at x = 9 m: the volume it takes in is the volume of the parent's
    hydrograph within 2 %, nothing is lost, its terrain is only the window's, and its
    passing curve at x = 8 m stays within 10 % of the parent's (measured 7.6 %). The rest
    is resolution, not nesting: the parent itself at 0.05 m passes 33 % less by 3 s,
    because the wall stress ρ ν_wall u / (l0/2) grows as l0 shrinks (docs/nesting.md,
    docs/sensitivity.md)."""
    parent_file = write_scenario(tmp_path / "p.toml", sheet(3.0))
    sc = child_of(parent_file, window_m=[4.0, 9.5])
    sc["numerics"]["spacing_m"] = L0 / 2
    sc["gates"].append({"name": "out", "x_m": 9.0, "outflow": True})
    child = run(write_scenario(tmp_path / "c.toml", sc), out=tmp_path / "runs" / "c", quiet=True)
    info = run_json(child)
    assert info["status"] == "completed", info["reason"]
    (parent,) = (tmp_path / "runs").glob("parent-*")
    fed = info["terrain"]["inflows"]["feed"]["entered_volume_m3"]
    passed = float(rows(parent / "hydrographs" / "feed.csv")[-1]["volume_m3"])
    assert fed == pytest.approx(passed, rel=0.02)
    assert info["particles"]["lost"] == 0 and info["particles"]["outflow"] > 0
    ts = table(child)
    assert np.all(ts["fluid"] + ts["outflow"] - ts["inflow"] == 0)
    # the bed and its walls lie in the window only
    from nadare.io.checkpoint import read_checkpoint

    p, _ = read_checkpoint(child / "checkpoint.h5")
    static = p.position[p.kind != Kind.FLUID]
    assert static[:, 0].min() >= 4.0 - 4 * L0 and static[:, 0].max() <= 9.5 + 4 * L0
    a, b = table(parent, "gates.csv"), table(child, "gates.csv")
    total = a["line_volume"][-1]
    curve = np.interp(a["t"], b["t"], b["line_volume"])
    assert np.abs(curve - a["line_volume"]).max() <= 0.10 * total


def test_the_nest_map_shows_the_parents_flow_path_and_the_childs_window(tmp_path):
    """figures/map_nest.png of a 3D child ([nest] window_m): drawn from the parent's
    rasters/pft.tif and path.geojson over the uncut terrain; the window cuts the cover
    and the walls (no static particle outside it)."""
    from shapely.geometry import LineString

    from nadare.geometry.grid import Raster
    from nadare.io.gis import write_geojson, write_raster
    from nadare.scenario.build import check_scenario, resolve
    from nadare.scenario.load import load_scenario
    from nadare.scenario.nest_map import draw_nest_map

    parent = tmp_path / "parent-run"
    pft = np.zeros((10, 60))
    pft[3:7, :] = 0.4
    grid = Raster(pft, rasterio_affine(0.0, 1.0, 0.2), None, "GTiff")
    write_raster(parent / "rasters" / "pft.tif", pft, grid)
    write_geojson(parent / "path.geojson", [(LineString([(0, 0.5), (12, 0.5)]), {})], None)
    sc = film(1.0)
    sc["dimension"] = 3
    sc["domain"]["surface"]["width_m"] = 1.0
    sc["erodible"] = {"thickness_m": 0.2}
    sc["inflows"] = [{"name": "feed", "line_m": [[4.0, 0.0], [4.0, 1.0]]}]
    sc["gates"] = [{"name": "out", "line_m": [[8.0, 0.0], [8.0, 1.0]], "outflow": True}]
    parent_file = write_scenario(tmp_path / "p.toml", film(1.0))
    sc["nest"] = {
        "parent_file": str(parent_file),
        "gate": "mid",
        "inflow": "feed",
        "parent_out": str(parent),
        "window_m": [3.0, 0.0, 9.0, 1.0],
    }
    s = resolve(load_scenario(write_scenario(tmp_path / "c.toml", sc)))
    terrain = check_scenario(s).terrain
    # (cover particles sit along the bed's normal, so up to l0 off their column in plan)
    x = terrain.static[:, 0]
    assert x.min() >= 3.0 - L0 and x.max() <= 9.0 + L0
    out = draw_nest_map(tmp_path / "map_nest.png", s, terrain)
    assert out.stat().st_size > 10_000


def rasterio_affine(x0: float, y_top: float, cell: float):
    import rasterio

    return rasterio.Affine(cell, 0.0, x0, 0.0, -cell, y_top)


def test_variants_of_a_nested_scenario_share_one_parent_run(tmp_path):
    from nadare.scenario.load import load_scenario
    from nadare.variants import run_comparison

    parent_file = write_scenario(tmp_path / "p.toml", sheet(1.5))
    sc = child_of(parent_file)
    sc["numerics"]["end_time_s"] = 1.5
    sc["variants"] = [
        {"name": "soft", "set": ["material.cohesion_pa=30.0"]},
        {"name": "stiff", "set": ["material.cohesion_pa=70.0"]},
    ]
    out = run_comparison(load_scenario(write_scenario(tmp_path / "c.toml", sc)), tmp_path / "cmp")
    assert len(list(tmp_path.glob("parent-*"))) == 1  # beside the comparison, once
    for name in ("soft", "stiff"):
        info = run_json(out / name)
        assert info["status"] == "completed", info["reason"]
        assert info["terrain"]["inflows"]["feed"]["entered_volume_m3"] > 0
    assert (out / "report.md").exists()
    # like with like: the volume past the gate the parent has too, the parent's curve in it
    assert "figures/gate_line_volume.png" in (out / "report.md").read_text()


def test_nest_keys_are_checked(tmp_path):
    from nadare.scenario.load import ScenarioError, load_scenario

    parent_file = write_scenario(tmp_path / "p.toml", sheet(1.0))
    sc = child_of(parent_file, inflow="nowhere")
    with pytest.raises(ScenarioError, match=r"nest\.inflow.*names no \[\[inflows\]\]"):
        load_scenario(write_scenario(tmp_path / "a.toml", sc))
    sc = child_of(parent_file, window_m=[4.0, 0.0, 9.0, 1.0])  # a 3D window in 2D
    with pytest.raises(ScenarioError, match=r"nest\.window_m.*2D run's window is \[xmin, xmax\]"):
        load_scenario(write_scenario(tmp_path / "w.toml", sc))
    sc = child_of(parent_file, window_m=[20.0, 30.0])
    with pytest.raises(ScenarioError, match=r"nest\.window_m.*does not overlap the terrain"):
        run(write_scenario(tmp_path / "v.toml", sc), out=tmp_path / "v", quiet=True)
    assert not (tmp_path / "v").exists()
    sc = child_of(parent_file, gate="line")  # the parent's gate without a hydrograph
    with pytest.raises(ScenarioError, match=r"nest\.gate.*hydrograph_segments"):
        run(write_scenario(tmp_path / "b.toml", sc), out=tmp_path / "b", quiet=True)
    assert not (tmp_path / "b").exists()


def test_a_3d_inflow_across_a_periodic_channel_takes_in_its_flux(tmp_path):
    """3D: a 1 m wide periodic strip of a 30° plane fed across its width in two
    segments (h = 0.3 m, U = 1 m/s): Q t enters within 2 %, the balance holds at every
    step, and the snow stays on the strip (nothing lost)."""
    sc = film(1.0)
    sc["dimension"] = 3
    sc["domain"]["periodic"] = ["y"]
    sc["domain"]["surface"]["width_m"] = 1.0
    sc["inflows"] = [
        {"name": "feed", "line_m": [[1.0, 0.0], [1.0, 1.0]], "depth_m": 0.3, "velocity_m_s": 1.0}
    ]
    sc["gates"] = [{"name": "mid", "line_m": [[2.0, 0.0], [2.0, 1.0]], "hydrograph_segments": 2}]
    out = run(write_scenario(tmp_path / "s.toml", sc), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    ts = table(out)
    balance = ts["fluid"] + ts["lost"] - ts["inflow"]
    assert np.all(balance == 0) and info["particles"]["lost"] == 0
    entered = info["terrain"]["inflows"]["feed"]["entered_volume_m3"]
    assert entered == pytest.approx(0.3 * 1.0 * 1.0 * 1.0, rel=0.02)
    hyd = rows(out / "hydrographs" / "mid.csv")
    assert {r["segment"] for r in hyd} == {"0", "1"}
    # the path it is measured along, for GIS and for a child's map
    from nadare.io.gis import read_features

    (path,), _ = read_features(out / "path.geojson")
    assert path.geometry.length == pytest.approx(info["terrain"]["path"]["length_m"])


def test_buffer_particles_never_deposit(tmp_path):
    """With deposition on, a slow inflow (0.3 m/s, below the 0.5 m/s deposition speed)
    keeps its buffer flowing: nothing deposits in the buffer, and all that was added is
    flowing, in the buffer or passed the line."""
    sc = film(1.0, velocity_m_s=0.3)
    sc["erosion"] = {"erosion": True, "deposition": True}
    out = run(write_scenario(tmp_path / "s.toml", sc), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    ts = table(out)
    feed = info["terrain"]["inflows"]["feed"]
    assert feed["entered_volume_m3"] > 0 and feed["in_buffer"] == 25
    # deposits, if any, lie beyond the line, made of snow that had entered
    assert ts["deposited"][-1] * L0**2 <= feed["entered_volume_m3"] + 1e-12
    from nadare.io.checkpoint import read_checkpoint

    p, _ = read_checkpoint(out / "checkpoint.h5")
    deposited = p.position[p.kind == Kind.DEPOSITED]
    assert np.all(deposited[:, 0] > 1.0)


def test_a_slow_inflow_deposits_beyond_the_conveyors_reach(tmp_path):
    """A slow Bingham inflow (h = 0.3 m, 0.4 m/s, c = 100 Pa) on a 15° plane, deposition
    on: the snow slows and deposits below the line. Before, it deposited at the line and
    the conveyor, which cannot move back, crushed the next columns onto the deposit until
    a particle was thrown out of the domain (this case failed at t < 3 s). Now nothing
    deposits within the conveyor's reach (the largest depth + 5 l0 below the line), and
    no two particles come closer than half an l0."""
    from scipy.spatial import cKDTree

    from nadare.io.checkpoint import read_checkpoint

    sc = film(3.0, velocity_m_s=0.4, depth_m=0.3)
    sc["material"] = {"rheology": "bingham", "cohesion_pa": 100.0, "wall_viscosity_m2_s": 0.05}
    sc["domain"]["surface"]["slope_deg"] = 15.0
    sc["erosion"] = {"erosion": True, "deposition": True}
    sc["gates"] = [{"name": "mid", "x_m": 5.0, "hydrograph_segments": 1}]
    out = run(write_scenario(tmp_path / "s.toml", sc), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    p, _ = read_checkpoint(out / "checkpoint.h5")
    deposited = p.position[p.kind == Kind.DEPOSITED]
    assert deposited.shape[0] > 0  # the case does deposit
    assert deposited[:, 0].min() > 1.0 + 0.3 + 5 * L0
    snow = p.position[np.isin(p.kind, [Kind.FLUID, Kind.DEPOSITED])]
    gap = cKDTree(snow).query(snow, 2)[0][:, 1]
    assert gap.min() > 0.5 * L0


def test_the_buffer_is_laid_on_the_snow_cover(tmp_path):
    """A 0.2 m cover (2 layers) under the line and its buffer: the buffer's rows start on
    the cover's surface, the flow enters over it and takes in Q t, nothing leaks."""
    sc = film(1.0)
    sc["erodible"] = {"thickness_m": 0.2, "x_m": [0.3, 6.0]}
    out = run(write_scenario(tmp_path / "s.toml", sc), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    assert info["particles"]["bed_corrections"] == 0
    entered = info["terrain"]["inflows"]["feed"]["entered_volume_m3"]
    assert entered == pytest.approx(H * U_FILM * 1.0, abs=H * L0)  # within one column
    from nadare.io.checkpoint import read_checkpoint

    p, _ = read_checkpoint(out / "checkpoint.h5")
    buffer = ((p.id & INFLOW_ID_FLAG) > 0) & (p.kind == Kind.FLUID)
    th = math.radians(THETA)
    x = p.position[buffer]
    above = (x[:, 1] - InclinedPlane(THETA, 12.0).height(x[:, 0])) * math.cos(th)
    upstream = x[:, 0] < 1.0  # still in the buffer: rows from the cover's surface up
    assert upstream.any()
    # (the checkpoint is written after a step, which moved the buffer a little)
    assert above[upstream].min() == pytest.approx(0.2 + 0.5 * L0, abs=0.2 * L0)


def test_the_cover_under_the_buffer_is_bed(tmp_path):
    """The snow cover under the buffer (upstream of the line by less than the buffer's
    length + l0) is bed, not cover: never eroded, so that a child does not take in again
    what its parent's flow through the line already holds. The cover beyond it, up- and
    downstream, stays erodible, and run.json counts what was made bed."""
    from helpers import snapshot
    from nadare.geometry.terrain_walls import TERRAIN_ID_FLAG

    sc = film(0.05)
    sc["erodible"] = {"thickness_m": 0.2, "x_m": [0.0, 3.0]}
    sc["output"]["snapshot_interval_s"] = 0.05
    out = run(write_scenario(tmp_path / "s.toml", sc), out=tmp_path / "run", quiet=True)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    pts, f = snapshot(out, 0)
    x, kind = pts[:, 0], f["kind"]
    own = (f["id"] & TERRAIN_ID_FLAG) == 0  # not the terrain's own wall layers
    buffer_start = 1.0 - (5 * L0 + L0) * math.cos(math.radians(THETA))  # in plan
    under = own & (x > buffer_start + 0.5 * L0) & (x < 1.0 - 0.5 * L0)
    assert np.all(kind[under & (kind != Kind.FLUID)] == Kind.WALL)
    made_bed = int(np.count_nonzero(under & (kind == Kind.WALL)))
    assert made_bed >= 2 * 5  # two layers over the buffer's length
    assert np.any(kind[own & (x < buffer_start - L0)] == Kind.ERODIBLE)
    assert np.any(kind[own & (x > 1.0)] == Kind.ERODIBLE)
    counted = info["terrain"]["inflows"]["feed"]["cover_as_bed"]
    band = own & (kind == Kind.WALL) & (x < 1.0) & (x > buffer_start - L0)
    assert counted == int(np.count_nonzero(band))
