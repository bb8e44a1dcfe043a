"""AvaFrame com1DFA results as nadare reads them (issue 18, docs/avakot.md).

com1DFA (AvaFrame's depth-averaged dense-flow model) writes, for each simulation
``<simName>``, peak rasters ``Outputs/com1DFA/peakFiles/<simName>_<pft|pfv|ppr>.asc`` and,
for the result types and times asked for (``resType``, ``tSteps``), time-step fields
``peakFiles/timeSteps/<simName>_<FT|Vx|Vy|Vz>_t<time>.asc``:

- ``FT``: flow thickness (m), measured normal to the slope (com1DFA's convention);
- ``Vx``, ``Vy``, ``Vz``: the depth-averaged velocity (m/s), a 3D vector tangent to the
  terrain.

:func:`section_hydrograph` turns those fields into the rows of a nadare hydrograph
(``hydrographs/<gate>.csv``, docs/nesting.md) for a plan line across the flow, so that an
inflow section of an MPS child run can be driven by com1DFA's flow. Per sample point of
the line (about half a field cell apart), with n the line's downstream plan normal and
θ the bed's slope:

- the vertical thickness of the column is h_v = FT / cos θ (cos θ = 1/√(1 + |∇z|²) from
  the DEM); the volume flux per unit length of the line is q = h_v (u_x n_x + u_y n_y),
  the depth-averaged velocity being uniform over the column (depth-averaged model);
- a segment's flux is Σ q Δs; its mean depth is the mean FT over its points (dry points
  count as 0, as in nadare's hydrographs); its velocity is the FT-weighted mean of
  u · t, t the bed's unit tangent in the vertical plane normal to the line (pointing
  downstream), and the surface velocity is the same number (a depth-averaged model has
  no profile);
- ``volume_m3`` is the trapezoidal integral of the flux in time from the first row.

The functions here only read files; running com1DFA is :mod:`nadare.nest_avaframe`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nadare.geometry.grid import Raster
from nadare.geometry.terrain import GridSurface, gradient
from nadare.io.gis import read_dem

#: com1DFA's time-step fields that a section hydrograph reads.
SECTION_FIELDS = ("FT", "Vx", "Vy", "Vz")

_STEP = re.compile(r"^(?P<sim>.+)_(?P<field>[A-Za-z]+)_t(?P<t>\d+(?:\.\d+)?)\.(asc|tif)$")


class Com1DFAError(ValueError):
    """com1DFA results that cannot be read as asked; the message names the file."""


@dataclass
class FieldStep:
    """One saved time of a com1DFA simulation: t (s) and its field files by name."""

    time: float
    files: dict[str, Path]


def simulation_names(peak_dir: Path) -> list[str]:
    """The simulations whose peak pressure raster is in ``peak_dir`` (sorted)."""
    return sorted(p.name[: -len("_ppr.asc")] for p in Path(peak_dir).glob("*_ppr.asc"))


def peak_file(peak_dir: Path, simulation: str, result: str) -> Path:
    """``peak_dir``/<simulation>_<result>.asc (or .tif); Com1DFAError if missing."""
    for ext in ("asc", "tif"):
        path = Path(peak_dir) / f"{simulation}_{result}.{ext}"
        if path.is_file():
            return path
    raise Com1DFAError(f"{peak_dir}: no {simulation}_{result}.asc (did com1DFA write {result}?)")


def field_steps(peak_dir: Path, simulation: str) -> list[FieldStep]:
    """The saved times of ``simulation`` in ``peak_dir``/timeSteps that have every one of
    :data:`SECTION_FIELDS`, in time order; Com1DFAError if there are fewer than two."""
    steps: dict[float, dict[str, Path]] = {}
    for path in (Path(peak_dir) / "timeSteps").glob(f"{simulation}_*_t*.*"):
        m = _STEP.match(path.name)
        if m and m["sim"] == simulation and m["field"] in SECTION_FIELDS:
            steps.setdefault(float(m["t"]), {})[m["field"]] = path
    out = [FieldStep(t, f) for t, f in sorted(steps.items()) if len(f) == len(SECTION_FIELDS)]
    if len(out) < 2:
        raise Com1DFAError(
            f"{peak_dir}/timeSteps: fewer than two saved times of {simulation} with "
            f"{', '.join(SECTION_FIELDS)} (run com1DFA with resType including them and tSteps)"
        )
    return out


def _read(path: Path) -> Raster:
    raster = read_dem(path)
    raster.data = np.nan_to_num(raster.data)  # dry (nodata) is no flow
    return raster


def section_points(
    line: np.ndarray, segments: int, spacing: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Sample points of a plan line: (points (m, 2), segment of each, length per point
    Δs (m)), about ``spacing`` apart, a whole number per segment, at the centres of equal
    pieces of the line."""
    line = np.asarray(line, float)
    length = float(np.hypot(*(line[1] - line[0])))
    per = max(int(np.ceil(length / segments / spacing)), 1)
    n = segments * per
    w = (np.arange(n) + 0.5) / n
    return line[0] + np.outer(w, line[1] - line[0]), np.arange(n) // per, length / n


