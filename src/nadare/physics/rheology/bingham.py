"""Bingham fluid with Mohr–Coulomb yield, Otsuka et al. (2009) regularisation (SPEC eq 6).

    η'(γ̇, p) = η + (c + p⁺ tanφ)/γ̇ · (1 − exp(−m γ̇))

p⁺ = max(p, 0). As γ̇ → 0, η' → η + m (c + p⁺ tanφ): m (s) bounds the viscosity of
unyielded snow. An optional cap η'_max (Pa·s) is applied and counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def bingham_apparent_viscosity(shear_rate, pressure, eta, cohesion, tan_phi, m):
    """η' of eq 6 (Pa·s) for one particle; the γ̇ → 0 limit is η + m τ_y."""
    tau_y = cohesion + max(pressure, 0.0) * tan_phi
    x = m * shear_rate
    if x < 1e-12:
        return eta + m * tau_y
    return eta + tau_y * (-math.expm1(-x)) / shear_rate


@njit(cache=True, inline="always")
def dilatant_apparent_viscosity(shear_rate, pressure, eta, cohesion, tan_phi, m, gamma0):
    """η' of eqs 6–8 (Pa·s): Bingham below γ̇0, dilatant η' = k γ̇ above.

    k = (η γ̇0 + τ_y (1 − e^{−m γ̇0})) / γ̇0², so that the stress η'γ̇ is continuous at γ̇0
    with the regularised eq 6. SPEC eq 8 drops the factor (1 − e^{−m γ̇0}); with the
    default m γ̇0 = 500 the two differ by e^{−500}, i.e. not at all in double precision.
    """
    if shear_rate <= gamma0:
        return bingham_apparent_viscosity(shear_rate, pressure, eta, cohesion, tan_phi, m)
    tau_y = cohesion + max(pressure, 0.0) * tan_phi
    k = (eta * gamma0 + tau_y * (-math.expm1(-m * gamma0))) / (gamma0 * gamma0)
    return k * shear_rate


@njit(parallel=True, cache=True)
def apparent_kinematic_viscosity(
    shear_rate,
    pressure,
    is_fluid,
    density,
    eta,
    cohesion,
    tan_phi,
    m,
    gamma0,
    dilatant,
    eta_max,
    out,
):
    """ν' = η'/ρ (m²/s) of every fluid particle into ``out``; returns how many were capped.

    ``dilatant``: use eqs 6–8, else eq 6 for every γ̇. ``eta_max`` ≤ 0: no cap.
    """
    capped = 0
    for i in prange(out.shape[0]):
        if not is_fluid[i]:
            out[i] = 0.0
            continue
        if dilatant:
            e = dilatant_apparent_viscosity(
                shear_rate[i], pressure[i], eta, cohesion, tan_phi, m, gamma0
            )
        else:
            e = bingham_apparent_viscosity(shear_rate[i], pressure[i], eta, cohesion, tan_phi, m)
        if eta_max > 0.0 and e > eta_max:
            e = eta_max
            capped += 1
        out[i] = e / density
    return capped


@dataclass
class Bingham:
    """SPEC eq 6 for all shear rates.

    density (kg/m³), plastic_viscosity η (Pa·s), cohesion c (Pa), friction_angle φ (deg),
    regularisation m (s), wall_viscosity ν_wall (m²/s), max_viscosity η'_max (Pa·s, or None).
    """

    density: float
    plastic_viscosity: float
    cohesion: float
    friction_angle: float
    regularisation: float
    wall_viscosity: float
    max_viscosity: float | None = None
    dilatant_shear_rate: float = math.inf
    needs_shear_rate = True
    dilatant = False

    def viscosity_at_rest(self) -> float:
        """Largest ν (m²/s) at rest with p = 0: (η + m c)/ρ or ν_wall (for the first Δt)."""
        unyielded = self.plastic_viscosity + self.regularisation * self.cohesion
        if self.max_viscosity:
            unyielded = min(unyielded, self.max_viscosity)
        return max(unyielded / self.density, self.wall_viscosity)

    def kinematic_viscosity(
        self, shear_rate: np.ndarray, pressure: np.ndarray, is_fluid: np.ndarray, out: np.ndarray
    ) -> int:
        """ν' per particle (m²/s) into ``out``; returns the number of capped particles."""
        return int(
            apparent_kinematic_viscosity(
                shear_rate,
                pressure,
                is_fluid,
                self.density,
                self.plastic_viscosity,
                self.cohesion,
                math.tan(math.radians(self.friction_angle)),
                self.regularisation,
                self.dilatant_shear_rate,
                self.dilatant,
                self.max_viscosity or 0.0,
                out,
            )
        )
