"""Cost of building the erodible cover against DEM area: one cover polygon on a DEM of
area A and of 4A.

Issue 18 acceptance: "the cover build on a 4× larger DEM costs < 15 % more". The cover
(``[erodible]``, scenario/terrain.py ``_build_cover``) is laid only over its polygons'
plan boxes; before, it was laid over the whole terrain and then clipped to the polygons
(on avaKot's 439 × 517 cells of 5 m, 221 s of a 276 s build).

The two synthetic GeoTIFF DEMs are those of bench_terrain_area.py (EPSG:32633, 5 m
cells, a 35° plane with bumps and a gully): A is x ∈ [0, 1100] m, y ∈ [0, 1300] m
(220 × 260 cells) and 4A is x ∈ [0, 2200] m, y ∈ [0, 2600] m (440 × 520 cells, about
avaKot's grid). 4A extends A downhill and to one side, so the lattice's phase is the same
and the polygon (93 m × 132 m, entKot's size, ``--thickness`` 1 m) lies on the same
terrain: both cases make the same particles (checked, to 1e-9 m: the lattice's Newton
inversion starts from a guess scaled by the extent, so the last bits differ).

Timed per case, in one process, cases interleaved (A, 4A, A, 4A, …) against the drift of
a shared machine, median of ``--repeats``:

- ``cover``: reading the cover polygon file and building the cover on the terrain's
  surface lattice (``_cover_input`` + ``_build_cover``); the lattice's tables, which are
  on the DEM grid, are made once per case beforehand and not timed;
- ``build``: the whole terrain build (``build_terrain``: DEM, lattice tables, cover,
  release, …), for context;
- with ``--old``: the previous method, layers over the whole terrain clipped to the
  polygon (``SurfaceLattice.layers`` over the extent + ``shapely.contains_xy``), on the
  same lattice. It is heavy: at l0 = 0.5 m it is ~22 M columns on 4A (use
  ``--spacing 1``).

    python benchmarks/bench_cover.py                       # l0 = 0.5 m, 5 repeats
    python benchmarks/bench_cover.py --old --spacing 1.0   # with the old method
    python benchmarks/bench_cover.py --quick               # 1 repeat, smoke test

Prints a table and writes benchmarks/results_cover.json (``--json`` to change).
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

from bench_terrain_area import CELL_M, EXTENTS, write_dem  # noqa: E402
from terrain_inputs import polygon_shapefile, write_scenario  # noqa: E402

from nadare.geometry.terrain_walls import SurfaceLattice  # noqa: E402
from nadare.scenario import terrain as terrain_module  # noqa: E402
from nadare.scenario.load import load_scenario  # noqa: E402
from nadare.state import Kind  # noqa: E402

#: The cover polygon (m, EPSG:32633): 93 m × 132 m, the size of avaKot's entKot.shp.
COVER = [(70.0, 600.0), (163.0, 610.0), (150.0, 700.0), (110.0, 732.0), (75.0, 690.0)]
#: The release: an 8 m × 8 m layer, 1 m thick, just above the cover.
RELEASE_X, RELEASE_Y = (50.0, 58.0), (646.0, 654.0)


def scenario(work: Path, case: str, spacing: float, thickness: float):
    """The scenario of one case (DEM ``case``, the cover polygon file), loaded."""
    dem = work / f"dem_{case}.tif"
    if not dem.exists():
        write_dem(dem, EXTENTS[case], CELL_M)
    ent = work / "ent.shp"
    if not ent.exists():
        polygon_shapefile(ent, [COVER], [thickness], crs="EPSG:32633")
    data = {
        "name": f"cover-{case}",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant", "wall_viscosity_m2_s": 0.0625},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [
            {
                "kind": "layer",
                "x_m": list(RELEASE_X),
                "y_m": list(RELEASE_Y),
                "thickness_m": 1.0,
            }
        ],
        "erodible": {"file": str(ent)},
        "numerics": {"spacing_m": spacing, "end_time_s": 1.0},
        "output": {"figures": False},
    }
    return load_scenario(write_scenario(work / f"{case}.toml", data))


def lattice_of(s) -> SurfaceLattice:
    """The surface lattice the terrain build makes (tables on the DEM grid)."""
    surface, dem, _, _ = terrain_module.build_surface(s)
    return SurfaceLattice(surface, s.numerics.spacing_m, 3, min(dem.cell_size))


def time_cover(s, lattice: SurfaceLattice) -> tuple[float, np.ndarray]:
    """Seconds to read the cover file and build the cover; its particle positions (m)."""
    gc.collect()
    t0 = time.perf_counter()
    cover = terrain_module._build_cover(s, terrain_module._cover_input(s, []), lattice, [], [])
    return time.perf_counter() - t0, cover.position


def time_old(s, lattice: SurfaceLattice, thickness: float) -> tuple[float, int]:
    """Seconds of the previous method (layers over the whole extent, clipped to the
    polygon) for a cover ``thickness`` (m) thick, and the particles it keeps."""
    gc.collect()
    t0 = time.perf_counter()
    n = max(1, round(thickness / lattice.spacing))
    xmin, xmax, ymin, ymax = lattice.surface.extent()
    lay = lattice.layers(np.array([xmin, ymin]), np.array([xmax, ymax]), 1, n, above=True)
    keep = shapely.contains_xy(Polygon(COVER), lay.position[:, 0], lay.position[:, 1])
    kept = int(keep.sum())
    return time.perf_counter() - t0, kept


def time_build(s) -> tuple[float, int]:
    """Seconds of the whole terrain build and its erodible particle count."""
    gc.collect()
    t0 = time.perf_counter()
    geo = terrain_module.build_terrain(s, 3, 2.0)
    return time.perf_counter() - t0, int(np.sum(geo.static_kind == Kind.ERODIBLE))


def commit() -> str:
    """The checkout's commit (short hash, '+' when the tree has changes)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", str(HERE.parent / "src")],
            capture_output=True,
            text=True,
            cwd=HERE,
        ).stdout.strip()
        return head + ("+" if dirty else "")
    except OSError:
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=0.5, help="l0 (m)")
    ap.add_argument("--thickness", type=float, default=1.0, help="cover thickness (m)")
    ap.add_argument("--old", action="store_true", help="also time the previous method")
    ap.add_argument("--quick", action="store_true", help="1 repeat")
    ap.add_argument("--json", type=Path, default=HERE / "results_cover.json")
    args = ap.parse_args()
    repeats = 1 if args.quick else args.repeats
    cases = ("A", "4A")
    times: dict[str, dict[str, list[float]]] = {c: {"cover": [], "build": []} for c in cases}
    if args.old:
        for c in cases:
            times[c]["old"] = []
    info: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="bench_cover_") as tmp:
        work = Path(tmp)
        scen = {c: scenario(work, c, args.spacing, args.thickness) for c in cases}
        lattices = {c: lattice_of(scen[c]) for c in cases}
        positions = {}
        time_cover(scen["A"], lattices["A"])  # warm-up (imports, shapely, file cache)
        for _ in range(repeats):
            for c in cases:
                dt, positions[c] = time_cover(scen[c], lattices[c])
                times[c]["cover"].append(dt)
                dt, count = time_build(scen[c])
                times[c]["build"].append(dt)
                info[c] = {"cover_particles": int(positions[c].shape[0]), "built": count}
                if args.old:
                    dt, kept = time_old(scen[c], lattices[c], args.thickness)
                    times[c]["old"].append(dt)
                    info[c]["old_particles"] = kept
        # the lattice's Newton inversion starts from a guess scaled by the extent, so the
        # last bits of a position differ between the DEMs: the same particles to 1e-9 m
        same = positions["A"].shape == positions["4A"].shape
        gap = float(np.abs(positions["A"] - positions["4A"]).max()) if same else np.inf
        same = same and gap < 1e-9
    med = {c: {k: statistics.median(v) for k, v in times[c].items()} for c in cases}
    ratio = {k: med["4A"][k] / med["A"][k] for k in med["A"]}
    print(f"l0 = {args.spacing} m, cover {args.thickness} m thick, {repeats} repeats (medians, s)")
    head = f"{'case':<5} {'DEM cells':>11} {'cover particles':>16} {'cover':>8} {'build':>8}"
    if args.old:
        head += f" {'old cover':>10}"
    print(head)
    for c in cases:
        x0, x1, y0, y1 = EXTENTS[c]
        cells = f"{int((y1 - y0) / CELL_M)} × {int((x1 - x0) / CELL_M)}"
        row = (
            f"{c:<5} {cells:>11} {info[c]['cover_particles']:>16} "
            f"{med[c]['cover']:>8.3f} {med[c]['build']:>8.3f}"
        )
        if args.old:
            row += f" {med[c]['old']:>10.3f}"
        print(row)
    row = f"{'4A/A':<5} {'':>11} {'':>16} {ratio['cover']:>8.3f} {ratio['build']:>8.3f}"
    if args.old:
        row += f" {ratio['old']:>10.3f}"
    print(row)
    print(
        f"same cover particles on A and 4A: {same} (positions within {gap:.2g} m); "
        "target: cover 4A/A < 1.15"
    )
    result = {
        "spacing_m": args.spacing,
        "thickness_m": args.thickness,
        "repeats": repeats,
        "times_s": times,
        "medians_s": med,
        "ratio_4A_over_A": ratio,
        "cases": info,
        "same_particles": bool(same),
        "max_position_gap_m": gap,
        "commit": commit(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "python": platform.python_version(),
        },
    }
    args.json.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
