"""Hydrostatic column at rest (SPEC §7, first rung): p = ρ g (H − z), particles stay put."""

import numpy as np
import pytest

from helpers import run_json, snapshot
from nadare import runner


@pytest.fixture(scope="module")
def hydrostatic(tmp_path_factory):
    out = tmp_path_factory.mktemp("hydrostatic")
    runner.run("hydrostatic-2d", out, ["output.figures=false"], quiet=True, progress=False)
    return out


def test_pressure_is_hydrostatic_after_settling(hydrostatic):
    # 0.1 m × 0.2 m column, l0 = 5 mm, ν = 0.01 m²/s, compared at t = 1 s.
    assert run_json(hydrostatic)["status"] == "completed"
    pts, f = snapshot(hydrostatic, 10)
    fluid = f["kind"] == 0
    x, z, p = pts[fluid, 0], pts[fluid, 1], f["pressure"][fluid]
    H, l0, rho, g = 0.2, 0.005, 1000.0, 9.81
    # Away from walls and free surface: more than 3 l0 from the walls, 6 l0 below the top.
    # The Dirichlet p = 0 sits on the surface particles' centres and the top layers carry
    # offsets of 5–26 Pa (docs/validation.md), more than 5 % of ρ g (H − z) within 5 l0.
    inner = (x > 3 * l0) & (x < 0.1 - 3 * l0) & (z > 3 * l0) & (z < H - 6 * l0)
    assert inner.sum() > 300
    expected = rho * g * (H - z[inner])
    relative = np.abs(p[inner] - expected) / expected
    assert relative.max() < 0.05, f"max relative pressure error {relative.max():.3f}"


def test_particles_stay_put(hydrostatic):
    p0, f0 = snapshot(hydrostatic, 0)
    p1, f1 = snapshot(hydrostatic, 10)
    o0, o1 = np.argsort(f0["id"]), np.argsort(f1["id"])
    fluid = f0["kind"][o0] == 0
    drift = np.linalg.norm(p1[o1] - p0[o0], axis=1)[fluid]
    assert drift.max() < 0.5 * 0.005, f"max drift {drift.max() / 0.005:.2f} l0"


def test_density_drift_reported(hydrostatic):
    info = run_json(hydrostatic)["interior_density_ratio"]
    assert abs(info["drift"]) < 0.01
    assert 0.98 < info["last"] < 1.02
