"""Tables for docs/gully.md from a ``nadare run gully-terrain`` comparison directory.

    python scripts/summarise_gully.py results/gully-terrain [--figures docs/figures]

Prints, per variant: the front every 5 s along the thalweg (distance, speed, travel
angle; the paper's Fig. 7/8 analogue), the runout and stop, and where the snow cover was
eroded — on the gully floor or up its side walls (from the erosion raster, by distance
from the thalweg). With --figures, copies the comparison's runout plot and each
variant's extent and erosion maps there as gully_*.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import make_gully_terrain as m  # the sibling script: run this one as a script
import numpy as np

from nadare.io.gis import read_dem


def fronts(run: Path, every: float = 5.0) -> list[dict]:
    """front_s, front_speed, travel angle at t = every, 2·every, … (nearest row)."""
    rows = list(csv.DictReader(open(run / "timeseries.csv")))
    t = np.array([float(r["t"]) for r in rows])
    out = []
    for when in np.arange(every, t[-1] + 1e-9, every):
        r = rows[int(np.argmin(np.abs(t - when)))]
        out.append(
            {
                "t": float(r["t"]),
                "front_s": float(r["front_s"]),
                "speed": float(r["front_speed"]),
                "angle": float(r["travel_angle_deg"]),
                "fluid": int(float(r["fluid"])),
                "eroded": int(float(r["eroded_total"])),
                "deposited": int(float(r["deposited_total"])),
            }
        )
    return out


def erosion_bands(run: Path) -> list[tuple[str, float, int]]:
    """(band, eroded volume m³, cells) of the erosion raster by distance from the thalweg.

    The raster holds depths normal to the slope (docs/terrain.md), so a cell's volume is
    its depth times its surface area dx·dy·√(1 + |∇z|²) (∇z from the shipped DEM).
    """
    path = run / "rasters" / "erosion.tif"
    if not path.exists():
        return []
    r = read_dem(path)
    depth = np.nan_to_num(r.data, nan=0.0)
    y = r.y_centers - m.ORIGIN[1] - m.Y_AXIS
    dist = np.abs(y)[:, None] * np.ones((1, depth.shape[1]))
    dem = read_dem(m.OUT / "dem.tif")
    dx, dy = dem.cell_size
    zy, zx = np.gradient(dem.data, dy, dx)
    cell = dx * dy * np.sqrt(1.0 + zx**2 + zy**2)
    bands = [("floor, |y| < 3 m", 0.0, 3.0), ("side walls, 3–10 m", 3.0, 10.0)]
    out = []
    for name, lo, hi in bands:
        sel = (dist >= lo) & (dist < hi)
        volume = float((depth * cell)[sel].sum())
        out.append((name, volume, int(np.count_nonzero(depth[sel] > 0))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("--figures", type=Path, default=None)
    args = ap.parse_args()
    variants = json.loads((args.results / "variants.json").read_text())["variants"]
    for name, where in variants.items():
        run = Path(where)
        info = json.loads((run / "run.json").read_text())
        print(f"## {name}: {info['status']} at t = {info['time_s']:.2f} s — {info['reason']}")
        print("| t (s) | front (m along the path) | front speed (m/s) | travel angle (°) "
              "| flowing | eroded (total) | deposited (total) |")  # fmt: skip
        print("|---|---|---|---|---|---|---|")
        for f in fronts(run):
            print(
                f"| {f['t']:.1f} | {f['front_s']:.1f} | {f['speed']:.1f} | {f['angle']:.1f} "
                f"| {f['fluid']:,} | {f['eroded']:,} | {f['deposited']:,} |"
            )
        for band, volume, cells in erosion_bands(run):
            print(f"- erosion, {band}: {volume:.1f} m³ over {cells} cells")
        if args.figures is not None:
            args.figures.mkdir(parents=True, exist_ok=True)
            for fig in ("map_extent", "map_erosion", "map_pfv", "map_deposit"):
                src = run / "figures" / f"{fig}.png"
                if src.exists():
                    shutil.copy(src, args.figures / f"gully_{name}_{fig[4:]}.png")
        print()
    if args.figures is not None:
        shutil.copy(args.results / "figures" / "runout.png", args.figures / "gully_runout.png")


if __name__ == "__main__":
    main()
