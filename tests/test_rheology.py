"""Snow rheology (SPEC eqs 6–8) and the implicit viscous solve.

Unit tests of η'(γ̇, p) against the equations written out here, and plane Poiseuille
flow (gravity-driven between two walls, periodic along the flow) against the parabola
u(z) = g z (H − z) / (2ν).
"""

import math

import numpy as np
import pytest

from helpers import run_json, snapshot, table
from nadare import runner
from nadare.physics.rheology import Bingham, BinghamDilatant

PAPER = dict(
    density=300.0,
    plastic_viscosity=0.01,
    cohesion=100.0,
    friction_angle=24.0,
    regularisation=100.0,
    wall_viscosity=625.0,
)


def eta(model, gamma, p):
    g = np.atleast_1d(np.asarray(gamma, dtype=float))
    pr = np.full_like(g, p)
    out = np.empty_like(g)
    model.kinematic_viscosity(g, pr, np.ones(g.size, np.uint8), out)
    return out * model.density


def test_bingham_matches_eq6():
    model = Bingham(**PAPER)
    for gamma in (0.01, 0.3, 2.0, 40.0):
        for p in (0.0, 500.0):
            tau_y = 100.0 + p * math.tan(math.radians(24.0))
            expected = 0.01 + tau_y / gamma * (1 - math.exp(-100.0 * gamma))
            assert eta(model, gamma, p)[0] == pytest.approx(expected, rel=1e-12)


def test_unyielded_limit_and_pressure_clipping():
    model = Bingham(**PAPER)
    assert eta(model, 0.0, 0.0)[0] == pytest.approx(0.01 + 100.0 * 100.0, rel=1e-12)
    assert eta(model, 1e-15, 0.0)[0] == pytest.approx(0.01 + 100.0 * 100.0, rel=1e-9)
    # negative pressure does not lower the yield stress below c
    assert eta(model, 1.0, -1e4)[0] == pytest.approx(eta(model, 1.0, 0.0)[0], rel=1e-15)


def test_dilatant_branch_matches_eqs7_8_and_stress_is_continuous():
    model = BinghamDilatant(**PAPER, dilatant_shear_rate=5.0)
    p = 800.0
    tau_y = 100.0 + p * math.tan(math.radians(24.0))
    k = (0.01 * 5.0 + tau_y) / 25.0  # eq 8
    for gamma in (6.0, 20.0, 100.0):
        assert eta(model, gamma, p)[0] == pytest.approx(k * gamma, rel=1e-12)  # eq 7
    below = eta(model, 5.0, p)[0] * 5.0
    above = eta(model, 5.0 * (1 + 1e-12), p)[0] * 5.0 * (1 + 1e-12)
    assert above == pytest.approx(below, rel=1e-9)
    # below γ̇0 the two models are the same function
    g = np.linspace(0.0, 5.0, 11)
    np.testing.assert_array_equal(eta(model, g, p), eta(Bingham(**PAPER), g, p))


def test_viscosity_cap_is_counted():
    model = Bingham(**PAPER, max_viscosity=50.0)
    g = np.array([0.0, 0.01, 1e3])
    out = np.empty(3)
    capped = model.kinematic_viscosity(g, np.zeros(3), np.ones(3, np.uint8), out)
    assert capped == 2
    assert out[0] * 300.0 == pytest.approx(50.0)


def poiseuille(tmp_path, dim, spacing, viscous, end_time, extra=()):
    H, nu = 0.05, 1.0
    width = [(12 if dim == 2 else 8) * spacing] * (dim - 1)
    size = [*width, H]
    text = f"""
name = "poiseuille-{dim}d"
dimension = {dim}
[material]
rheology = "newtonian"
density_kg_m3 = 1000.0
viscosity_m2_s = {nu}
[domain]
kind = "channel"
size_m = {size}
periodic = {["x", "y"][: dim - 1]}
lid = true
incline_deg = 90.0
[[release]]
kind = "box"
min_m = {[0.0] * dim}
max_m = {size}
[numerics]
spacing_m = {spacing}
end_time_s = {end_time}
max_dt_s = 1.0
viscous = "{viscous}"
[output]
snapshot_interval_s = {end_time}
figures = false
"""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "poiseuille.toml"
    path.write_text(text)
    out = runner.run(path, tmp_path / viscous, list(extra), quiet=True, progress=False)
    assert run_json(out)["status"] == "completed", run_json(out)["reason"]
    pts, f = snapshot(out, 1)
    fluid = f["kind"] == 0
    z = pts[fluid, dim - 1]
    u = f["velocity"][fluid, 0]
    exact = 9.81 * z * (H - z) / (2 * nu)
    return u, exact, run_json(out)


