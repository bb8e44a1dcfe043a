"""A scenario from an AvaFrame avalanche directory (``nadare run AVADIR``,
``nadare import AVADIR``).

The inputs are found by :func:`nadare.io.avaframe.find_inputs`; this module chooses
what AvaFrame leaves to its configuration and nadare needs (docs/avaframe.md):

- the model: ``bingham-dilatant`` with the snow defaults of SPEC §2 and
  ν_wall = 6.25 × 10⁻² m²/s, the value the shipped snow scenarios use;
- the spacing l0: the thinnest release thickness over k layers, k as large as keeps
  the release at or under :data:`FLUID_BUDGET` particles (1 ≤ k ≤ :data:`MAX_LAYERS`);
- the end: AvaFrame com1DFA's defaults, tEnd = 400 s and the stop at 1 % of the peak
  kinetic energy (its ``stopCrit``);
- the entrainment area as the erodible cover with its ``thickness`` attribute, with
  erosion and deposition on (AvaFrame's simType "ent");
- several release shapefiles as variants, one per file (AvaFrame runs one simulation
  per release scenario).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from nadare.io.avaframe import AvalancheDirectoryError, AvalancheInputs, find_inputs
from nadare.io.gis import GisError, Raster, read_dem, read_features, release_thickness
from nadare.scenario.build import SNOW_WALL_VISCOSITY

#: At most this many fluid particles in the release when the spacing is chosen.
FLUID_BUDGET = 100_000
#: At most this many particle layers across the thinnest release.
MAX_LAYERS = 4
#: AvaFrame com1DFA's default end time (s) and stop criterion (fraction of the peak
#: kinetic energy) — com1DFACfg.ini ``tEnd``, ``stopCrit``.
END_TIME_S = 400.0
STOP_FRACTION = 0.01


class AvalancheImport:
    """The scenario data (a TOML table as a dict) made from an avalanche directory, and
    the lines that say what was chosen and what was not used."""

    def __init__(self, inputs: AvalancheInputs, data: dict[str, Any], chosen: list[str]):
        self.inputs = inputs
        self.data = data
        self.chosen = chosen

    @property
    def warnings(self) -> list[str]:
        return list(self.inputs.warnings)


def _release(path: Path, dem: Raster) -> tuple[float, float]:
    """(volume m³, thinnest thickness m) of a release shapefile: each polygon's area on
    the terrain (plan area / cos slope, per DEM cell) times its thickness normal to the
    slope — as AvaFrame counts a release's volume."""
    try:
        features, _ = read_features(path)
        pairs = release_thickness(features, None, source=str(path))
    except GisError as exc:
        raise AvalancheDirectoryError(str(exc)) from None
    x, y, stretch, cell_area = _surface_cells(dem)
    volume = 0.0
    for poly, thickness in pairs:
        inside = shapely.contains_xy(poly, x, y) & np.isfinite(stretch)
        on_terrain = float(np.sum(stretch[inside])) * cell_area
        # a polygon smaller than a cell holds no cell centre: its plan area then
        volume += thickness * (on_terrain if inside.any() else poly.area)
    return volume, min(t for _, t in pairs)


def _surface_cells(dem: Raster) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """DEM cell centres (x, y), each cell's surface area / plan area (NaN on nodata) and
    the plan area of a cell (m²)."""
    t = dem.transform
    rows, cols = dem.shape
    dx, dy = abs(t.a), abs(t.e)
    x = t.c + (np.arange(cols) + 0.5) * t.a
    y = t.f + (np.arange(rows) + 0.5) * t.e
    gy, gx = np.gradient(np.asarray(dem.data, float), dy, dx)
    stretch = np.sqrt(1.0 + gx**2 + gy**2)
    xx, yy = np.meshgrid(x, y)
    return xx, yy, stretch, dx * dy


def _cover_thickness(path: Path) -> float | None:
    """The entrainment thickness (m) when every polygon carries the same one."""
    try:
        features, _ = read_features(path)
    except GisError as exc:
        raise AvalancheDirectoryError(str(exc)) from None
    try:
        values = {t for _, t in release_thickness(features, None, source=str(path))}
    except GisError:
        return None
    return values.pop() if len(values) == 1 else None


def choose_spacing(volume_m3: float, thickness_m: float) -> tuple[float, int]:
    """(l0 m, layers k): l0 = thickness / k with the largest k ≤ MAX_LAYERS whose
    particle count volume / l0³ stays within FLUID_BUDGET (k ≥ 1 whatever the count)."""
    budget = (max(volume_m3, 0.0) / FLUID_BUDGET) ** (1.0 / 3.0)
    k = 1 if budget <= 0 else int(math.floor(thickness_m / budget))
    k = min(max(k, 1), MAX_LAYERS) if budget > 0 else MAX_LAYERS
    return float(f"{thickness_m / k:.4g}"), k


