"""Fluid that leaves an open-topped tank over its walls (a splash) is removed and counted.

A tank's walls rise to its height; a jet that runs up a wall can rise above the top and
fall outside (the 3D dam break's run-up on the far wall). That water has left the
experiment: like a particle that leaves the terrain (geometry/terrain_walls.py,
TerrainBoundary), it is removed and counted in ``lost`` (run.json particles.lost), and
the invariant of the snow count takes it into account (simulation.Simulation).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from nadare.state import Kind, Particles

log = logging.getLogger("nadare")


@dataclass
class TankOutflow:
    """The time loop's view of an open tank with inner region [0, size] (m) and walls
    ``thickness`` (m) thick: a fluid particle outside the walls' outer footprint in plan
    has gone over them and is removed before the next step."""

    size: np.ndarray
    thickness: float
    lost: int = 0

    def outside(self, particles: Particles) -> np.ndarray:
        """Indices of the fluid particles beyond the walls' outer faces (in plan)."""
        fluid = np.flatnonzero(particles.kind == Kind.FLUID)
        plan = particles.position[fluid, :-1]
        lo = -self.thickness
        hi = self.size[:-1] + self.thickness
        return fluid[((plan < lo) | (plan > hi)).any(axis=1)]

    def update(self, particles: Particles) -> bool:
        gone = self.outside(particles)
        if gone.size == 0:
            return False
        keep = np.ones(particles.n, dtype=bool)
        keep[gone] = False
        particles.reorder(keep)
        first = self.lost == 0
        self.lost += int(gone.size)
        (log.warning if first else log.debug)(
            "%d fluid particles went over the tank's walls and were removed; %d lost so far",
            gone.size,
            self.lost,
        )
        return True

    def check(self, particles: Particles) -> str | None:
        return None