@dataclass
class _Section:
    """A plan line's sample points and the bed under them (see section_hydrograph)."""

    xy: np.ndarray  # (m, 2) sample points
    segment: np.ndarray  # (m,) segment of each point
    ds: float  # line length per point (m)
    normal: np.ndarray  # (2,) downstream plan normal
    cos: np.ndarray  # (m,) cos θ of the bed's slope
    tangent: np.ndarray  # (m, 3) the bed's unit tangent normal to the line, downstream
    bounds: np.ndarray  # (segments + 1,) segment ends along the line (m)

    @classmethod
    def of(cls, line: np.ndarray, segments: int, spacing: float, bed: GridSurface) -> _Section:
        line = np.asarray(line, float)
        d = line[1] - line[0]
        normal = np.array([d[1], -d[0]]) / np.hypot(*d)
        xy, seg, ds = section_points(line, segments, spacing)
        gx, gy = (np.nan_to_num(g) for g in gradient(bed, xy[:, 0], xy[:, 1], 2 * spacing))
        slope_along = gx * normal[0] + gy * normal[1]  # ∂z/∂n: the bed's slope across
        norm = np.sqrt(1.0 + slope_along**2)
        tangent = np.column_stack([normal[0] / norm, normal[1] / norm, slope_along / norm])
        cos = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
        bounds = np.linspace(0.0, float(np.hypot(*d)), segments + 1)
        return cls(xy, seg, ds, normal, cos, tangent, bounds)

    def flux(self, f: dict[str, np.ndarray]) -> np.ndarray:
        """Flux (m³/s) per segment from the fields ``f`` sampled at the points:
        Σ h_v (u · n) Δs, h_v = FT / cos θ."""
        q = (
            np.maximum(f["FT"], 0.0)
            / self.cos
            * (f["Vx"] * self.normal[0] + f["Vy"] * self.normal[1])
        )
        return np.bincount(self.segment, q * self.ds, minlength=self.bounds.size - 1)

    def rows(
        self, t: float, f: dict[str, np.ndarray], flux: np.ndarray, volume: np.ndarray
    ) -> list[dict[str, float]]:
        """The rows at time ``t`` (s) from the sampled fields ``f``, the segments' flux
        (m³/s) and volume so far (m³)."""
        k = self.bounds.size - 1
        seg = self.segment
        ft = np.maximum(f["FT"], 0.0)
        ut = np.einsum("ij,ij->i", np.column_stack([f["Vx"], f["Vy"], f["Vz"]]), self.tangent)
        weight = np.bincount(seg, ft, minlength=k)
        with np.errstate(invalid="ignore", divide="ignore"):
            velocity = np.nan_to_num(np.bincount(seg, ft * ut, minlength=k) / weight)
        depth_max = np.zeros(k)
        np.maximum.at(depth_max, seg, ft)
        wet = np.bincount(seg, (ft > 0).astype(float), minlength=k)
        count = np.bincount(seg, minlength=k).astype(float)
        return [
            {
                "t_s": t,
                "segment": j,
                "from_m": self.bounds[j],
                "to_m": self.bounds[j + 1],
                "flux_m3_s": float(flux[j]),
                "volume_m3": float(volume[j]),
                "mean_depth_m": float(weight[j] / count[j]),
                "max_depth_m": float(depth_max[j]),
                "velocity_m_s": float(velocity[j]),
                "surface_velocity_m_s": float(velocity[j]),
                "particles": int(wet[j]),
            }
            for j in range(k)
        ]


def section_hydrographs(
    steps: list[FieldStep], dem_path: Path, lines: dict[str, tuple[np.ndarray, int]]
) -> dict[str, list[dict[str, float]]]:
    """Rows of nadare's hydrograph format (HYDROGRAPH_COLUMNS, one per saved time and
    segment) of the flow through each plan line (name -> ([[x, y], [x, y]], segments);
    downstream = the right of start → end, as for gates), from com1DFA's fields (module
    docstring). Each saved time's fields are read once for all the lines."""
    cell = min(_read(steps[0].files["FT"]).cell_size)
    dem = read_dem(dem_path)
    bed = GridSurface(*dem.grid())
    sections = {n: _Section.of(line, k, 0.5 * cell, bed) for n, (line, k) in lines.items()}
    out: dict[str, list] = {n: [] for n in lines}
    volume = {n: np.zeros(sec.bounds.size - 1) for n, sec in sections.items()}
    last = {n: np.zeros(sec.bounds.size - 1) for n, sec in sections.items()}  # flux
    t_last = steps[0].time
    for step in steps:
        fields = {name: _read(path) for name, path in step.files.items()}
        for name, sec in sections.items():
            f = {
                k: np.nan_to_num(r.value_at(sec.xy[:, 0], sec.xy[:, 1])) for k, r in fields.items()
            }
            flux = sec.flux(f)
            volume[name] += 0.5 * (flux + last[name]) * (step.time - t_last)  # trapezoid
            out[name] += sec.rows(step.time, f, flux, volume[name])
            last[name] = flux
        t_last = step.time
    return out


def section_hydrograph(
    steps: list[FieldStep], dem_path: Path, line: np.ndarray, segments: int
) -> list[dict[str, float]]:
    """:func:`section_hydrographs` of one line."""
    return section_hydrographs(steps, dem_path, {"line": (line, segments)})["line"]


def line_volume(rows: list[dict[str, float]]) -> tuple[np.ndarray, np.ndarray]:
    """(times (s), volume through the whole line so far (m³)) of hydrograph ``rows``."""
    times = sorted({r["t_s"] for r in rows})
    total = {t: 0.0 for t in times}
    for r in rows:
        total[r["t_s"]] += r["volume_m3"]
    return np.array(times), np.array([total[t] for t in times])
