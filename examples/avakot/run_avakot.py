"""avaKot end to end: check the inputs, run the coarse case, check and summarise the outputs.

The avaKot data (AvaFrame example, EUPL-1.2) are not in the repository; they are read from
``../shared/terrain/avaKot`` next to the repository root. Without them this script says so
and exits with status 0.

    python examples/avakot/run_avakot.py                 # inputs check + coarse run + checks
    python examples/avakot/run_avakot.py --check-only    # inputs only (no run)
    python examples/avakot/run_avakot.py --out results/avakot --threads 2
    python examples/avakot/run_avakot.py --full-release --set numerics.spacing_m=1.0 \\
        --set numerics.end_time_s=1.0                    # the real REL/relKot.shp instead
    python examples/avakot/run_avakot.py --check-outputs results/avakot   # no run
    python examples/avakot/run_avakot.py --figures       # also draw docs/figures/avakot_*.png

The inputs check builds, without running, (1) the real release shapefile on the cropped
DEM (CRS taken from the shapefiles, particle count and volume against the shapefile's
area × thickness) and (2) a scenario whose crop reaches the dam (DAM/dam.shp, PolyLineZ):
the dam raises the bed by the crest height it should. The output checks open the rasters
with rasterio and compare their grid and CRS with the DEM crop's, and read
timeseries.csv's path columns. See docs/terrain_avakot.md.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
import tomllib
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parent
REPO = EXAMPLE.parents[1]
AVAKOT = (REPO / ".." / "shared" / "terrain" / "avaKot").resolve()
INPUTS = AVAKOT / "Inputs"
SCENARIO = EXAMPLE / "avakot.toml"
EPSG = 31287
#: crop reaching the dam (EPSG:31287): release, entrainment, the path down to below the dam
DAM_CROP = [177700.0, 376590.0, 178560.0, 378100.0]


def _absolute(data: dict) -> dict:
    """The scenario's file paths made absolute (relative to avakot.toml)."""

    def fix(v: str) -> str:
        p = Path(v)
        return str(p if p.is_absolute() else (EXAMPLE / p).resolve())

    data["domain"]["surface"]["path"] = fix(data["domain"]["surface"]["path"])
    for r in data.get("release", []):
        if "file" in r:
            r["file"] = fix(r["file"])
    for st in data.get("structures", []):
        if "file" in st:
            st["file"] = fix(st["file"])
    if "erodible" in data and "file" in data["erodible"]:
        data["erodible"]["file"] = fix(data["erodible"]["file"])
    if "path_file" in data.get("output", {}):
        data["output"]["path_file"] = fix(data["output"]["path_file"])
    return data


def scenario_data(full_release: bool = False) -> dict:
    data = _absolute(tomllib.loads(SCENARIO.read_text()))
    if full_release:
        data["name"] = "avakot-full-release"
        data["description"] = "avaKot with the real release shapefile REL/relKot.shp"
        data["release"] = [{"kind": "layer", "file": str(INPUTS / "REL" / "relKot.shp")}]
        crop = data["domain"]["surface"]["crop_m"]
        crop[1] = min(crop[1], 376590.0)  # the whole release polygon (y from 376625 m)
    return data


def _scenario(data: dict, overrides: list[str] | None = None):
    import tomli_w

    from nadare.scenario.build import resolve
    from nadare.scenario.load import load_scenario

    tmp = Path(_tmpdir()) / f"{data['name']}.toml"
    tmp.write_text(tomli_w.dumps(data))
    return resolve(load_scenario(tmp, overrides or [])), tmp


_TMP: list = []


def _tmpdir() -> str:
    import tempfile

    if not _TMP:
        _TMP.append(tempfile.TemporaryDirectory(prefix="avakot-"))
    return _TMP[0].name


