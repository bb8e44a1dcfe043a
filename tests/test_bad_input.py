"""Bad input: one clear message naming the key, non-zero exit, nothing written."""

import subprocess
import sys
from pathlib import Path

import pytest

from nadare.scenario.load import builtin_text

BASE = builtin_text("dambreak-2d")


def nadare(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "nadare", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", ["run", "validate"])
def test_mistyped_key(tmp_path, command):
    path = write(tmp_path, BASE.replace("spacing_m =", "spaceing_m ="))
    res = (
        nadare(command, str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
        if command == "run"
        else nadare(command, str(path), cwd=tmp_path)
    )
    assert res.returncode == 2
    assert "unknown key 'numerics.spaceing_m'" in res.stderr
    assert "did you mean 'spacing_m'" in res.stderr
    assert not (tmp_path / "out").exists()


def test_wrong_type(tmp_path):
    path = write(tmp_path, BASE.replace("end_time_s = 0.2", 'end_time_s = "long"'))
    res = nadare("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 2
    assert "'numerics.end_time_s'" in res.stderr and "valid number" in res.stderr
    assert not (tmp_path / "out").exists()


def test_negative_spacing(tmp_path):
    res = nadare(
        "run",
        "dambreak-2d",
        "--set",
        "numerics.spacing_m=-0.01",
        "--out",
        str(tmp_path / "out"),
        cwd=tmp_path,
    )
    assert res.returncode == 2
    assert "'numerics.spacing_m'" in res.stderr and "greater than 0" in res.stderr
    assert not (tmp_path / "out").exists()


def test_empty_fluid_region(tmp_path):
    # a release thinner than half a spacing holds no lattice point
    res = nadare(
        "run",
        "dambreak-2d",
        "--set",
        "release.0.max_m=[0.001, 0.1143]",
        "--out",
        str(tmp_path / "out"),
        cwd=tmp_path,
    )
    assert res.returncode == 2
    assert "release[0]" in res.stderr and "holds no particle" in res.stderr
    assert not (tmp_path / "out").exists()


def test_release_outside_tank(tmp_path):
    res = nadare(
        "run",
        "dambreak-2d",
        "--set",
        "release.0.max_m=[0.6, 0.1143]",
        "--out",
        str(tmp_path / "out"),
        cwd=tmp_path,
    )
    assert res.returncode == 2
    assert "release[0]" in res.stderr and "not inside the tank" in res.stderr


def test_unknown_scenario_name(tmp_path):
    res = nadare("run", "dambrake-2d", cwd=tmp_path)
    assert res.returncode == 2
    assert "built-in scenario named 'dambrake-2d' (did you mean 'dambreak-2d'?)" in res.stderr
    assert "avalanche directory" in res.stderr
