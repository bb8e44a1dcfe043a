"""A com1DFA run as the parent of a nested MPS run (issue 18, docs/avakot.md).

The section hydrograph is checked against the closed form of a uniform flow on a plane.
The coupling (copying the inputs, running com1DFA through its Python API in another
Python, finding its results, reusing a finished parent, failing clearly) is checked with
a stand-in ``avaframe`` package that the tests write: it has com1DFA's API and writes
com1DFA's files for a uniform flow (AvaFrame itself needs numpy < 2 and is not installed
with the test extra; docs/avakot.md has the run with the real com1DFA)."""

from __future__ import annotations

import csv
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import rasterio
from test_avadir import SLOPE_DEG, avalanche_directory

from nadare import nest, nest_avaframe, runner
from nadare.io.com1dfa import (
    Com1DFAError,
    FieldStep,
    field_steps,
    line_volume,
    section_hydrograph,
    simulation_names,
)
from nadare.io.results import read_run_json
from nadare.scenario.load import ScenarioError, load_scenario

H, U = 0.5, 4.0  # the stand-in's flow: slope-normal thickness (m), speed along the bed (m/s)
THETA = np.radians(SLOPE_DEG)
SIM = "relA_0123456789_C_S_entres_dfa"

FAKE_COM1DFA = '''
"""Stand-in for avaframe.com1DFA.com1DFA (tests/test_com1dfa_parent.py)."""
import os
from pathlib import Path

import numpy as np
import rasterio

H, U, THETA, SIM = {H!r}, {U!r}, {THETA!r}, {SIM!r}


def com1DFAMain(cfgMain, cfgInfo=""):
    ava = Path(cfgMain["MAIN"]["avalancheDir"])
    if os.environ.get("FAKE_COM1DFA_FAIL"):
        raise RuntimeError("the stand-in com1DFA was told to fail")
    with open(os.environ["FAKE_COM1DFA_RUNS"], "a") as f:
        f.write(cfgInfo["GENERAL"].get("frictModel", "default") + "\\n")
    with rasterio.open(next((ava / "Inputs").glob("*.asc"))) as dem:
        profile = dem.profile
        shape = (dem.height, dem.width)
    peaks = ava / "Outputs" / "com1DFA" / "peakFiles"
    (peaks / "timeSteps").mkdir(parents=True, exist_ok=True)
    fields = {{"FT": H, "Vx": U * np.cos(THETA), "Vy": 0.0, "Vz": -U * np.sin(THETA)}}
    start, interval = (float(v) for v in cfgInfo["GENERAL"]["tSteps"].split(":"))
    for t in np.arange(start, 3.0 + 1e-9, interval):
        for name, value in fields.items():
            _write(peaks / "timeSteps" / f"{{SIM}}_{{name}}_t{{t:.2f}}.asc", value, profile, shape)
    for name, value in {{"pft": H, "pfv": U, "ppr": 200 * U * U / 1000}}.items():
        _write(peaks / f"{{SIM}}_{{name}}.asc", value, profile, shape)
    return None, None, None, {{"simName": [SIM]}}


def _write(path, value, profile, shape):
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(np.full(shape, value, dtype=profile["dtype"]), 1)
'''

FAKE_CFG_UTILS = """
import configparser


def getGeneralConfig():
    cfg = configparser.ConfigParser()
    cfg.optionxform = str
    cfg["MAIN"] = {"avalancheDir": ""}
    return cfg


def getModuleConfig(module, avalancheDir="", toPrint=True, **kw):
    cfg = configparser.ConfigParser()
    cfg.optionxform = str
    cfg["GENERAL"] = {"tSteps": "", "resType": "ppr|pft|pfv"}
    return cfg
"""


