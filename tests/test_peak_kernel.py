"""The kernel estimate of the flow thickness rasters (geometry/grid.py rasterize_spread,
used by simulation/diagnostics/peak_fields.py): on a DEM whose cells are about l0,
per-cell particle volumes alias into stripes; the tent kernel of radius 2 l0 gives the
layer's thickness everywhere and keeps the volume."""

from __future__ import annotations

import numpy as np
import pytest
from rasterio.transform import from_origin

from nadare.geometry.grid import Raster, rasterize_spread, rasterize_sum


def _grid(n: int, cell: float) -> Raster:
    return Raster(np.zeros((n, n)), from_origin(0.0, n * cell, cell, cell), None, "GTiff", None)


def test_spread_keeps_the_volume_of_points_well_inside():
    rng = np.random.default_rng(4)
    grid = _grid(20, 1.0)
    x, y = rng.uniform(3.0, 17.0, 500), rng.uniform(3.0, 17.0, 500)
    v = rng.random(500)
    out = rasterize_spread(x, y, v, grid, 2.5)
    assert out.sum() == pytest.approx(v.sum(), rel=0.01)
    assert (out >= 0).all()
    one = rasterize_spread(np.array([10.3]), np.array([7.9]), np.ones(1), grid, 2.5)
    assert one.sum() == pytest.approx(1.0, rel=0.03)
    far = rasterize_spread(np.array([-10.0]), np.array([5.0]), np.ones(1), grid, 2.5)
    assert far.sum() == 0.0
    with pytest.raises(ValueError, match="must exceed the cell size"):
        rasterize_spread(x, y, v, grid, 1.0)


@pytest.mark.parametrize("cell", [0.8, 1.0, 1.3])
def test_a_uniform_layer_reads_as_its_thickness_on_cells_of_about_l0(cell):
    """Two layers of particles at l0 = 1 m (volume l0³ each): binned on cells of
    0.8–1.3 l0 the cells hold 0, 1 or 2 columns (stripes); spread over 2 l0 they read the
    layer's 2 m within 1 %."""
    l0, layers = 1.0, 2
    g = np.arange(0.5, 40.0, l0)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    x, y = np.repeat(x, layers), np.repeat(y, layers)
    n = int(40.0 / cell)
    grid = _grid(n, cell)
    v = np.full(x.size, l0**3)
    binned = rasterize_sum(x, y, v, grid) / cell**2
    smooth = rasterize_spread(x, y, v, grid, 2 * l0) / cell**2
    inner = (slice(4, -4), slice(4, -4))
    if cell != 1.0:
        assert binned[inner].std() / binned[inner].mean() > 0.15  # the aliasing today
    assert smooth[inner].mean() == pytest.approx(layers * l0, rel=0.01)
    assert smooth[inner].std() / smooth[inner].mean() < 0.01
