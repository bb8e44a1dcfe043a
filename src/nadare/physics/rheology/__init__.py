"""Rheology models, chosen by name from the scenario (``material.rheology``)."""

from nadare.physics.rheology.newtonian import Newtonian

RHEOLOGIES = {"newtonian": Newtonian}

__all__ = ["Newtonian", "RHEOLOGIES"]