def fake_avaframe(root: Path) -> Path:
    """A stand-in ``avaframe`` package under ``root`` (with com1DFA's API)."""
    pkg = root / "avaframe"
    for sub in ("", "com1DFA", "in3Utils"):
        (pkg / sub).mkdir(parents=True, exist_ok=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "com1DFA" / "com1DFA.py").write_text(
        textwrap.dedent(FAKE_COM1DFA.format(H=H, U=U, THETA=float(THETA), SIM=SIM))
    )
    (pkg / "in3Utils" / "cfgUtils.py").write_text(FAKE_CFG_UTILS)
    (pkg / "in3Utils" / "logUtils.py").write_text("def initiateLogger(d, n):\n    pass\n")
    (pkg / "in3Utils" / "initializeProject.py").write_text(
        "def cleanSingleAvaDir(d, deleteOutput=True):\n    pass\n"
    )
    return root


@pytest.fixture
def stand_in(tmp_path, monkeypatch):
    """The stand-in avaframe on PYTHONPATH, this Python as AvaFrame's; the runs' log."""
    fake = fake_avaframe(tmp_path / "fake")
    monkeypatch.setenv("PYTHONPATH", str(fake))
    monkeypatch.setenv(nest_avaframe.AVAFRAME_PYTHON, sys.executable)
    runs = tmp_path / "com1dfa_runs.txt"
    monkeypatch.setenv("FAKE_COM1DFA_RUNS", str(runs))
    return runs


def child_file(tmp_path: Path, avadir: Path, extra: str = "") -> Path:
    """A child of the com1DFA parent: fed at x = 30 m, window x = 26–50 m with the dam."""
    path = tmp_path / "child.toml"
    path.write_text(
        textwrap.dedent(
            f"""
            name = "child"
            [nest]
            parent_avaframe = "{avadir}"
            gate = "feed"
            inflow = "feed"
            parent_segments = 3
            window_m = [26.0, 0.0, 50.0, 20.0]
            [[inflows]]
            name = "feed"
            line_m = [[30.0, 1.0], [30.0, 19.0]]
            [[gates]]
            name = "below"
            line_m = [[33.0, 1.0], [33.0, 19.0]]
            [numerics]
            spacing_m = 0.5
            end_time_s = 1.0
            max_dt_s = 0.01
            [output]
            snapshot_interval_s = 1.0
            timeseries_interval_s = 0.1
            """
        )
        + extra
    )
    return path


def _uniform_steps(tmp_path: Path, dem: Path, times) -> list[FieldStep]:
    with rasterio.open(dem) as ds:
        profile, shape = ds.profile, (ds.height, ds.width)
    fields = {"FT": H, "Vx": U * np.cos(THETA), "Vy": 0.0, "Vz": -U * np.sin(THETA)}
    steps = []
    for t in times:
        files = {}
        for name, value in fields.items():
            files[name] = tmp_path / f"{SIM}_{name}_t{t:.2f}.asc"
            with rasterio.open(files[name], "w", **profile) as out:
                out.write(np.full(shape, value, dtype=profile["dtype"]), 1)
        steps.append(FieldStep(float(t), files))
    return steps


def test_section_hydrograph_of_a_uniform_flow_is_the_closed_form(tmp_path):
    """h slope-normal, u along the bed on a 35° plane, through an 18 m line across it:
    q = (h / cos θ)(u cos θ) = h u per metre, the mean depth h, the velocity u."""
    avadir = avalanche_directory(tmp_path / "ava")
    dem = avadir / "Inputs" / "slope.asc"
    steps = _uniform_steps(tmp_path, dem, [0.0, 1.0, 2.5])
    rows = section_hydrograph(steps, dem, np.array([[30.0, 1.0], [30.0, 19.0]]), 3)
    assert len(rows) == 9
    for r in rows:
        assert r["flux_m3_s"] == pytest.approx(H * U * 6.0, rel=1e-6)
        assert r["mean_depth_m"] == pytest.approx(H, rel=1e-6)
        assert r["velocity_m_s"] == pytest.approx(U, rel=1e-6)
    t, v = line_volume(rows)
    assert v[-1] == pytest.approx(H * U * 18.0 * 2.5, rel=1e-6)
    # drawn the other way, the flow crosses it upstream: the flux is negative
    back = section_hydrograph(steps, dem, np.array([[30.0, 19.0], [30.0, 1.0]]), 1)
    assert back[0]["flux_m3_s"] == pytest.approx(-H * U * 18.0, rel=1e-6)


