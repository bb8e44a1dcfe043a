"""Struct-of-arrays particle state (SI units).

Coordinates: ``dim`` is 2 or 3; the last axis is vertical (gravity along −z in 3D,
−y in 2D, SPEC §2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class Kind(IntEnum):
    """Particle kinds (SPEC §4).

    FLUID: flowing material. WALL: bed/wall surface, takes part in the pressure equation.
    DUMMY: inner wall layers, number density only. ERODIBLE (snow cover) and STRUCTURE
    (piles, dams, walls) behave as WALL; DEPOSITED is flowing snow that has stopped
    (SPEC §3): static and erodible again, its own kind so that deposits can be counted
    and shown.
    """

    FLUID = 0
    WALL = 1
    DUMMY = 2
    ERODIBLE = 3
    STRUCTURE = 4
    DEPOSITED = 5


@dataclass
class Particles:
    """All particles of a run.

    Attributes
    ----------
    position : (n, dim) float64, m
    velocity : (n, dim) float64, m/s
    pressure : (n,) float64, Pa
    kind : (n,) int8, values of :class:`Kind`
    id : (n,) int64, stable identity (state arrays may be reordered for locality)
    """

    position: np.ndarray
    velocity: np.ndarray
    pressure: np.ndarray
    kind: np.ndarray
    id: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @classmethod
    def from_arrays(cls, position: np.ndarray, kind: np.ndarray) -> Particles:
        """New particles at rest with zero pressure, ids 0..n-1 in the given order."""
        position = np.ascontiguousarray(position, dtype=np.float64)
        n = position.shape[0]
        return cls(
            position=position,
            velocity=np.zeros_like(position),
            pressure=np.zeros(n),
            kind=np.ascontiguousarray(kind, dtype=np.int8),
            id=np.arange(n, dtype=np.int64),
        )

    @property
    def n(self) -> int:
        return self.position.shape[0]

    @property
    def dim(self) -> int:
        return self.position.shape[1]

    def count(self, kind: Kind) -> int:
        return int(np.count_nonzero(self.kind == kind))

    def reorder(self, order: np.ndarray) -> None:
        """Index every per-particle array by ``order``: a permutation (for memory
        locality) or a boolean mask (to drop particles)."""
        self.position = np.ascontiguousarray(self.position[order])
        self.velocity = np.ascontiguousarray(self.velocity[order])
        self.pressure = np.ascontiguousarray(self.pressure[order])
        self.kind = np.ascontiguousarray(self.kind[order])
        self.id = np.ascontiguousarray(self.id[order])
        for key, value in self.extra.items():
            self.extra[key] = np.ascontiguousarray(value[order])

    def arrays(self) -> dict[str, np.ndarray]:
        """All per-particle arrays by name (for checkpoints and snapshots)."""
        out = {
            "position": self.position,
            "velocity": self.velocity,
            "pressure": self.pressure,
            "kind": self.kind,
            "id": self.id,
        }
        out.update({f"extra/{k}": v for k, v in self.extra.items()})
        return out

    @classmethod
    def from_saved(cls, arrays: dict[str, np.ndarray]) -> Particles:
        extra = {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("extra/")}
        return cls(
            position=np.ascontiguousarray(arrays["position"], dtype=np.float64),
            velocity=np.ascontiguousarray(arrays["velocity"], dtype=np.float64),
            pressure=np.ascontiguousarray(arrays["pressure"], dtype=np.float64),
            kind=np.ascontiguousarray(arrays["kind"], dtype=np.int8),
            id=np.ascontiguousarray(arrays["id"], dtype=np.int64),
            extra=extra,
        )
