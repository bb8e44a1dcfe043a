"""Exact values of the MPS weight and the lattice reference values (SPEC §4)."""

import math

import numpy as np
import pytest

from nadare.operators.kernel import reference_values, weight


def test_weight_values():
    assert weight(0.5, 2.0) == pytest.approx(3.0)
    assert weight(1.0, 2.1) == pytest.approx(1.1)
    assert weight(2.1, 2.1) == 0.0
    assert weight(3.0, 2.1) == 0.0


def test_n0_2d_by_hand():
    # square lattice, re = 2.1 l0: 4 at l0, 4 at √2 l0, 4 at 2 l0 (√5 l0 > re).
    ref = reference_values(1.0, 2, 2.1, 4.0)
    expected = 4 * (2.1 - 1) + 4 * (2.1 / math.sqrt(2) - 1) + 4 * (2.1 / 2 - 1)
    assert ref.n0_density == pytest.approx(expected, rel=1e-12)
    assert ref.count0 == 12


def test_n0_3d_by_hand():
    # cubic lattice, re = 2.1 l0: 6 at 1, 12 at √2, 8 at √3, 6 at 2 (√5 > 2.1).
    ref = reference_values(1.0, 3, 2.1, 3.1)
    expected = (
        6 * (2.1 - 1)
        + 12 * (2.1 / math.sqrt(2) - 1)
        + 8 * (2.1 / math.sqrt(3) - 1)
        + 6 * (2.1 / 2 - 1)
    )
    assert ref.n0_density == pytest.approx(expected, rel=1e-12)
    assert ref.count0 == 32


@pytest.mark.parametrize("dim,re", [(2, 4.0), (3, 3.1)])
def test_lambda_is_weighted_mean_square_distance(dim, re):
    l0 = 0.01
    ref = reference_values(l0, dim, 2.1 * l0, re * l0)
    reach = int(re) + 1
    sums_w = sums_wr2 = 0.0
    for idx in np.ndindex(*([2 * reach + 1] * dim)):
        r = l0 * math.sqrt(sum((i - reach) ** 2 for i in idx))
        if 0 < r < re * l0:
            w = re * l0 / r - 1
            sums_w += w
            sums_wr2 += w * r * r
    assert ref.n0_laplacian == pytest.approx(sums_w, rel=1e-12)
    assert ref.lambda_laplacian == pytest.approx(sums_wr2 / sums_w, rel=1e-12)