@pytest.mark.parametrize("operator", ["laplacian", "stress"])
@pytest.mark.parametrize("dim", [2, 3])
def test_poiseuille_implicit_at_courant_step(tmp_path, dim, operator):
    # l0 = H/20, ν = 1 m²/s: Δt = C √(l0/g) = 3.2 ms (Courant would allow 0.16 s), 5,000
    # times the explicit limit 0.1 l0²/ν; 0.1 s is 400 viscous time scales H²/(π²ν).
    # "stress": the stress-divergence operator, ∇·(2νD), with the same walls.
    extra = [f"numerics.viscous_operator={operator}"]
    u, exact, info = poiseuille(tmp_path, dim, 0.0025, "implicit", 0.1, extra)
    assert info["steps"] < 40
    error = np.linalg.norm(u - exact) / np.linalg.norm(exact)
    assert error < 0.03, f"L2 relative error {error:.4f}"


def test_poiseuille_explicit_agrees_2d(tmp_path):
    u_imp, exact, _ = poiseuille(tmp_path / "a", 2, 0.0025, "implicit", 0.1)
    # explicit: Δt = 0.1 l0²/ν = 6.25e-7 s; 2.5 ms is 10 viscous time scales H²/(π²ν)
    u_exp, _, info = poiseuille(tmp_path / "b", 2, 0.0025, "explicit", 0.0025)
    assert info["steps"] > 3000
    error = np.linalg.norm(u_exp - exact) / np.linalg.norm(exact)
    assert error < 0.03, f"L2 relative error {error:.4f}"
    assert np.linalg.norm(np.sort(u_exp) - np.sort(u_imp)) / np.linalg.norm(u_imp) < 0.01


def test_poiseuille_explicit_agrees_stress_operator_2d(tmp_path):
    extra = ["numerics.viscous_operator=stress"]
    u_imp, exact, _ = poiseuille(tmp_path / "a", 2, 0.0025, "implicit", 0.1, extra)
    # explicit stability of the stress form, (2/κ)Σ ν w e eᵀ, is like the Laplacian's
    u_exp, _, info = poiseuille(tmp_path / "b", 2, 0.0025, "explicit", 0.0025, extra)
    error = np.linalg.norm(u_exp - exact) / np.linalg.norm(exact)
    assert error < 0.03, f"L2 relative error {error:.4f}"
    assert np.linalg.norm(np.sort(u_exp) - np.sort(u_imp)) / np.linalg.norm(u_imp) < 0.01


def test_poiseuille_explicit_agrees_3d(tmp_path):
    # 3D at l0 = H/10 to keep the explicit run (Δt = 2.5e-6 s, 1,000 steps) affordable:
    # explicit and implicit must give the same profile at the same resolution.
    u_imp, exact, _ = poiseuille(tmp_path / "a", 3, 0.005, "implicit", 0.1)
    u_exp, _, info = poiseuille(tmp_path / "b", 3, 0.005, "explicit", 0.0025)
    assert info["steps"] >= 1000
    assert np.linalg.norm(np.sort(u_exp) - np.sort(u_imp)) / np.linalg.norm(u_imp) < 0.01


SHEARED_LAYER = """
name = "sheared-layer"
dimension = 2
[material]
rheology = "{rheology}"
cohesion_pa = 100.0
friction_angle_deg = 0.0
# walls that hold the layer (the printed ν_wall; the snow default 0.0625 lets it slip
# and reach γ̇0 by t = 0.03 s)
wall_viscosity_m2_s = 625.0
[domain]
kind = "channel"
size_m = [0.24, 0.4]
periodic = ["x"]
lid = true
incline_deg = 90.0
[[release]]
kind = "box"
min_m = [0.0, 0.0]
max_m = [0.24, 0.4]
[numerics]
spacing_m = 0.02
end_time_s = 0.3
[output]
snapshot_interval_s = 0.02
figures = false
"""


def test_dilatant_branch_changes_the_flow_only_above_threshold(tmp_path):
    """A snow layer (paper's parameters, φ = 0) between two walls, driven by gravity along
    the channel: from rest the shear rate stays below γ̇0 = 5 1/s until t ≈ 0.05 s, and
    'bingham' and 'bingham-dilatant' must agree exactly until then and differ after."""
    runs = {}
    for rheology in ("bingham", "bingham-dilatant"):
        path = tmp_path / f"{rheology}.toml"
        path.write_text(SHEARED_LAYER.format(rheology=rheology))
        runs[rheology] = runner.run(path, tmp_path / rheology, quiet=True, progress=False)
    a, b = (table(runs[r]) for r in ("bingham", "bingham-dilatant"))
    below = np.flatnonzero(np.maximum.accumulate(np.nan_to_num(a["max_shear_rate"])) < 5.0)
    assert a["t"][below[-1]] >= 0.04
    np.testing.assert_array_equal(a["max_speed"][below], b["max_speed"][below])
    _, fa = snapshot(runs["bingham"], 2)  # t = 0.04 s, all shear rates below γ̇0
    _, fb = snapshot(runs["bingham-dilatant"], 2)
    np.testing.assert_allclose(fa["velocity"], fb["velocity"], rtol=0, atol=1e-12)
    assert a["max_shear_rate"][-1] > 20.0
    # above γ̇0 the dilatant stress k γ̇² grows faster: the layer is slower
    assert b["max_speed"][-1] < 0.6 * a["max_speed"][-1]