def avalanche_scenario(root: str | Path) -> AvalancheImport:
    """The scenario of the avalanche directory ``root`` (paths absolute), what was chosen,
    and warnings for the inputs not used. Raises :class:`AvalancheDirectoryError`."""
    inputs = find_inputs(root)
    try:
        dem = read_dem(inputs.dem)
    except GisError as exc:
        raise AvalancheDirectoryError(str(exc)) from None
    volume, thinnest = _release(inputs.releases[0], dem)
    l0, layers = choose_spacing(volume, thinnest)
    fluid = volume / l0**3
    chosen = [
        f"release {inputs.releases[0].name}: {volume:,.0f} m³ (area on the DEM × thickness), "
        f"thinnest {thinnest:g} m",
        f"spacing l0 = {l0:g} m: {layers} particle layer(s) across {thinnest:g} m, "
        f"~{fluid:,.0f} fluid particles (at most {FLUID_BUDGET:,} when l0 is chosen; "
        "--set numerics.spacing_m=... to change)",
        f"end: {END_TIME_S:g} s, or when the kinetic energy falls below "
        f"{STOP_FRACTION:g} of its peak (AvaFrame com1DFA's tEnd and stopCrit)",
        f"model: bingham-dilatant snow (SPEC §2 defaults), ν_wall = {SNOW_WALL_VISCOSITY} m²/s",
    ]
    data: dict[str, Any] = {
        "name": _safe_name(inputs.name),
        "description": f"AvaFrame avalanche directory {inputs.root}",
        "dimension": 3,
        "material": {
            "rheology": "bingham-dilatant",
            "wall_viscosity_m2_s": SNOW_WALL_VISCOSITY,
        },
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(inputs.dem)}},
        "release": [
            {"kind": "layer", "file": str(inputs.releases[0]), "thickness_attribute": "thickness"}
        ],
        "numerics": {"spacing_m": l0, "end_time_s": END_TIME_S, "max_dt_s": 0.01},
        "stop": {"kinetic_energy_fraction": STOP_FRACTION, "not_before_s": 1.0},
        "output": {
            "snapshot_interval_s": 5.0,
            "timeseries_interval_s": 0.1,
            "checkpoint_interval_s": 20.0,
        },
    }
    if inputs.entrainment is not None:
        cover: dict[str, Any] = {"file": str(inputs.entrainment)}
        thickness = _cover_thickness(inputs.entrainment)
        if thickness is not None:
            cover["thickness_m"] = thickness
        data["erodible"] = cover
        data["erosion"] = {"erosion": True, "deposition": True}
        shown = f"{thickness:g} m" if thickness is not None else "its polygons' thickness"
        chosen.append(f"entrainment {inputs.entrainment.name}: erodible cover, {shown}")
    if inputs.dams:
        data["structures"] = [
            {"kind": "dam", "name": _safe_name(p.stem), "file": str(p)} for p in inputs.dams
        ]
        chosen.append("dams: " + ", ".join(p.name for p in inputs.dams))
    if inputs.path_line is not None:
        data["output"]["path_file"] = str(inputs.path_line)
        chosen.append(f"path: {inputs.path_line.name}")
    if len(inputs.releases) > 1:
        data["variants"] = [
            {
                "name": _safe_name(p.stem),
                "set": [f"release.0.file={_toml_string(str(p))}"],
                "description": f"release {p.name}",
            }
            for p in inputs.releases
        ]
        chosen.append(
            "release scenarios run as variants: " + ", ".join(p.name for p in inputs.releases)
        )
    data["imported"] = {"avalanche_directory": str(inputs.root), "warnings": inputs.warnings}
    return AvalancheImport(inputs, data, chosen)


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string (for a ``--set``-style override)."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'


def _safe_name(text: str) -> str:
    """A scenario / structure / variant name made of the characters names allow."""
    out = "".join(c if c.isalnum() or c in "-_." else "-" for c in text).strip("-.")
    return out or "avalanche"


def default_results(avalanche_directory: str | Path) -> Path:
    """Where a run of an avalanche directory writes: ``Outputs/nadare`` in it, beside
    AvaFrame's ``Outputs/com1DFA`` (so AIMEC finds ``Outputs/nadare/peakFiles``)."""
    return Path(avalanche_directory) / "Outputs" / "nadare"
