"""Newtonian fluid: constant kinematic viscosity ν (m²/s)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Newtonian:
    """τ = ρ ν γ̇ with constant ν (m²/s); fluid–wall pairs use ``wall_viscosity`` (m²/s)."""

    viscosity: float
    wall_viscosity: float
    needs_shear_rate = False

    def kinematic_viscosity(
        self,
        shear_rate: np.ndarray | None,
        pressure: np.ndarray,
        is_fluid: np.ndarray,
        out: np.ndarray,
    ) -> int:
        """ν per particle (m²/s) into ``out``; never capped."""
        out[:] = self.viscosity
        return 0

    def viscosity_at_rest(self) -> float:
        """Largest ν (m²/s) of fluid or wall before any flow (for the first Δt)."""
        return max(self.viscosity, self.wall_viscosity)