def test_field_steps_need_every_field_at_two_times(tmp_path):
    avadir = avalanche_directory(tmp_path / "ava")
    (tmp_path / "peakFiles" / "timeSteps").mkdir(parents=True)
    _uniform_steps(tmp_path / "peakFiles" / "timeSteps", avadir / "Inputs" / "slope.asc", [0.0])
    with pytest.raises(Com1DFAError, match="fewer than two saved times"):
        field_steps(tmp_path / "peakFiles", SIM)


def test_a_child_takes_the_directory_s_terrain_and_dam(tmp_path):
    avadir = avalanche_directory(tmp_path / "ava")
    s = load_scenario(child_file(tmp_path, avadir))
    inputs = (avadir / "Inputs").resolve()
    assert s.domain.surface.path == str(inputs / "slope.asc")
    assert [(d.kind, d.file) for d in s.structures] == [("dam", str(inputs / "DAM" / "dam.shp"))]
    assert s.material.rheology == "bingham-dilatant"
    assert s.output.path_file == str(inputs / "LINES" / "path_aimec.shp")
    assert s.release == [] and s.imported is None  # fed by the inflow; results not in AVADIR
    assert s.numerics.spacing_m == 0.5  # the child's own keys win


def test_not_an_avalanche_directory_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="not an AvaFrame avalanche directory"):
        load_scenario(child_file(tmp_path, tmp_path / "nowhere"))


def test_the_parent_runs_once_and_feeds_the_child(tmp_path, stand_in):
    avadir = avalanche_directory(tmp_path / "ava")
    s = load_scenario(child_file(tmp_path, avadir))
    out = tmp_path / "results" / "child"
    child = nest.prepare(s, out, run_parent=None)
    where = Path(child.nest.parent_out)
    assert where.parent == out.parent and where.name.startswith("com1DFA-ava-")
    info = read_run_json(where)
    assert info["status"] == "completed" and info["simulation"] == SIM
    assert (where / "Inputs" / "slope.asc").is_file()  # com1DFA ran on a copy
    assert not (avadir / "Outputs").exists()  # the user's directory is left alone
    assert simulation_names(where / "Outputs" / "com1DFA" / "peakFiles") == [SIM]
    feed = child.inflows[0].hydrograph_file
    assert feed == str((where / "hydrographs" / "feed.csv").resolve())
    with open(feed) as f:
        rows = list(csv.DictReader(f))
    assert {int(r["segment"]) for r in rows} == {0, 1, 2}
    assert float(rows[-1]["flux_m3_s"]) == pytest.approx(H * U * 6.0, rel=1e-6)
    assert info["section_volume_m3"] == pytest.approx(H * U * 18.0 * 3.0, rel=1e-6)
    for name in ("rasters/ppr.asc", "path.geojson", "figures/hydrograph_feed.png"):
        assert (where / name).is_file(), name
    with rasterio.open(where / "rasters" / "ppr.asc") as ds:  # a .prj beside it
        assert ds.crs is not None and ds.crs.to_epsg() == 32633
    assert stand_in.read_text().splitlines() == ["default"]
    # again: reused, not rerun; a com1DFA setting changes the parent: run again beside it
    nest.prepare(s, out, run_parent=None)
    assert stand_in.read_text().splitlines() == ["default"]
    other = load_scenario(
        child_file(tmp_path, avadir), ["nest.parent_set=['GENERAL.frictModel=samosATSmall']"]
    )
    again = nest.prepare(other, out, run_parent=None)
    assert again.nest.parent_out != child.nest.parent_out
    assert stand_in.read_text().splitlines() == ["default", "samosATSmall"]


def test_a_failing_com1dfa_says_where_to_look_and_is_run_again(tmp_path, stand_in, monkeypatch):
    avadir = avalanche_directory(tmp_path / "ava")
    s = load_scenario(child_file(tmp_path, avadir))
    monkeypatch.setenv("FAKE_COM1DFA_FAIL", "1")
    with pytest.raises(ScenarioError, match=r"com1DFA failed .*com1DFA_output\.txt.*told to fail"):
        nest.prepare(s, tmp_path / "out" / "child", run_parent=None)
    where = nest_avaframe.parent_directory(s, tmp_path / "out" / "child")
    assert read_run_json(where)["status"] == "failed"
    monkeypatch.delenv("FAKE_COM1DFA_FAIL")
    nest.prepare(s, tmp_path / "out" / "child", run_parent=None)
    assert read_run_json(where)["status"] == "completed"