# -- inputs --------------------------------------------------------------------------------
def check_inputs(spacing: float) -> dict:
    """Build (not run) the real release shapefile and a dam scenario; report what loads."""
    import numpy as np

    from nadare.io.gis import read_dem, read_features
    from nadare.scenario.build import build_geometry

    out: dict = {}
    dem = read_dem(INPUTS / "avaKot.asc")
    out["dem"] = {
        "shape": list(dem.data.shape),
        "cell_m": list(dem.cell_size),
        "crs": None if dem.crs is None else str(dem.crs),
        "nodata_fraction": float(np.mean(~np.isfinite(dem.data))),
    }
    rel, rel_crs = read_features(INPUTS / "REL" / "relKot.shp")
    area = sum(f.geometry.area for f in rel)
    thick = float(rel[0].attributes["thickness"])
    out["release_file"] = {
        "crs_epsg": rel_crs.to_epsg(),
        "area_m2": area,
        "thickness_m": thick,
        "volume_m3_plan": area * thick,
    }

    # (1) the real release shapefile, geometry only
    data = scenario_data(full_release=True)
    s, _ = _scenario(data, [f"numerics.spacing_m={spacing}"])
    t0 = time.perf_counter()
    geo = build_geometry(s)
    walls = geo.terrain.walls
    n_walls = int(walls.particles_of(walls.needed(geo.fluid)).id.size)
    out["full_release"] = {
        "spacing_m": spacing,
        "fluid": int(geo.fluid.shape[0]),
        "terrain_wall_and_dummy": n_walls,
        "erodible": int(geo.wall.shape[0]),
        "fluid_volume_m3": float(geo.fluid.shape[0] * spacing**3),
        "run_crs": str(geo.terrain.crs),
        "warnings": geo.terrain.warnings,
        "build_s": time.perf_counter() - t0,
    }
    del geo, walls

    # (2) a crop that reaches the dam, with the dam file (coarse l0: geometry only)
    data = scenario_data(full_release=True)
    data["name"] = "avakot-dam-check"
    data["domain"]["surface"]["crop_m"] = DAM_CROP
    data["structures"] = [{"kind": "dam", "name": "dam", "file": str(INPUTS / "DAM" / "dam.shp")}]
    s, _ = _scenario(data, ["numerics.spacing_m=2.0"])
    geo = build_geometry(s)
    feats, _ = read_features(INPUTS / "DAM" / "dam.shp")
    crest = np.asarray(feats[0].geometry.coords, float)
    surf = geo.terrain.surface
    base = surf.base if hasattr(surf, "base") else None
    bed = surf.height(crest[:, 0], crest[:, 1])
    ground = base.height(crest[:, 0], crest[:, 1]) if base is not None else bed
    out["dam"] = {
        "crest_points": int(crest.shape[0]),
        "slope_deg": float(feats[0].attributes.get("slope")),
        "crest_z_m": [float(crest[:, 2].min()), float(crest[:, 2].max())],
        "crest_height_above_ground_m": [
            float(np.nanmin(crest[:, 2] - ground)),
            float(np.nanmax(crest[:, 2] - ground)),
        ],
        "bed_minus_crest_at_crest_m": float(np.nanmax(np.abs(bed - crest[:, 2]))),
        "structure_outlines": len(geo.terrain.structure_outlines),
        "warnings": geo.terrain.warnings,
    }
    return out


# -- outputs -------------------------------------------------------------------------------
def _raster_files(results: Path) -> dict[str, Path]:
    """The peak rasters as run.json names them: written in the DEM's format, so an .asc DEM
    gives rasters/*.asc (+ .prj), a GeoTIFF DEM rasters/*.tif."""
    info = json.loads((results / "run.json").read_text()).get("terrain", {})
    return {
        n: results / info.get(n, {}).get("file", f"rasters/{n}.tif")
        for n in ("pft", "pfv", "ppr", "deposit")
    }


