"""The global particle lattice: square (2D) or simple cubic (3D), spacing l0.

Lattice points sit at (i + ½) l0 from the lattice origin, so that a wall face placed on
the origin lies half-way between the last fluid layer and the first wall layer.
"""

from __future__ import annotations

import numpy as np


def lattice_points(
    lo: np.ndarray, hi: np.ndarray, spacing: float, origin: np.ndarray | None = None
) -> np.ndarray:
    """Lattice points (m) with lo ≤ x < hi on every axis, (m, d) float64."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    origin = np.zeros_like(lo) if origin is None else np.asarray(origin, dtype=float)
    tol = 1e-9 * spacing
    axes = []
    for k in range(lo.size):
        first = int(np.ceil((lo[k] - origin[k]) / spacing - 0.5 - 1e-9))
        last = int(np.floor((hi[k] - origin[k]) / spacing - 0.5 - 1e-9))
        idx = np.arange(first, last + 1)
        x = origin[k] + (idx + 0.5) * spacing
        axes.append(x[(x >= lo[k] - tol) & (x < hi[k] - tol)])
    if any(a.size == 0 for a in axes):
        return np.zeros((0, lo.size))
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)
