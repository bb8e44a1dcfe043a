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


def test_dambreak_3d_runs_to_its_end(tmp_path):
    """The built-in 3D dam break as a user runs it (l0 = 0.01 m, to its own end_time_s =
    0.6 s): it stopped with status failed at t ≈ 0.57 s when the run-up jet on the far
    wall went over the 0.4 m side walls. Fluid that goes over an open tank's walls is now
    removed and counted (TankOutflow), as fluid that leaves the terrain is."""
    out = runner.run("dambreak-3d", tmp_path, ["output.figures=false"], quiet=True, progress=False)
    info = run_json(out)
    assert info["status"] == "completed", info["reason"]
    assert info["time_s"] == pytest.approx(0.6)
    ts = table(out)
    # the front reaches the far wall (x = 0.6 m) and the run goes on past the impact
    hit = np.flatnonzero(ts["front"] >= 0.6 - 0.01)
    assert hit.size and ts["t"][hit[0]] < 0.4
    # every particle is either in the tank or counted as gone over the walls; a splash,
    # not a leak: at most 0.1 % of the water
    assert np.all(ts["fluid"] + ts["lost"] == ts["fluid"][0])
    assert info["particles"]["lost"] <= 0.001 * ts["fluid"][0]


def test_fluid_over_the_tank_walls_is_removed_and_counted():
    from nadare.geometry.outflow import TankOutflow
    from nadare.state import Kind, Particles

    size, thick = np.array([0.6, 0.15, 0.4]), 0.04
    position = np.array(
        [
            [0.3, 0.07, 0.1],  # in the tank
            [0.3, -0.03, 0.45],  # above the side wall, inside its outer face: stays
            [0.3, -0.05, 0.41],  # beyond the side wall's outer face: gone over it
            [0.65, 0.07, 0.2],  # beyond the far wall's outer face
            [0.3, -0.05, 0.0],  # a wall particle out there is not fluid: stays
        ]
    )
    kind = np.array([Kind.FLUID] * 4 + [Kind.WALL], dtype=np.int8)
    p = Particles.from_arrays(position, kind)
    outflow = TankOutflow(size, thick)
    assert outflow.update(p) is True
    assert outflow.lost == 2 and p.n == 3
    assert sorted(p.id.tolist()) == [0, 1, 4]
    assert outflow.update(p) is False and outflow.lost == 2
