"""Terrain cost against DEM area: the same release on a DEM of area A and of 4A.

Issue acceptance: "the same release on a DEM of 4× the area changes time per step and
memory by less than 15 %". Terrain walls are made per tile near the flow
(geometry/terrain_walls.py), so the step should not see the DEM's size; what does grow
with it is the DEM itself, the surface lattice's tables (on the DEM grid) and the peak
rasters of the outputs (on the DEM grid, updated every step).

Two synthetic GeoTIFF DEMs (EPSG:32633, 5 m cells) of the same terrain function — an
inclined plane (35°, falling along +x) with bumps and a shallow gully along the release's
centre line:

- A:  x ∈ [0, 1100] m, y ∈ [0, 1300] m  (220 × 260 cells, a quarter of avaKot's grid)
- 4A: x ∈ [0, 2200] m, y ∈ [0, 2600] m  (440 × 520 cells, about avaKot's grid)

4A is A extended downhill (+x) and to one side (+y), so the release (an 8 m × 8 m layer,
1 m thick, l0 = 0.25 m: 4 particle layers, bingham-dilatant snow) sits at the same
coordinates, 60 m below the top edge, on the same local topography. The lower-left corner
is kept on purpose: the surface lattice measures arc lengths from the extent's lower
corner, so a DEM extended below y = 0 shifts the lattice's phase at the release and the
"same" release gets a slightly different particle set (±1 % here, seen with an extent
y ∈ [−650, 1950]); with the corner kept the particle sets are identical. Each case runs
``--steps`` steps (``nadare.runner.run(..., max_steps=N)``, 1 numba thread by default) in
a fresh subprocess after a warm-up run on a tiny DEM (so kernels are loaded before);
cases are interleaved (A, 4A, A, 4A, …) against the drift of a shared machine and
repeated; medians are quoted.

Measured per case:
- time per step: the median over the steps of each step's wall time (timestamps of the
  per-step writer call, step + terrain wall tiles + writers incl. the per-step peak
  rasters), run.json wall_time_s / steps, the loop's CPU time / steps (robust to other
  jobs on a shared machine with 1 thread) and the solver phases alone (sum of run.json
  timings_s / steps);
- peak RSS of the child (VmHWM) and its growth over the RSS after the warm-up;
- particle counts (run.json "particles");
- the control: bytes of the arrays on the DEM grid (the DEM, the lattice tables h, ∂h,
  s₁, s₂, and the four peak-field arrays), measured after the run.

    python benchmarks/bench_terrain_area.py              # 3 repeats, 80 steps
    python benchmarks/bench_terrain_area.py --quick      # 1 repeat, 10 steps, smoke test

Prints a table and writes benchmarks/results_terrain_area.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SLOPE_DEG = 35.0
CELL_M = 5.0
# (x0, x1, y0, y1) of the two DEMs (m, EPSG:32633)
EXTENTS = {"A": (0.0, 1100.0, 0.0, 1300.0), "4A": (0.0, 2200.0, 0.0, 2600.0)}
RELEASE_X = (60.0, 68.0)
RELEASE_Y = (646.0, 654.0)
GULLY_Y = 650.0


def terrain(x, y):
    """Height (m) of the synthetic slope at plan points."""
    import numpy as np

    t = np.tan(np.radians(SLOPE_DEG))
    bumps = 4.0 * np.sin(2 * np.pi * x / 90.0) * np.sin(2 * np.pi * y / 110.0)
    gully = -6.0 * np.exp(-(((y - GULLY_Y) / 25.0) ** 2))
    return 3000.0 - t * x + bumps + gully


def write_dem(path: Path, extent, cell: float) -> tuple[int, int]:
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    x0, x1, y0, y1 = extent
    cols, rows = int(round((x1 - x0) / cell)), int(round((y1 - y0) / cell))
    xc = x0 + (np.arange(cols) + 0.5) * cell
    yc = y1 - (np.arange(rows) + 0.5) * cell  # row 0 = north
    xx, yy = np.meshgrid(xc, yc)
    z = terrain(xx, yy).astype(np.float32)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=cols,
        height=rows,
        count=1,
        dtype="float32",
        crs="EPSG:32633",
        transform=from_origin(x0, y1, cell, cell),
        nodata=-9999.0,
    ) as dst:
        dst.write(z, 1)
    return rows, cols


def scenario_text(name: str, dem: Path, spacing: float, release_x, release_y) -> str:
    return f"""
