"""Make the inputs of the built-in scenario ``gully-terrain`` (docs/gully.md).

A synthetic avalanche path like the paper's case 2 (near the Yamakoshi tunnel, Niigata:
~90 m drop from the release to the lowest point, the flow entrains snow from the gully's
side walls). The real DEM is not public (SPEC §5), so this script writes our own:

- ``dem.tif``: 1 m cells, 320 m × 80 m, float32 GeoTIFF (deflate) in EPSG:6676
  (JGD2011 / Japan Plane Rectangular CS VIII, the zone of Niigata), placed near Yamakoshi
  so that it opens where a user expects it — the terrain itself is made up.
- ``release.geojson``: the release polygon with ``thickness`` (m, normal to the slope).
- ``cover.geojson``: where the erodible snow cover lies (gully floor and side walls).
- ``path.geojson``: the thalweg, the line runout and travel angle are measured along.

The surface, with x the distance down the path from the DEM's west edge and η the
distance across the thalweg over the gully half-width W:

    z0(x) = H (1 − x/L)²               for x < L, 0 beyond      (thalweg; 48° at x = 0)
    z(x, y) = z0(x) + D(x) g(η),  g = η² (|η| ≤ 1), 1 + (|η| − 1) beyond (gentler banks)
    D(x) = D0 for x < x1, tapering linearly to 0 at x2        (the gully opens into a fan)

Run ``python scripts/make_gully_terrain.py`` to rewrite the files in
``src/nadare/scenario/builtin/gully-terrain/``; tests/test_gully_terrain.py checks that
the shipped files are what this script makes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from shapely.geometry import LineString, Polygon

from nadare.io.gis import Raster, write_geojson, write_raster

#: EPSG:6676 coordinates (m) of the DEM's south-west corner, near Yamakoshi (Niigata).
ORIGIN = (37200.0, 147600.0)
CRS_EPSG = 6676
CELL = 1.0  # m
LENGTH, WIDTH = 320.0, 80.0  # m, along x (down the path) and across
H, L = 115.0, 180.0  # m: thalweg drop and the distance over which it flattens
D0, W = 6.0, 15.0  # m: gully depth and half-width (side walls 39° at |η| = 1)
X1, X2 = 150.0, 200.0  # m: the gully tapers out between these
Y_AXIS = 40.0  # m: the thalweg's distance from the south edge
RELEASE = (15.0, 35.0, 6.0, 1.5)  # x from, x to, half-width across, thickness (m)
COVER = (40.0, 160.0, 10.0, 0.75)  # x from, x to, half-width across, thickness (m)
OUT = Path(__file__).resolve().parents[1] / "src/nadare/scenario/builtin/gully-terrain"


def thalweg(x: np.ndarray) -> np.ndarray:
    """z0(x) (m): a parabola that meets the flat runout with zero slope at x = L."""
    return np.where(x < L, H * (1.0 - np.minimum(x, L) / L) ** 2, 0.0)


def depth(x: np.ndarray) -> np.ndarray:
    """D(x) (m): the gully's depth, tapering out between X1 and X2."""
    return D0 * np.clip((X2 - x) / (X2 - X1), 0.0, 1.0)


def surface(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """z(x, y) (m) in local coordinates (m from the south-west corner)."""
    eta = np.abs(y - Y_AXIS) / W
    g = np.where(eta <= 1.0, eta**2, 1.0 + (eta - 1.0))
    return thalweg(x) + depth(x) * g


def _box(x0: float, x1: float, half: float) -> Polygon:
    ox, oy = ORIGIN
    return Polygon(
        [
            (ox + x0, oy + Y_AXIS - half),
            (ox + x1, oy + Y_AXIS - half),
            (ox + x1, oy + Y_AXIS + half),
            (ox + x0, oy + Y_AXIS + half),
        ]
    )


def make(out: Path = OUT) -> dict[str, Path]:
    """Write the four files into ``out``; returns their paths by name."""
    out.mkdir(parents=True, exist_ok=True)
    cols, rows = int(LENGTH / CELL), int(WIDTH / CELL)
    xc = (np.arange(cols) + 0.5) * CELL
    yc = WIDTH - (np.arange(rows) + 0.5) * CELL  # row 0 = north
    z = surface(xc[None, :], yc[:, None])
    crs = CRS.from_epsg(CRS_EPSG)
    transform = rasterio.Affine(CELL, 0.0, ORIGIN[0], 0.0, -CELL, ORIGIN[1] + WIDTH)
    like = Raster(data=np.zeros((rows, cols)), transform=transform, crs=crs, driver="GTiff")
    ox, oy = ORIGIN
    x0, x1, half, thick = RELEASE
    c0, c1, chalf, cthick = COVER
    path = LineString([(ox + s, oy + Y_AXIS) for s in np.arange(0.0, LENGTH + 0.1, 10.0)])
    return {
        "dem": write_raster(out / "dem.tif", z, like),
        "release": write_geojson(
            out / "release.geojson", [(_box(x0, x1, half), {"thickness": thick})], crs
        ),
        "cover": write_geojson(
            out / "cover.geojson", [(_box(c0, c1, chalf), {"thickness": cthick})], crs
        ),
        "path": write_geojson(out / "path.geojson", [(path, {"name": "thalweg"})], crs),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="folder to write into")
    args = parser.parse_args()
    for name, path in make(args.out).items():
        print(f"{name}: {path}")
    z = surface(np.array([0.5 * (RELEASE[0] + RELEASE[1])]), np.array([Y_AXIS]))[0]
    top = thalweg(np.array([RELEASE[0]]))[0]
    print(f"release centre {z:.1f} m above the runout, its top {top:.1f} m")


if __name__ == "__main__":
    main()
