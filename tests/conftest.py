"""Shared fixtures: the reference data folder and a runner that keeps output in tmp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nadare.geometry.lattice import lattice_points
from nadare.operators.kernel import reference_values
from nadare.operators.neighbors import build_neighbor_list

VALIDATION_DATA = Path(__file__).resolve().parent / "data" / "validation"


@pytest.fixture
def validation_dir() -> Path:
    """tests/data/validation: the published reference data (Martin & Moyce 1952 tables),
    carried in the repository with its sources (see README.md there)."""
    return VALIDATION_DATA


@pytest.fixture(params=[2, 3])
def lattice(request):
    """A square/cubic lattice (l0 = 0.1 m) in random order, its reference values, neighbour
    list at re_laplacian and the particles whose full neighbourhood lies inside."""
    dim = request.param
    l0 = 0.1
    n = 12 if dim == 2 else 9
    pts = lattice_points(np.zeros(dim), np.full(dim, n * l0), l0)
    rng = np.random.default_rng(0)
    pts = pts[rng.permutation(pts.shape[0])]
    re_lap = (4.0 if dim == 2 else 3.1) * l0
    ref = reference_values(l0, dim, 2.1 * l0, re_lap)
    nb = build_neighbor_list(pts, re_lap)
    centre = np.full(dim, n * l0 / 2)
    interior = np.all(np.abs(pts - centre) < n * l0 / 2 - re_lap - 1e-9, axis=1)
    assert interior.sum() > 0
    return dim, l0, pts, ref, nb, interior
