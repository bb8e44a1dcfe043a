"""Bingham slump test against Pashias et al. (1996).

N. Pashias, D. V. Boger, J. Summers, D. J. Glenister (1996), A fifty cent rheometer for
yield stress measurement, J. Rheol. 40, 1179–1189: a cylinder of yield-stress material,
height H0, slumps to H; with τ' = τ_y/(ρ g H0) and s' = (H0 − H)/H0,
s' = 1 − 2τ'(1 − ln 2τ'). Otsuka, Shimizu, Kimura, Otsuki, Saito (2009), Annual J. Hydraulic
Eng. JSCE 53, 1063–1068, validated their MPS Bingham model of snow with this test.

Setup (docs/validation.md, "Bingham slump test"): height = diameter = 0.1 m, Bingham
material with φ = 0, c = τ_y, ρ = 1000 kg/m³, η = 1 Pa·s, m = 100 s (the default), on a
no-slip plate at which the material yields (its wall pairs at each particle's own apparent
viscosity); l0 = H0/10 (800 fluid particles), one thread, t = 1 s (≈ 10 √(H0/g)).
Numerics for a viscoplastic column (NUMERICS below; docs/numerics.md): the stress-divergence
viscous operator ⟨∇·(2η'D)⟩, incremental projection with up to three pressure–viscosity
sweeps per step, the viscous free-surface pressure (the operator's own normal stress, its
bulk part bounded by the yield stress), the
shear rate of the predicted velocity, Δt ≤ 0.25 ms. H: the highest centre of the fluid
particles within 1.5 l0 of the axis, plus l0/2 (H = H0 at t = 0). About 2 min per case on
one thread.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import run_json, snapshot
from nadare import runner

H0, RHO, G = 0.1, 1000.0, 9.81
ETA, M = 1.0, 100.0
N = 10
L0 = H0 / N
SIZE = 0.3  # tank side (m); the pile stays ≥ 5 l0 from the side walls
END_TIME_S = 1.0
TOLERANCE = 0.06
#: docs/numerics.md, "Viscoplastic material at rest" and "Viscous operator and wall pairs"
#: (and the "yielding" plate of docs/validation/slump.py)
NUMERICS = """projection = "incremental"
coupling_iterations = 3
surface_pressure = "viscous"
shear_rate_velocity = "predicted"
viscous_operator = "stress"
wall_viscosity = "fluid"
max_dt_s = 0.00025
"""


def pashias(tau: float) -> float:
    return 1.0 - 2.0 * tau * (1.0 - math.log(2.0 * tau))


def scenario(tau: float) -> str:
    tau_y = tau * RHO * G * H0
    return f"""name = "slump-tau{tau:g}"
dimension = 3

[material]
rheology = "bingham"
density_kg_m3 = {RHO!r}
plastic_viscosity_pa_s = {ETA!r}
cohesion_pa = {tau_y!r}
friction_angle_deg = 0.0
regularisation_s = {M!r}
wall_viscosity_m2_s = {(ETA + M * tau_y) / RHO!r}  # not used by the wall pairs with "fluid"

[domain]
kind = "tank"
size_m = [{SIZE!r}, {SIZE!r}, {3 * L0!r}]

[[release]]
kind = "cylinder"
center_m = [{SIZE / 2!r}, {SIZE / 2!r}]
radius_m = {H0 / 2!r}
height_m = {H0!r}

[numerics]
spacing_m = {L0!r}
end_time_s = {END_TIME_S!r}
{NUMERICS}
[output]
snapshot_interval_s = {END_TIME_S!r}
checkpoint_interval_s = {END_TIME_S!r}
figures = false
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "tau",
    [
        0.1,  # 0.453 against 0.478 (docs/validation.md, fifth study)
        0.2,  # 0.243 against 0.233
        0.3,  # 0.048 against 0.094
    ],
)
def test_slump_against_pashias(tmp_path, tau):
    """|s' − s'_Pashias| ≤ 0.06 for a cylinder of height = diameter on a no-slip plate at
    which the material yields."""
    path = tmp_path / "slump.toml"
    path.write_text(scenario(tau))
    out = runner.run(path, tmp_path / "out", threads=1, quiet=True, progress=False)
    info = run_json(out)
    if info["status"] != "completed":
        pytest.fail(f"run {info['status']}: {info['reason']}")
    points, fields = snapshot(out, 1)
    fluid = points[fields["kind"] == 0]
    r = np.hypot(fluid[:, 0] - SIZE / 2, fluid[:, 1] - SIZE / 2)
    if r.max() + 0.5 * L0 > SIZE / 2 - 4 * L0:
        pytest.fail(f"the pile (radius {r.max():.3f} m) came within 4 l0 of the side walls")
    height = fluid[r < 1.5 * L0, 2].max() + 0.5 * L0
    slump = (H0 - height) / H0
    expected = pashias(tau)
    assert abs(slump - expected) <= TOLERANCE, (
        f"τ' = {tau}: s' = {slump:.3f}, Pashias {expected:.3f}"
    )
