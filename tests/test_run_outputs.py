"""Every built-in scenario runs a few steps; results directory contents; failed runs."""

import json
import subprocess
import sys
import tomllib

import pytest

from helpers import EXTERNAL_DATA, cheap_zoom_parent, run_json, table
from nadare import runner
from nadare.scenario.load import builtin_names


@pytest.mark.parametrize("name", [n for n in builtin_names() if n not in EXTERNAL_DATA])
def test_builtin_scenario_runs_two_steps(tmp_path, name):
    overrides = {
        "dambreak-3d": ["numerics.spacing_m=0.02"],
        "piles-42deg": ["output.timeseries_interval_s=0"],
        "gully-terrain": ["output.timeseries_interval_s=0"],
        "piles-42deg-zoom": [
            cheap_zoom_parent(end_time_s=0.1),
            "variants=none",
            "output.timeseries_interval_s=0",
        ],
    }.get(name, [])
    out = runner.run(name, tmp_path, overrides, max_steps=2, quiet=True, progress=False)
    info = run_json(out)
    assert info["status"] == "interrupted" and info["steps"] == 2
    assert table(out)["step"].tolist() == [0, 1, 2]


def test_results_directory_layout(tmp_path):
    out = runner.run(
        "dambreak-2d", tmp_path, ["numerics.end_time_s=0.021"], quiet=True, progress=False
    )
    info = run_json(out)
    assert info["status"] == "completed"
    resolved = tomllib.loads((out / "scenario.toml").read_text())
    assert resolved["numerics"]["re_laplacian"] == 4.0  # defaults are written out
    assert resolved["material"]["wall_viscosity_m2_s"] == 1.0e-6
    assert len(info["scenario_sha256"]) == 64
    for key in ("neighbors", "operators", "ppe_assembly", "ppe_solve"):
        assert info["us_per_particle_step"][key] > 0
    pvd = (out / "particles.pvd").read_text()
    assert pvd.count("<DataSet") == 3  # t = 0, 0.02 and the end
    assert (out / "figures" / "snapshot_00000.png").stat().st_size > 1000
    assert (out / "figures" / "timeseries.png").exists()
    columns = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for c in ("t", "dt", "fluid", "max_speed", "kinetic_energy", "front"):
        assert c in columns


@pytest.mark.parametrize(
    "setting,message",
    [
        ("numerics.fail_courant=0.05", "Courant number"),
        ("numerics.fail_speed_m_s=0.1", "max speed"),
    ],
)
def test_unstable_run_fails_and_keeps_its_output(tmp_path, setting, message):
    # limits far below what the dam break reaches stand in for a run that blows up
    cmd = [sys.executable, "-m", "nadare", "run", "dambreak-2d", "--out", str(tmp_path), "-q"]
    cmd += ["--set", setting, "--set", "output.figures=false"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 1
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "failed"
    assert message in info["reason"] and setting.split("=")[0] in info["reason"]
    assert info["failure"]["step"] > 0
    rows = table(tmp_path)
    assert rows["step"].max() == info["failure"]["step"] - 1
    assert (tmp_path / "snapshots" / "particles_00000.vtu").exists()


def test_cli_scenarios_and_validate(tmp_path):
    # from a folder without ../shared: avakot-dam is listed without its avalanche directory
    res = subprocess.run(
        [sys.executable, "-m", "nadare", "scenarios"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    for name in ("dambreak-2d", "dambreak-3d", "hydrostatic-2d", "avakot-dam"):
        assert name in res.stdout
    res = subprocess.run(
        [sys.executable, "-m", "nadare", "validate", "dambreak-3d"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0
    assert "6750 fluid" in res.stdout and "memory" in res.stdout and "run time" in res.stdout
