"""Erosion and deposition (SPEC §3, eq 9): the criteria, the invariant, and stopping on a
35° slope that turns into a flat runout (the paper's Fig. 6 behaviour)."""

from __future__ import annotations

import numpy as np
import pytest
from terrain_inputs import write_scenario

from helpers import run_json, table
from nadare.operators.neighbors import build_neighbor_list
from nadare.physics.erosion import ErosionDeposition
from nadare.runner import run
from nadare.state import Kind, Particles

L0 = 0.1
C, PHI = 100.0, 24.0  # τ0 = c + p tanφ; erosion when p > c / (1 − tanφ) ≈ 180 Pa


def pair(fluid_pressure, fluid_speed, gap=L0, bed=Kind.ERODIBLE, mobile=1):
    """A fluid particle ``gap`` above a bed particle (2D)."""
    pos = np.array([[0.0, gap], [0.0, 0.0]])
    p = Particles.from_arrays(pos, np.array([Kind.FLUID, bed], np.int8))
    p.pressure[0] = fluid_pressure
    p.velocity[0] = [fluid_speed, 0.0]
    p.wall_depth = np.array([0.0, 0.5 * L0])
    p.mobile = np.array([mobile, 0], np.uint8)
    return p


def apply(p, **kw):
    model = ErosionDeposition(C, PHI, contact=1.5 * L0, spacing=L0, **kw)
    nb = build_neighbor_list(p.position, 2.5 * L0, None)
    return model.apply(p, nb)


def test_erosion_when_pressure_exceeds_strength():
    threshold = C / (1 - np.tan(np.radians(PHI)))
    p = pair(1.05 * threshold, 3.0)
    assert apply(p) == (1, 0)
    assert p.kind.tolist() == [Kind.FLUID, Kind.FLUID]
    assert np.all(p.velocity[1] == 0.0)  # the entrained particle starts at rest
    p = pair(0.95 * threshold, 3.0)  # below the strength, fast: nothing happens
    assert apply(p) == (0, 0) and p.kind[1] == Kind.ERODIBLE
    # a particle that has not moved since it was entrained does not erode (no chain
    # reaction through the cover ahead of the flow)
    assert apply(pair(5 * threshold, 0.1, mobile=0)) == (0, 0)


def test_deposition_only_when_slow_and_in_contact():
    p = pair(50.0, 0.4)
    assert apply(p) == (0, 1) and p.kind[0] == Kind.DEPOSITED
    assert np.all(p.velocity[0] == 0.0)
    assert apply(pair(50.0, 0.6)) == (0, 0)  # faster than 0.5 m/s
    assert apply(pair(50.0, 0.6), speed_threshold=1.0) == (0, 1)  # the threshold is a parameter
    assert apply(pair(0.0, 0.0, gap=3 * L0)) == (0, 0)  # airborne: p = 0, no bed contact
    assert apply(pair(50.0, 0.4, bed=Kind.WALL)) == (0, 1)  # deposits on bare ground too
    assert apply(pair(50.0, 0.4, mobile=0)) == (0, 0)  # never moved since it was entrained
    assert apply(pair(50.0, 0.4), deposition=False) == (0, 0)
    assert apply(pair(500.0, 3.0), erosion=False) == (0, 0)


def test_fixed_strength_and_shared_erodible():
    assert apply(pair(150.0, 3.0), strength=120.0) == (1, 0)
    assert apply(pair(150.0, 3.0), strength=160.0) == (0, 0)
    # two flowing particles over one erodible particle: it is eroded once
    pos = np.array([[-0.5 * L0, L0], [0.5 * L0, L0], [0.0, 0.0]])
    p = Particles.from_arrays(pos, np.array([Kind.FLUID, Kind.FLUID, Kind.ERODIBLE], np.int8))
    p.pressure[:2] = 1000.0
    p.velocity[:2] = [2.0, 0.0]
    p.wall_depth = np.array([0.0, 0.0, 0.5 * L0])
    assert apply(p) == (1, 0)
    assert np.count_nonzero(p.kind == Kind.FLUID) == 3


