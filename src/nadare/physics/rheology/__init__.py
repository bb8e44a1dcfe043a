"""Rheology models, chosen by name from the scenario (``material.rheology``).

Each model has ``kinematic_viscosity(shear_rate, pressure, is_fluid, out) -> capped``,
``wall_viscosity`` (m²/s) and ``needs_shear_rate``.
"""

from nadare.physics.rheology.bingham import Bingham
from nadare.physics.rheology.bingham_dilatant import BinghamDilatant
from nadare.physics.rheology.newtonian import Newtonian

RHEOLOGIES = {"newtonian": Newtonian, "bingham": Bingham, "bingham-dilatant": BinghamDilatant}

__all__ = ["Bingham", "BinghamDilatant", "Newtonian", "RHEOLOGIES"]