def test_without_avaframe_the_error_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.delenv(nest_avaframe.AVAFRAME_PYTHON, raising=False)
    monkeypatch.setattr(nest_avaframe.importlib.util, "find_spec", lambda name: None)
    avadir = avalanche_directory(tmp_path / "ava")
    s = load_scenario(child_file(tmp_path, avadir))
    with pytest.raises(ScenarioError, match=r"pip install 'nadare\[avaframe\]'"):
        nest.prepare(s, tmp_path / "out" / "child", run_parent=None)


def test_a_bad_com1dfa_setting_is_named(tmp_path):
    avadir = avalanche_directory(tmp_path / "ava")
    s = load_scenario(child_file(tmp_path, avadir), ["nest.parent_set=['frictModel']"])
    with pytest.raises(ScenarioError, match="SECTION.key=value"):
        nest_avaframe.com1dfa_config(s)


def test_the_child_runs_beside_its_parent(tmp_path, stand_in):
    """The child's gates measured in both models, both peak pressures on one map."""
    avadir = avalanche_directory(tmp_path / "ava")
    out = runner.run(str(child_file(tmp_path, avadir)), tmp_path / "results" / "child", quiet=True)
    info = read_run_json(out)
    assert info["status"] == "completed", info.get("reason")
    com = info["terrain"]["com1dfa"]
    assert set(com["gates"]) == {"below"}
    # the stand-in's uniform flow passes h u W per second at every line from t = 0
    assert com["gates"]["below"]["com1dfa_m3"] == pytest.approx(H * U * 18.0 * 1.0, rel=1e-6)
    assert info["terrain"]["inflows"]["feed"]["entered_volume_m3"] > 0.5 * H * U * 18.0
    for name in ("figures/com1dfa_gates.png", "figures/map_ppr_nest.png"):
        assert (out / name).is_file(), name
    assert json.loads((out / "manifest.json").read_text())["files"].count(
        "figures/map_ppr_nest.png"
    )


def test_the_real_com1dfa_feeds_a_child_on_a_small_directory(
    tmp_path, monkeypatch, avaframe_python
):
    """AvaFrame's com1DFA itself (in its own environment, conftest.py avaframe_python) on
    the small directory: it runs through its Python API, its flow reaches the feed line,
    and the hydrograph's volume is the one its fields pass (no stand-in here)."""
    monkeypatch.setenv(nest_avaframe.AVAFRAME_PYTHON, avaframe_python)
    avadir = avalanche_directory(tmp_path / "ava", extras=False)
    s = load_scenario(child_file(tmp_path, avadir))
    child = nest.prepare(s, tmp_path / "results" / "child", run_parent=None)
    where = Path(child.nest.parent_out)
    info = read_run_json(where)
    assert info["status"] == "completed", info
    assert info["avaframe_version"].startswith("2.")
    assert info["config"]["GENERAL"]["simTypeList"] == "ent"  # ENT is there, RES is empty
    with open(child.inflows[0].hydrograph_file) as f:
        rows = list(csv.DictReader(f))
    times = sorted({float(r["t_s"]) for r in rows})
    assert times[0] == 0.0 and np.allclose(np.diff(times)[:-1], 1.0)  # tSteps = 0:1
    # the release (6.4 m³, 4 m × 4 m, 0.4 m) plus what it entrains passes the line
    volume = info["section_volume_m3"]
    assert 3.0 < volume < 6.4 + 0.3 * 8 * 16, volume
    assert max(float(r["flux_m3_s"]) for r in rows) > 0
    # com1DFA writes its peak rasters without a .prj; the parent's copies have one
    with rasterio.open(where / "rasters" / "ppr.asc") as ds:
        assert ds.crs is not None and ds.crs.to_epsg() == 32633