def slope_scenario(dim, model, deposition, end, spacing):
    sc = {
        "name": f"stop{dim}d",
        "dimension": dim,
        "material": {"rheology": model, "wall_viscosity_m2_s": 0.0625},
        "domain": {
            "kind": "terrain",
            "surface": {
                "kind": "plane-runout",
                "slope_deg": 35.0,
                "slope_length_m": 20.0,
                "runout_length_m": 60.0,
                "transition_radius_m": 5.0,
            },
        },
        "release": [{"kind": "layer", "x_m": [1.0, 5.0], "thickness_m": 1.0}],
        "erodible": {"thickness_m": 0.25, "x_m": [4.0, 16.0]},
        "erosion": {"erosion": True, "deposition": deposition},
        "stop": {"kinetic_energy_fraction": 0.01, "not_before_s": 1.0},
        "numerics": {"spacing_m": spacing, "end_time_s": end, "max_dt_s": 0.01},
        "output": {"snapshot_interval_s": 100.0, "timeseries_interval_s": 0.0, "figures": False},
    }
    if dim == 3:
        sc["domain"]["periodic"] = ["y"]
        sc["domain"]["surface"]["width_m"] = 2.0
        sc["release"][0]["y_m"] = [0.0, 2.0]
    return sc


@pytest.mark.parametrize("dim, spacing", [(2, 0.125), (3, 0.25)])
def test_full_model_stops_on_the_runout_bingham_does_not(tmp_path, dim, spacing):
    """bingham-dilatant + erosion + deposition stops (kinetic energy below 1 % of its
    peak) before t_end with its deposit on the runout; bingham without deposition is still
    moving at that time and has gone further — the paper's Fig. 6 ordering. In the same
    3D run the invariant flowing + deposited + erodible (+ lost) holds at every step."""
    full = run(
        write_scenario(
            tmp_path / "full.toml", slope_scenario(dim, "bingham-dilatant", True, 15.0, spacing)
        ),
        out=tmp_path / "full",
        quiet=True,
        progress=False,
    )
    a = run_json(full)
    assert a["status"] == "stopped", a["reason"]
    t_stop = a["stop"]["time_s"]
    assert t_stop < 15.0
    assert a["erosion"]["eroded_total"] > 0 and a["erosion"]["deposited_total"] > 0
    ta = table(full)
    snow = ta["fluid"] + ta["deposited"] + ta["erodible"] + ta["lost"]
    assert np.all(snow == snow[0])  # one row per step
    assert np.all(np.diff(ta["eroded_total"]) >= 0)
    # the deposit and the stopped flow lie on the runout (x > foot of the slope)
    from nadare.io.checkpoint import read_checkpoint

    p, _ = read_checkpoint(full / "checkpoint.h5")
    snow_now = np.isin(p.kind, [Kind.FLUID, Kind.DEPOSITED])
    assert np.median(p.position[snow_now, 0]) > 20.0
    assert np.any(p.kind == Kind.DEPOSITED)

    only = slope_scenario(dim, "bingham", False, t_stop, spacing)
    only["stop"] = {}  # run to the time the full model stopped
    bing = run(
        write_scenario(tmp_path / "b.toml", only),
        out=tmp_path / "bingham",
        quiet=True,
        progress=False,
    )
    b = run_json(bing)
    assert b["status"] == "completed", b["reason"]
    tb = table(bing)
    # Further by more than one spacing. How much further moves with the numerics: in 3D
    # the margin was 2.21 l0 with the pressure CG to 1e-8 relative only, 2.40 l0 and
    # 1.70 l0 with its compression stop at 1e-8 and 1e-7 (2026-12-21). The ordering
    # holds in all three; a margin of 2 l0 sat inside that ±0.4 l0 spread.
    assert tb["front"][-1] > ta["front"][-1] + spacing
    assert b["particles"]["deposited"] == 0
