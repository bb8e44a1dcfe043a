"""Dam break: Martin & Moyce (1952) surge front, particle conservation, 3D impact."""

import numpy as np
import pytest

from helpers import run_json, snapshot, table
from nadare import runner
from nadare.analysis.validation import compare_surge_front, read_reference_csv


@pytest.fixture(scope="module")
def dambreak(tmp_path_factory):
    out = tmp_path_factory.mktemp("dambreak2d")
    runner.run("dambreak-2d", out, ["output.figures=false"], quiet=True, progress=False)
    return out


def test_surge_front_against_martin_moyce(dambreak, validation_dir):
    """Mean relative error of Z over T ∈ [0.8, 2.8] ≤ 8 % at l0 = a/20, after aligning the
    front at Z = 1.44, T = 1.19 (Martin & Moyce 1952, Table 2)."""
    assert run_json(dambreak)["status"] == "completed"
    ts = table(dambreak)
    ref = read_reference_csv(validation_dir / "martin_moyce_1952_n2_2_surge_front_table2.csv")
    cmp = compare_surge_front(ts["t"], ts["front"], ref)
    assert cmp.mean_relative_error <= 0.08, cmp
    assert len(cmp.T) >= 8


def test_particle_count_conserved(dambreak):
    ts = table(dambreak)
    assert np.all(ts["fluid"] == ts["fluid"][0])
    info = run_json(dambreak)
    _, f_first = snapshot(dambreak, 0)
    _, f_last = snapshot(dambreak, 10)
    assert np.array_equal(np.sort(f_first["id"]), np.sort(f_last["id"]))
    assert info["particles"]["fluid"] == int(ts["fluid"][0]) == 800


def test_run_json_reports_density_drift(dambreak):
    info = run_json(dambreak)["interior_density_ratio"]
    assert set(info) >= {"first", "last", "drift"}
    assert abs(info["drift"]) < 0.05


def test_dambreak_3d_runs_through_impact(tmp_path):
    out = runner.run(
        "dambreak-3d",
        tmp_path,
        ["numerics.spacing_m=0.025", "numerics.end_time_s=0.45", "output.figures=false"],
        quiet=True,
        progress=False,
    )
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    ts = table(out)
    # the front reaches the far wall (x = 0.6 m) and the run goes on past the impact
    hit = np.flatnonzero(ts["front"] >= 0.6 - 0.025)
    assert hit.size and ts["t"][hit[0]] < 0.4
    assert np.all(ts["fluid"] == ts["fluid"][0])