def check_outputs(results: Path, crop) -> dict:
    """Open the rasters and compare their grid and CRS with the DEM crop's; read the rest."""
    import numpy as np
    import rasterio
    from rasterio.windows import Window, from_bounds

    from nadare.io.gis import read_dem

    dem = read_dem(INPUTS / "avaKot.asc", tuple(crop))
    # the crop computed independently: whole cells of the .asc covering crop_m
    with rasterio.open(INPUTS / "avaKot.asc") as src:
        w = from_bounds(*crop, transform=src.transform)
        c0, r0 = int(np.floor(w.col_off + 1e-6)), int(np.floor(w.row_off + 1e-6))
        c1 = int(np.ceil(w.col_off + w.width - 1e-6))
        r1 = int(np.ceil(w.row_off + w.height - 1e-6))
        win = Window(c0, r0, c1 - c0, r1 - r0)
        own_transform, own_shape = src.window_transform(win), (r1 - r0, c1 - c0)
        asc_crs = src.crs
    report: dict = {"asc_crs": None if asc_crs is None else str(asc_crs), "rasters": {}}
    problems = []
    files = _raster_files(results)
    for name in ("pft", "pfv", "ppr", "deposit"):
        path = files[name]
        if not path.exists():
            problems.append(f"missing {path}")
            continue
        with rasterio.open(path) as r:
            data = r.read(1, masked=True)
            same_t = r.transform.almost_equals(dem.transform, precision=1e-6)
            own_t = r.transform.almost_equals(own_transform, precision=1e-6)
            epsg = r.crs.to_epsg() if r.crs else None
            report["rasters"][name] = {
                "file": str(path.relative_to(results)),
                "driver": r.driver,
                "shape": [r.height, r.width],
                "transform_equals_read_dem_crop": same_t,
                "transform_equals_asc_window": own_t,
                "shape_equals_crop": (r.height, r.width) == dem.data.shape == own_shape,
                "crs_epsg": epsg,
                "nodata": r.nodata,
                "max": float(data.max()) if data.count() else 0.0,
                "cells_above_0": int((data > 0).sum()),
            }
            if not (same_t and own_t and epsg == EPSG):
                problems.append(f"{name}.tif: transform/CRS differ from the DEM crop")
    figs = sorted(p.name for p in (results / "figures").glob("map_*.png"))
    report["maps"] = figs
    ext = results / "extent.geojson"
    if ext.exists():
        gj = json.loads(ext.read_text())
        report["extent"] = {
            "features": len(gj["features"]),
            "t_s": [f["properties"].get("t_s") for f in gj["features"]],
            "crs": gj.get("crs"),
        }
    else:
        problems.append("missing extent.geojson")
    with open(results / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    cols = list(rows[0].keys()) if rows else []
    for c in ("front_s", "front_speed", "travel_angle_deg"):
        if c not in cols:
            problems.append(f"timeseries.csv has no {c}")
    run = json.loads((results / "run.json").read_text())
    report["run"] = {k: run[k] for k in ("status", "reason", "time_s", "steps", "wall_time_s")}
    report["run"]["particles"] = run["particles"]
    report["problems"] = problems
    return report


def describe(results: Path) -> dict:
    """What the flow did: front along the path, speeds, where the mass went (thalweg)."""
    import numpy as np
    import rasterio
    import shapely

    from nadare.io.gis import read_features

    with open(results / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    fs = np.array([float(r["front_s"]) for r in rows])
    vmax = np.array([float(r["max_speed"]) for r in rows])
    ang = np.array([float(r["travel_angle_deg"]) for r in rows])
    picks = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0]
    table = []
    for tp in picks:
        if tp > t[-1] + 1e-9:
            break
        k = int(np.argmin(np.abs(t - tp)))
        table.append(
            {
                "t_s": float(t[k]),
                "front_s_m": float(fs[k]),
                "front_advance_m": float(fs[k] - fs[0]),
                "max_speed_m_s": float(vmax[k]),
                "travel_angle_deg": float(ang[k]),
            }
        )
    # mean front speed over the last second
    k1 = int(np.argmin(np.abs(t - max(t[-1] - 1.0, 0.0))))
    front_speed = float((fs[-1] - fs[k1]) / max(t[-1] - t[k1], 1e-9))
    path, _ = read_features(INPUTS / "LINES" / "path_aimec.shp")
    line = path[0].geometry
    out = {"timeline": table, "front_speed_last_s_m_s": front_speed}
    for name in ("pft", "deposit"):
        with rasterio.open(_raster_files(results)[name]) as r:
            d = r.read(1, masked=True).filled(0.0)
            rows_, cols_ = np.nonzero(d > 0)
            xs, ys = rasterio.transform.xy(r.transform, rows_, cols_)
            xs, ys = np.asarray(xs), np.asarray(ys)
            w = d[rows_, cols_]
            dist = shapely.distance(shapely.points(xs, ys), line)
            out[name] = {
                "cells": int(w.size),
                "mean_distance_to_path_m": float(np.average(dist, weights=w)),
                "max_m": float(w.max()),
                "y_range_m": [float(ys.min()), float(ys.max())],
            }
    return out


def doc_figures(results: Path, crop, tag: str) -> list[Path]:
    """Maps for docs/terrain_avakot.md: an overview of the whole path and the run's peak
    fields with the inputs drawn on them (nadare.analysis.maps.plot_map)."""
    import numpy as np
    import rasterio
    import rasterio.windows
    import shapely
    from rasterio.crs import CRS
    from shapely.geometry import box, shape

    from nadare.analysis.maps import plot_map
    from nadare.io.gis import read_dem, read_features, with_crs

    dest = REPO / "docs" / "figures"
    dest.mkdir(parents=True, exist_ok=True)
    feats = {
        k: read_features(INPUTS / f)[0]
        for k, f in {
            "rel": "REL/relKot.shp",
            "ent": "ENT/entKot.shp",
            "dam": "DAM/dam.shp",
            "path": "LINES/path_aimec.shp",
        }.items()
    }
    rel = feats["rel"][0].geometry
    ent = feats["ent"][0].geometry
    dam = shapely.force_2d(feats["dam"][0].geometry)
    path = shapely.force_2d(feats["path"][0].geometry)
    scenario = json.loads((results / "run.json").read_text())
    written = []

    run_crs = CRS.from_epsg(EPSG)  # the .asc has no .prj: the shapefiles' CRS
    if tag == "coarse":
        full = with_crs(
            read_dem(INPUTS / "avaKot.asc", (177300.0, 376400.0, 178900.0, 378700.0)), run_crs
        )
        written.append(
            plot_map(
                dest / "avakot_overview.png",
                full,
                None,
                "avaKot: inputs and the crop of the coarse run (examples/avakot/avakot.toml)",
                "",
                outlines=[
                    (rel, "white", "release REL/relKot.shp"),
                    (ent, "cyan", "entrainment ENT/entKot.shp"),
                    (box(*crop), "red", "crop_m of the coarse run"),
                ],
                lines=[
                    (path, "yellow", "path LINES/path_aimec.shp"),
                    (dam, "black", "dam DAM/dam.shp (crest)"),
                ],
            )
        )

    # coarse run: the crop's lower part (the flow, the entrainment area, the gully head)
    view = tuple(crop) if tag == "full" else (crop[0], crop[1], crop[2], crop[1] + 220.0)
    dem = with_crs(read_dem(INPUTS / "avaKot.asc", view), run_crs)
    files = _raster_files(results)
    extents = []
    ext = results / "extent.geojson"
    if ext.exists():
        for i, f in enumerate(json.loads(ext.read_text())["features"]):
            extents.append(
                (
                    shape(f["geometry"]).boundary,
                    f"C{i % 10}",
                    f"extent t = {f['properties']['t_s']:g} s",
                )
            )
    run_release = None
    toml_release = tomllib.loads((results / "scenario.toml").read_text())["release"][0]
    if "coordinates_m" in toml_release:
        run_release = shapely.Polygon(toml_release["coordinates_m"])
    for name, label, levels in (
        ("pfv", "peak flow velocity (m/s)", [1.0, 5.0, 10.0, 15.0, 20.0]),
        ("pft", "peak flow thickness (m)", [0.1, 0.5, 1.0, 1.5, 2.0]),
    ):
        with rasterio.open(files[name]) as r:
            win = rasterio.windows.from_bounds(*dem.bounds, transform=r.transform)
            data = r.read(1, window=win.round_offsets().round_lengths(), masked=True)
            data = data.filled(np.nan).astype(float)
        data = np.where(data > 0, data, np.nan)
        outl = [(rel, "white", "release (shapefile)"), (ent, "cyan", "entrainment ENT")]
        if run_release is not None:
            outl.append((run_release, "magenta", "release of this run"))
        written.append(
            plot_map(
                dest / f"avakot_{tag}_{name}.png",
                dem,
                data,
                f"{scenario['scenario']}: {label}, t = 0–{scenario['time_s']:g} s",
                label,
                levels=levels,
                outlines=outl,
                lines=[(path, "yellow", "path (thalweg)")] + extents,
            )
        )
    return written


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / "results" / "avakot")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument(
        "--full-release",
        action="store_true",
        help="release = the real REL/relKot.shp (crop extended to hold it)",
    )
    ap.add_argument("--check-only", action="store_true", help="inputs check only, no run")
    ap.add_argument("--skip-inputs", action="store_true", help="no inputs check")
    ap.add_argument(
        "--check-outputs",
        type=Path,
        default=None,
        metavar="RESULTS",
        help="check an existing results directory, no run",
    )
    ap.add_argument("--inputs-spacing", type=float, default=0.5)
    ap.add_argument(
        "--figures",
        action="store_true",
        help="draw the maps of docs/terrain_avakot.md (docs/figures/avakot_*.png)",
    )
    args = ap.parse_args()

    if not INPUTS.is_dir():
        print(
            f"avaKot data not found at {AVAKOT} (expected ../shared/terrain/avaKot next to "
            "the repository); nothing to do."
        )
        return 0

    report: dict = {}
    if not args.skip_inputs and args.check_outputs is None:
        print("checking inputs (real release shapefile, dam) …", flush=True)
        report["inputs"] = check_inputs(args.inputs_spacing)
        print(json.dumps(report["inputs"], indent=2))
    if args.check_only:
        return 0

    data = scenario_data(args.full_release)
    _, toml_path = _scenario(data, args.overrides)  # validates before anything runs
    results = args.check_outputs
    if results is None:
        from nadare.runner import run

        t0 = time.perf_counter()
        results = run(
            toml_path,
            out=args.out,
            overrides=args.overrides,
            threads=args.threads,
            quiet=False,
            progress=False,
        )
        report["elapsed_s"] = time.perf_counter() - t0
    results = Path(results)
    crop = tomllib.loads((results / "scenario.toml").read_text())["domain"]["surface"]["crop_m"]
    report["outputs"] = check_outputs(results, crop)
    report["flow"] = describe(results)
    print(json.dumps({k: report[k] for k in report if k != "inputs"}, indent=2))
    (results / "avakot_report.json").write_text(json.dumps(report, indent=2))
    if args.figures:
        tag = "full" if args.full_release else "coarse"
        for png in doc_figures(results, crop, tag):
            print(f"wrote {png}")
    problems = report["outputs"]["problems"]
    if problems:
        print("PROBLEMS: " + "; ".join(problems))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
