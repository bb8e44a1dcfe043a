"""The short runs of the behaviour-regression test, in one place.

``scripts/make_regression_data.py`` runs every case below and stores its outputs in
``tests/data/regression/<case>/``; ``tests/test_regression.py`` runs the same cases again
and compares. A case is one built-in scenario, or one variant of a built-in comparison
(case name ``<scenario>-<variant>``, the variant's own scenario name), with the overrides
of :func:`overrides`: a short ``numerics.end_time_s`` (tens of steps, ≤ ~10 s on one
thread), no figures, and a timeseries / gates / structures row every step.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from helpers import EXTERNAL_DATA
from nadare.runner import run
from nadare.scenario.load import builtin_names, load_scenario
from nadare.scenario.schema import Scenario
from nadare.variants import expand

DATA = Path(__file__).resolve().parent / "data" / "regression"

#: Every case: no figures (time, not physics) and a table row per step
#: (``timeseries_interval_s = 0``; gates.csv and structures.csv follow the same interval).
COMMON = ("output.figures=false", "output.timeseries_interval_s=0")

#: piles-42deg's gate is 28 m down the slope, which the flow does not reach in a short run;
#: in these cases it is moved to x = 10.14 m, 5 mm ahead of the release's frontmost
#: particles (x = 10.135 m at t = 0), so that gates.csv counts particles that cross it.
#: A gate is a diagnostic: the flow is the same.
PILES_GATE = ("gates.0.line_m=[[10.14, 0.0], [10.14, 3.0]]",)


@dataclass(frozen=True)
class Case:
    scenario: str  # built-in name
    variant: str | None  # variant name of a comparison, None for a single scenario
    end_time_s: float
    extra: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.scenario if self.variant is None else f"{self.scenario}-{self.variant}"


#: The cases; their steps and run times: the table in scripts/make_regression_data.py.
CASES: dict[str, Case] = {
    c.name: c
    for c in (
        Case("dambreak-2d", None, 0.05),
        Case("dambreak-3d", None, 0.02),
        Case("hydrostatic-2d", None, 0.02),
        Case("piles-42deg", "w0.50", 0.3, PILES_GATE),
        Case("piles-42deg", "w0.75", 0.3, PILES_GATE),
        Case("piles-42deg", "none", 0.3, PILES_GATE),
        Case("gully-terrain", "full", 0.4),
        Case("gully-terrain", "bingham", 0.4),
    )
}

#: The tables compared column by column (those a run writes; gates / structures: terrain
#: runs with gates / structures).
TABLES = ("timeseries.csv", "gates.csv", "structures.csv")

#: Columns left out of the comparison: timings and wall-clock. At the commit the data was
#: made from, no table has one (timeseries.csv: TIMESERIES_COLUMNS + the path columns,
#: all simulated quantities); a wall-clock column added later is named here.
EXCLUDED_COLUMNS: frozenset[str] = frozenset()

#: run.json entries compared (dotted paths; a prefix takes every entry under it). Left
#: out: version, hash, dates, reason text, wall and per-phase timings, threads, machine,
#: the settings echoed from the scenario, warnings (text; unconverged_steps is compared),
#: and the raster file names under "terrain".
PHYSICS = (
    "status",
    "steps",
    "time_s",
    "particles",
    "erosion.eroded_total",
    "erosion.deposited_total",
    "erosion.entrained_volume",
    "stop.stopped",
    "stop.time_s",
    "stop.peak_kinetic_energy",
    "pressure_solver",
    "viscous_solver.mean_iterations",
    "projection.mean_sweeps",
    "collisions",
    "viscosity_capped_particle_steps",
    "interior_density_ratio",
    "terrain",
)


def overrides(case: Case) -> list[str]:
    return [f"numerics.end_time_s={case.end_time_s!r}", *COMMON, *case.extra]


def scenario(case: Case) -> Scenario:
    """The case's scenario: the built-in with the overrides, then its variant's."""
    base = load_scenario(case.scenario, overrides(case))
    if case.variant is None:
        return base
    return dict(expand(base))[case.variant]


def run_case(case: Case, out: Path) -> Path:
    """The short run, in this process on one thread (so that it is reproducible to the
    last bit on one machine)."""
    return run(scenario(case), out, None, threads=1, quiet=True, progress=False)


def builtin_case_names() -> list[str]:
    """The case names that the built-in scenarios call for: a scenario, or each variant.

    A nested built-in ([nest], piles-42deg-zoom) has none: a short run of it would first
    run its parent, a built-in with cases of its own, and its boundaries are checked by
    tests/test_inflow.py and test_hydrographs.py; test_builtin_scenarios.py runs it, fed,
    end to end."""
    names = []
    for name in builtin_names():
        if name in EXTERNAL_DATA:
            continue
        s = load_scenario(name)
        if s.nest is not None:
            continue
        names += [f"{name}-{v}" for v, _ in expand(s)] if s.variants else [name]
    return sorted(names)


def _flatten(data: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out |= _flatten(v, key + ".")
        else:
            out[key] = v
    return out


#: run.json entries under "terrain" that describe the geometry, not what the flow did
#: (the path's length, written since the [nest] map of issue 17), or name files (the
#: AvaFrame-style peakFiles/ of issue 18, whose names carry the scenario hash): not
#: compared.
GEOMETRY_ENTRIES = ("terrain.path.", "terrain.peak_files")


def physics(run_json: dict) -> dict:
    """The PHYSICS entries of a run.json, flat (dotted keys)."""
    flat = _flatten(run_json)
    return {
        k: v
        for k, v in sorted(flat.items())
        if any(k == p or k.startswith(p + ".") for p in PHYSICS)
        and not k.endswith(".file")
        and not k.startswith(GEOMETRY_ENTRIES)
    }


def read_physics(directory: Path) -> dict:
    return physics(json.loads((Path(directory) / "run.json").read_text()))


def same_value(a, b, rtol: float, atol: float) -> bool:
    """Exact for counts, flags and text; floats to rtol / atol, NaN equal to NaN."""
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, int | float):
        return a == b and type(a) is type(b)
    if not isinstance(b, int | float):
        return False
    if isinstance(a, int) and isinstance(b, int):
        return a == b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= atol + rtol * abs(b)
