"""The paper's snow model: Bingham (eq 6) below γ̇0, dilatant η' = k γ̇ above (eqs 7–8)."""

from __future__ import annotations

from dataclasses import dataclass

from nadare.physics.rheology.bingham import Bingham


@dataclass
class BinghamDilatant(Bingham):
    """As :class:`Bingham`, plus dilatant_shear_rate γ̇0 (1/s) above which η' = k γ̇."""

    dilatant_shear_rate: float = 5.0
    dilatant = True
