"""Wall geometry behind one interface: anything that yields wall and dummy particles.

A :class:`WallSource` returns particle positions with their kind (WALL for the layers
that take part in the pressure equation, DUMMY for the inner layers that only complete
the number density). Later geometry (terrain, piles, dams) plugs in through the same
interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from nadare.geometry.lattice import lattice_points
from nadare.state import Kind


class WallSource(Protocol):
    def wall_particles(
        self, spacing: float, layers: int, wall_layers: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(positions (m, d) in m, kinds (m,) int8) of this wall's particles."""

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box (m) that fluid may occupy; leaving it is a failure."""


def wall_layer_count(spacing: float, re_density: float, re_laplacian: float) -> int:
    """Layers of wall + dummy particles so that near-wall sums are complete.

    max(⌈re_density/l0⌉ + 1, ⌈re_laplacian/l0⌉): 4 for the usual radii in 2D and 3D.
    """
    return int(
        max(np.ceil(re_density / spacing - 1e-9) + 1, np.ceil(re_laplacian / spacing - 1e-9))
    )


@dataclass
class BoxTank:
    """An open-topped rectangular tank; inner region [0, size] on every axis (m).

    The walls (floor and sides) rise to the tank's height ``size[-1]``.
    """

    size: np.ndarray

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.zeros_like(self.size)
        hi = self.size.copy()
        hi[-1] = self.size[-1] * 4.0 + 1.0
        return lo, hi

    def wall_particles(
        self, spacing: float, layers: int, wall_layers: int
    ) -> tuple[np.ndarray, np.ndarray]:
        thick = layers * spacing
        lo = -np.full(self.size.size, thick)
        hi = self.size + thick
        hi[-1] = self.size[-1]
        return _wall_layers(
            lattice_points(lo, hi, spacing),
            self.size,
            spacing,
            wall_layers,
            open_top=True,
            periodic=(),
        )


@dataclass
class Channel:
    """A channel [0, size] (m) periodic along ``periodic`` axes, with a floor at z = 0,
    an optional lid at z = size[-1] and side walls on non-periodic horizontal axes.

    ``incline`` (rad) tilts gravity: the channel is a plane inclined downhill along +x.
    """

    size: np.ndarray
    periodic: tuple[int, ...]
    lid: bool
    incline: float = 0.0

    @property
    def period(self) -> np.ndarray:
        p = np.zeros(self.size.size)
        for k in self.periodic:
            p[k] = self.size[k]
        return p

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.zeros_like(self.size)
        hi = self.size.copy()
        if not self.lid:
            hi[-1] = self.size[-1] * 4.0 + 1.0
        return lo, hi

    def wall_particles(
        self, spacing: float, layers: int, wall_layers: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        thick = layers * spacing
        lo = -np.full(self.size.size, thick)
        hi = self.size + thick
        for k in self.periodic:
            lo[k], hi[k] = 0.0, self.size[k]
        if not self.lid:
            hi[-1] = self.size[-1]
        return _wall_layers(
            lattice_points(lo, hi, spacing),
            self.size,
            spacing,
            wall_layers,
            open_top=not self.lid,
            periodic=self.periodic,
        )


def _wall_layers(
    pts: np.ndarray,
    size: np.ndarray,
    spacing: float,
    wall_layers: int,
    open_top: bool,
    periodic: tuple[int, ...],
):
    """Keep the lattice points outside the box [0, size]; the first ``wall_layers`` layers
    are WALL, the rest DUMMY. Depth behind the face: the largest excess over the box on
    any axis (periodic axes and an open top do not count)."""
    outside = np.maximum(np.maximum(-pts, pts - size), 0.0)
    if open_top:
        outside[:, -1] = np.maximum(-pts[:, -1], 0.0)
    for k in periodic:
        outside[:, k] = 0.0
    depth = outside.max(axis=1)
    keep = depth > 0.0
    pts, depth = pts[keep], depth[keep]
    layer = np.rint(depth / spacing + 0.5).astype(int)
    kind = np.where(layer <= wall_layers, Kind.WALL, Kind.DUMMY).astype(np.int8)
    return pts, kind, depth
