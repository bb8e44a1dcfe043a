"""Newtonian fluid: constant kinematic viscosity ν (m²/s)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Newtonian:
    """τ = ρ ν γ̇ with constant ν (m²/s); fluid–wall pairs use ``wall_viscosity`` (m²/s)."""

    viscosity: float
    wall_viscosity: float

    def kinematic_viscosity(
        self, shear_rate: np.ndarray | None, pressure: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """Apparent kinematic viscosity per particle (m²/s), written into ``out``."""
        out[:] = self.viscosity
        return out

    @property
    def needs_shear_rate(self) -> bool:
        return False

    def max_viscosity(self) -> float:
        return max(self.viscosity, self.wall_viscosity)