name = "{name}"
dimension = 3
[material]
rheology = "bingham-dilatant"
wall_viscosity_m2_s = 0.0625
[domain]
kind = "terrain"
[domain.surface]
kind = "dem"
path = "{dem}"
[[release]]
kind = "layer"
thickness_m = 1.0
x_m = [{release_x[0]}, {release_x[1]}]
y_m = [{release_y[0]}, {release_y[1]}]
[numerics]
spacing_m = {spacing}
end_time_s = 100.0
max_dt_s = 0.002
[output]
figures = false
snapshot_interval_s = 1000.0
checkpoint_interval_s = 1000.0
"""


def _status_kib(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return -1


def child(args) -> None:
    """One case in this (fresh) process: warm-up on a tiny DEM, then the case."""
    import numba

    from nadare.runner import run
    from nadare.simulation.simulation import Simulation

    numba.set_num_threads(args.threads)
    work = Path(args.work)
    # Per-step wall times and the loop's CPU time, without touching src/: every step ends
    # with one fire_writers call (and the loop starts with one), so the differences of
    # their timestamps are the steps' durations, writers included.
    stamps: list[float] = []
    loop_cpu: list[float] = []
    fire, loop = Simulation.fire_writers, Simulation.run

    def fire_timed(self, row):
        fire(self, row)
        stamps.append(time.perf_counter())

    def run_timed(self, *a, **k):
        c0 = time.process_time()
        try:
            return loop(self, *a, **k)
        finally:
            loop_cpu.append(time.process_time() - c0)

    Simulation.fire_writers = fire_timed
    Simulation.run = run_timed
    run(
        work / "warmup.toml",
        out=work / f"out-warmup-{os.getpid()}",
        quiet=True,
        progress=False,
        max_steps=3,
    )
    rss0 = _status_kib("VmRSS")
    stamps.clear()
    loop_cpu.clear()
    t0 = time.perf_counter()
    out = work / f"out-{args.case}-{os.getpid()}"
    run(work / f"{args.case}.toml", out=out, quiet=True, progress=False, max_steps=args.steps)
    total = time.perf_counter() - t0
    hwm = _status_kib("VmHWM")
    info = json.loads((out / "run.json").read_text())
    steps = max(info["steps"], 1)
    step_s = [b - a for a, b in zip(stamps[:-1], stamps[1:], strict=True)]

    # control: arrays on the DEM grid (built again after the peak was read)
    import numpy as np

    from nadare.scenario.build import build_geometry, resolve
    from nadare.scenario.load import load_scenario

    s = resolve(load_scenario(work / f"{args.case}.toml"))
    geo = build_geometry(s)
    lat = geo.terrain.lattice
    grid = geo.terrain.grid
    lattice_bytes = sum(a.nbytes for a in (lat.h, lat.hx, lat.hy, lat.s1, lat.s2))
    cells = int(grid.data.size)
    info_out = {
        "case": args.case,
        "steps": info["steps"],
        "time_s": info["time_s"],
        "status": info["status"],
        "particles": info["particles"],
        "wall_time_s": info["wall_time_s"],
        "ms_per_step": 1e3 * info["wall_time_s"] / steps,
        "median_step_ms": 1e3 * statistics.median(step_s),
        "min_step_ms": 1e3 * min(step_s),
        "cpu_ms_per_step": 1e3 * loop_cpu[0] / steps,
        "solver_ms_per_step": 1e3 * sum(info["timings_s"].values()) / steps,
        "build_and_output_s": total - info["wall_time_s"],
        "peak_rss_mib": hwm / 1024,
        "rss_after_warmup_mib": rss0 / 1024,
        "rss_growth_mib": (hwm - rss0) / 1024,
        "dem_cells": cells,
        "dem_shape": list(grid.data.shape),
        "dem_mib": grid.data.nbytes / 2**20,
        "lattice_tables_mib": lattice_bytes / 2**20,
        "peak_rasters_mib": 4 * cells * np.dtype(np.float64).itemsize / 2**20,
    }
    print("RESULT " + json.dumps(info_out))


def _median(rows, key):
    return statistics.median(r[key] for r in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=80)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="numba threads (1: a shared 2-core machine makes 2-thread timings swing by 10x)",
    )
    ap.add_argument("--spacing", type=float, default=0.25)
    ap.add_argument("--cell", type=float, default=CELL_M)
    ap.add_argument("--quick", action="store_true", help="1 repeat, 10 steps, l0 = 0.5 m")
    ap.add_argument("--json", type=Path, default=HERE / "results_terrain_area.json")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args)
        return
    if args.quick:
        args.steps, args.repeats, args.spacing = 10, 1, 0.5

    with tempfile.TemporaryDirectory(prefix="nadare-bench-area-") as tmp:
        work = Path(tmp)
        shapes = {}
        for case, ext in EXTENTS.items():
            shapes[case] = write_dem(work / f"dem_{case}.tif", ext, args.cell)
            (work / f"{case}.toml").write_text(
                scenario_text(
                    f"area-{case}", work / f"dem_{case}.tif", args.spacing, RELEASE_X, RELEASE_Y
                )
            )
        # warm-up: a tiny DEM around the same release (loads the kernels, small peak)
        write_dem(work / "dem_tiny.tif", (0.0, 150.0, 600.0, 700.0), args.cell)
        (work / "warmup.toml").write_text(
            scenario_text("warmup", work / "dem_tiny.tif", 0.5, RELEASE_X, RELEASE_Y)
        )
        rows: dict[str, list[dict]] = {c: [] for c in EXTENTS}
        env = dict(os.environ, NUMBA_NUM_THREADS=str(args.threads))
        for rep in range(args.repeats):
            for case in EXTENTS:
                cmd = [
                    sys.executable,
                    __file__,
                    "--child",
                    "--case",
                    case,
                    "--work",
                    tmp,
                    "--steps",
                    str(args.steps),
                    "--threads",
                    str(args.threads),
                ]
                done = subprocess.run(cmd, capture_output=True, text=True, env=env)
                lines = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
                if done.returncode != 0 or not lines:
                    sys.stderr.write(done.stdout + done.stderr)
                    raise SystemExit(f"case {case} failed (repeat {rep})")
                r = json.loads(lines[-1][len("RESULT ") :])
                rows[case].append(r)
                print(
                    f"  repeat {rep + 1}/{args.repeats} {case:>2}: "
                    f"median step {r['median_step_ms']:.1f} ms, "
                    f"{r['ms_per_step']:.1f} ms/step, peak RSS {r['peak_rss_mib']:.0f} MiB, "
                    f"{r['particles']['total']} particles",
                    flush=True,
                )

    keys = [
        "ms_per_step",
        "median_step_ms",
        "min_step_ms",
        "cpu_ms_per_step",
        "solver_ms_per_step",
        "peak_rss_mib",
        "rss_growth_mib",
        "build_and_output_s",
    ]
    summary = {}
    for case, rs in rows.items():
        summary[case] = {k: _median(rs, k) for k in keys}
        first = rs[0]
        for k in (
            "particles",
            "steps",
            "time_s",
            "dem_cells",
            "dem_shape",
            "dem_mib",
            "lattice_tables_mib",
            "peak_rasters_mib",
            "status",
        ):
            summary[case][k] = first[k]
        summary[case]["particles_same_in_repeats"] = all(
            r["particles"] == first["particles"] for r in rs
        )
    ratio = {k: summary["4A"][k] / summary["A"][k] for k in keys}
    ratio["dem_cells"] = summary["4A"]["dem_cells"] / summary["A"]["dem_cells"]
    ratio["particles_total"] = (
        summary["4A"]["particles"]["total"] / summary["A"]["particles"]["total"]
    )

    def fmt_p(p):
        return f"{p['total']:,} ({p['fluid']:,} fluid, {p['wall']:,} wall, {p['dummy']:,} dummy)"

    print()
    print(f"{'':28}{'A':>16}{'4A':>16}{'4A/A':>10}")
    table = [
        ("DEM cells", "dem_cells", "{:,.0f}"),
        ("ms per step (wall / steps)", "ms_per_step", "{:.1f}"),
        ("median step (ms)", "median_step_ms", "{:.1f}"),
        ("fastest step (ms)", "min_step_ms", "{:.1f}"),
        ("CPU ms per step", "cpu_ms_per_step", "{:.1f}"),
        ("ms per step (solver)", "solver_ms_per_step", "{:.1f}"),
        ("peak RSS (MiB)", "peak_rss_mib", "{:.0f}"),
        ("RSS growth over warm-up", "rss_growth_mib", "{:.0f}"),
        ("build + outputs (s)", "build_and_output_s", "{:.1f}"),
    ]
    for label, k, f in table:
        a, b = summary["A"][k], summary["4A"][k]
        print(f"{label:28}{f.format(a):>16}{f.format(b):>16}{b / a:>10.3f}")
    for case in EXTENTS:
        print(
            f"particles {case}: {fmt_p(summary[case]['particles'])}; DEM-grid arrays: "
            f"DEM {summary[case]['dem_mib']:.1f} MiB, lattice tables "
            f"{summary[case]['lattice_tables_mib']:.1f} MiB, peak rasters "
            f"{summary[case]['peak_rasters_mib']:.1f} MiB"
        )
    ok = abs(ratio["median_step_ms"] - 1) < 0.15 and abs(ratio["peak_rss_mib"] - 1) < 0.15
    print(
        f"acceptance (|4A/A − 1| < 15 % for the median step time and peak RSS): "
        f"{'met' if ok else 'NOT met'}"
    )

    result = {
        "benchmark": "bench_terrain_area",
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "settings": {
            "steps": args.steps,
            "repeats": args.repeats,
            "threads": args.threads,
            "spacing_m": args.spacing,
            "cell_m": args.cell,
            "extents_m": EXTENTS,
            "release_x_m": RELEASE_X,
            "release_y_m": RELEASE_Y,
            "slope_deg": SLOPE_DEG,
        },
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "loadavg_at_end": os.getloadavg(),
        },
        "summary": summary,
        "ratio_4A_over_A": ratio,
        "acceptance_met": ok,
        "runs": rows,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
