"""What a results directory holds and what it says about its run.

``load_run`` reads run.json, scenario.toml and the CSV tables into a ``RunData``,
tolerantly: a missing or unreadable file is noted in ``RunData.problems``, never raised.
``key_numbers``, ``mass_balance``, ``deposit_upstream``, ``gate_names``, ``structure_names``
and ``runout_column`` pick a run's key numbers out of it; ``report_warnings`` lists what an
engineer must know before trusting the run. Nothing here draws or writes a report.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nadare.analysis.report.document import fmt, fmt_count
from nadare.io.results import read_run_status
from nadare.io.tables import read_table

COLLISION_LIMIT = 0.05  # collisions per particle-step above which a run is flagged
DENSITY_DRIFT_LIMIT = 0.05  # |interior density ratio drift| above which a run is flagged
DEPOSITED_KIND = 5  # nadare.state.Kind.DEPOSITED


# --------------------------------------------------------------------------- reading


@dataclass
class RunData:
    """What a results directory holds (each part empty when its file is missing)."""

    path: Path
    run: dict[str, Any] = field(default_factory=dict)
    scenario: dict[str, Any] = field(default_factory=dict)
    timeseries: dict[str, list[float]] = field(default_factory=dict)
    gates: dict[str, list[float]] = field(default_factory=dict)
    structures: dict[str, list[float]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def load_run(directory: Path) -> RunData:
    """Read run.json, scenario.toml and the CSV tables of ``directory`` (tolerantly)."""
    directory = Path(directory)
    data = RunData(directory)
    if not directory.is_dir():
        data.problems.append(f"results directory {directory} does not exist")
        return data
    data.run = _read_json(directory / "run.json", data.problems)
    if data.run.get("status") == "running":  # still running, or killed: say which
        data.run = read_run_status(directory) or data.run
    data.scenario = _read_toml(directory / "scenario.toml", data.problems)
    data.timeseries = _read_csv(directory / "timeseries.csv", data.problems)
    data.gates = _read_csv(directory / "gates.csv", data.problems, required=False)
    data.structures = _read_csv(directory / "structures.csv", data.problems, required=False)
    return data


def _read_json(path: Path, problems: list[str]) -> dict:
    if not path.exists():
        problems.append(f"{path.name} is missing")
        return {}
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        problems.append(f"{path.name} could not be read: {exc}")
        return {}
    return value if isinstance(value, dict) else {}


def _read_toml(path: Path, problems: list[str]) -> dict:
    if not path.exists():
        problems.append(f"{path.name} is missing")
        return {}
    try:
        return tomllib.loads(path.read_text())
    except (OSError, ValueError) as exc:
        problems.append(f"{path.name} could not be read: {exc}")
        return {}


def _read_csv(path: Path, problems: list[str], required: bool = True) -> dict[str, list[float]]:
    if not path.exists():
        if required:
            problems.append(f"{path.name} is missing")
        return {}
    try:
        table = read_table(path)
    except (OSError, ValueError, IndexError) as exc:
        problems.append(f"{path.name} could not be read: {exc}")
        return {}
    if not any(table.values()):
        if required:
            problems.append(f"{path.name} has no rows")
        return {}
    return table


def snapshot_times(directory: Path) -> dict[int, float]:
    """Snapshot number -> simulated time, from particles.pvd (empty when missing)."""
    try:
        text = (directory / "particles.pvd").read_text()
    except OSError:
        return {}
    out = {}
    for t, f in re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', text):
        m = re.search(r"(\d+)\.vtu$", f)
        if m:
            out[int(m.group(1))] = float(t)
    return out


# --------------------------------------------------------------------------- values


def _get(d: Any, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return default if d is None else d


def finite(values) -> list[float]:
    """The values that are finite numbers, as floats (others skipped)."""
    out = []
    for v in values or []:
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out.append(f)
    return out


def _max(values) -> float | None:
    v = finite(values)
    return max(v) if v else None


def _last(values) -> float | None:
    v = finite(values)
    return v[-1] if v else None


# --------------------------------------------------------------------------- key numbers


def gate_names(data: RunData) -> list[str]:
    """Gate names from scenario.toml, run.json and gates.csv (in that order)."""
    names = [g.get("name") for g in data.scenario.get("gates", []) if g.get("name")]
    names += list(_get(data.run, "terrain", "gates", default={}) or {})
    names += [c[: -len("_count")] for c in data.gates if c.endswith("_count")]
    return list(dict.fromkeys(names))


def structure_names(data: RunData) -> list[str]:
    names = [s.get("name") for s in data.scenario.get("structures", []) if s.get("name")]
    names += list(_get(data.run, "terrain", "structures", default={}) or {})
    names += [c[: -len("_force")] for c in data.structures if c.endswith("_force")]
    return list(dict.fromkeys(names))


def runout_column(table: dict[str, list[float]]) -> str | None:
    """front_s (distance along the path, terrain runs) when present, else front."""
    for col in ("front_s", "front"):
        if finite(table.get(col)):
            return col
    return None


def ppr_runout_numbers(run: dict) -> dict[str, Any]:
    """The peak-pressure runout of run.json's terrain entry (scenario/outputs.py
    ppr_runout, after AIMEC: Fischer 2013; AvaFrame ana3AIMEC): ``runout_ppr_m`` (m,
    along the path from its start), ``runout_ppr_from_release_m`` (m, from the release's
    top), ``runout_pressure_kpa`` (the threshold, kPa), ``travel_angle_ppr_deg`` (α, °);
    each None where run.json lacks it (a tank or channel, an older run)."""
    keys = (
        "runout_ppr_m",
        "runout_ppr_from_release_m",
        "runout_pressure_kpa",
        "travel_angle_ppr_deg",
    )
    return {k: _get(run, "terrain", k) for k in keys}


def mass_balance(timeseries: dict[str, list[float]]) -> dict[str, Any] | None:
    """Initial and final flowing/deposited/erodible/lost (and outflow) counts and whether
    their sum stayed constant over the rows."""
    fluid = timeseries.get("fluid")
    if not fluid:
        return None
    n = len(fluid)
    cols = ("fluid", "deposited", "erodible", "lost")
    if "outflow" in timeseries:  # a run with outflow sections
        cols += ("outflow",)
    if "inflow" in timeseries:  # … and with inflow sections, whose particles are added
        cols += ("inflow",)
    sign = {c: -1.0 if c == "inflow" else 1.0 for c in cols}
    series = {c: (timeseries.get(c) or [0.0] * n) for c in cols}
    totals = []
    for i in range(n):
        vals = [sign[c] * series[c][i] if i < len(series[c]) else float("nan") for c in cols]
        totals.append(sum(0.0 if math.isnan(v) else v for v in vals))
    first = {c: series[c][0] for c in cols}
    last = {c: series[c][-1] for c in cols}
    spread = max(totals) - min(totals)
    return {
        "columns": cols,
        "initial": first,
        "final": last,
        "total_min": min(totals),
        "total_max": max(totals),
        "held": spread < 0.5,
        "entrained_volume": _last(timeseries.get("entrained_volume")),
    }


def key_numbers(data: RunData) -> dict[str, Any]:
    """Key numbers of a run, each None when it cannot be found."""
    ts, run = data.timeseries, data.run
    out: dict[str, Any] = {}
    col = runout_column(ts)
    out["runout_column"] = col
    out["runout_m"] = _max(ts.get(col)) if col else None
    out["travel_angle_deg"] = _last(ts.get("travel_angle_deg"))
    out.update(ppr_runout_numbers(run))
    out["max_speed_m_s"] = _max(ts.get("max_speed"))
    ppr = _get(run, "terrain", "ppr", "max")
    if ppr is not None:
        out["max_pressure"], out["max_pressure_unit"] = float(ppr), "kPa"
        out["max_pressure_source"] = "peak pressure raster, run.json terrain.ppr.max"
    else:
        out["max_pressure"], out["max_pressure_unit"] = _max(ts.get("max_pressure")), "Pa"
        out["max_pressure_source"] = "max particle pressure, timeseries.csv"
    out["status"] = run.get("status")
    out["reason"] = run.get("reason")
    out["end_time_s"] = run.get("time_s", _last(ts.get("t")))
    out["stop_time_s"] = _get(run, "stop", "time_s")
    out["gates"] = _gate_totals(data)
    out["structures"] = _structure_peaks(data)
    out["mass_balance"] = mass_balance(ts)
    out["entrained_volume"] = _get(run, "erosion", "entrained_volume")
    if out["entrained_volume"] is None and out["mass_balance"]:
        out["entrained_volume"] = out["mass_balance"]["entrained_volume"]
    return out


def _gate_totals(data: RunData) -> dict[str, tuple]:
    """Gate name -> (particles passed, volume passed) at the end of the run."""
    gates = {}
    counts = _get(data.run, "terrain", "gates", default={}) or {}
    volumes = _get(data.run, "terrain", "gate_volumes_m3", default={}) or {}
    for g in gate_names(data):
        c = counts.get(g, _last(data.gates.get(f"{g}_count")))
        v = volumes.get(g, _last(data.gates.get(f"{g}_volume")))
        gates[g] = (c, v)
    return gates


def _structure_peaks(data: RunData) -> dict[str, tuple]:
    """Structure name -> (peak force in N, time of the peak)."""
    structs = {}
    peaks = _get(data.run, "terrain", "structures", default={}) or {}
    t = data.structures.get("t", [])
    for s in structure_names(data):
        if s in peaks:
            structs[s] = (peaks[s].get("peak_force_N"), peaks[s].get("peak_time_s"))
            continue
        force = data.structures.get(f"{s}_force")
        if force and finite(force):
            arr = np.asarray(force, dtype=float)
            i = int(np.nanargmax(arr))
            structs[s] = (float(arr[i]), t[i] if i < len(t) else None)
        else:
            structs[s] = (None, None)
    return structs


def pile_line_x(scenario: dict) -> float | None:
    """Mean x of the first gate (the pile line), or None without gates."""
    gates = scenario.get("gates") or []
    if not gates:
        return None
    g = gates[0]
    if g.get("x_m") is not None:
        return float(g["x_m"])
    line = g.get("line_m")
    if line:
        return float(np.mean([p[0] for p in line]))
    return None


def deposit_upstream(directory: Path, scenario: dict | None = None) -> tuple[int, float] | None:
    """DEPOSITED particles of the final checkpoint with x below the pile line (first gate):
    (count, volume = count · l0^dim); None without gate, spacing or checkpoint."""
    directory = Path(directory)
    if scenario is None:
        scenario = _read_toml(directory / "scenario.toml", [])
    x = pile_line_x(scenario)
    spacing = _get(scenario, "numerics", "spacing_m")
    path = directory / "checkpoint.h5"
    if x is None or spacing is None or not path.exists():
        return None
    try:
        from nadare.io.checkpoint import read_checkpoint

        particles, _ = read_checkpoint(path)
    except Exception:  # noqa: BLE001 — an unreadable checkpoint only loses this number
        return None
    kind = np.asarray(particles.kind)
    pos = np.asarray(particles.position)
    n = int(np.count_nonzero((kind == DEPOSITED_KIND) & (pos[:, 0] < x)))
    dim = int(scenario.get("dimension", pos.shape[1]))
    return n, n * float(spacing) ** dim


# --------------------------------------------------------------------------- warnings


def report_warnings(run_json: dict, timeseries: dict) -> list[str]:
    """Things an engineer must know before trusting a run (empty list: none found)."""
    run_json = run_json or {}
    timeseries = timeseries or {}
    out: list[str] = []
    status = run_json.get("status")
    if status is None:
        out.append("run.json has no status (missing or unreadable run.json)")
    elif status not in ("completed", "stopped"):
        out.append(f"run status is '{status}', not completed or stopped: {run_json.get('reason')}")
    failure = run_json.get("failure")
    if isinstance(failure, dict) and failure.get("reason"):
        out.append(
            f"run failed at step {failure.get('step')} (t = {fmt(failure.get('time_s'))} s): "
            f"{failure['reason']}"
        )
    capped = run_json.get("viscosity_capped_particle_steps")
    if capped is None:
        capped = sum(finite(timeseries.get("viscosity_capped")))
    if capped and capped > 0:
        out.append(
            f"viscosity cap (material.max_viscosity_pa_s) hit in {int(capped)} particle-steps: "
            "the rheology was not followed there"
        )
    lost = _get(run_json, "particles", "lost")
    if lost is None:
        lost = _max(timeseries.get("lost"))
    if lost and lost > 0:
        out.append(f"{int(lost)} particles lost (left the domain or removed)")
    fixed = _get(run_json, "particles", "bed_corrections")
    if fixed:
        out.append(
            f"{int(fixed)} times a fluid particle was found inside the bed and put back on it "
            "(docs/terrain.md: restore_bed)"
        )
    unconverged = _get(run_json, "pressure_solver", "unconverged_steps")
    if unconverged and unconverged > 0:
        out.append(f"pressure solver did not converge in {int(unconverged)} steps")
    collisions = run_json.get("collisions")
    total = _get(run_json, "particles", "total")
    steps = run_json.get("steps")
    if collisions and total and steps:
        particle_steps = float(total) * float(steps)
        rate = collisions / particle_steps
        if rate > COLLISION_LIMIT:
            out.append(
                f"many particle collisions: {rate:.3g} per particle-step "
                f"(> {COLLISION_LIMIT}); the pressure field may be under-resolved"
            )
    drift = _get(run_json, "interior_density_ratio", "drift")
    if drift is not None and math.isfinite(drift) and abs(drift) > DENSITY_DRIFT_LIMIT:
        out.append(
            f"interior density ratio drifted by {drift:+.1%} (limit ±{DENSITY_DRIFT_LIMIT:.0%}): "
            "compressibility error"
        )
    balance = mass_balance(timeseries)
    if balance is not None and not balance["held"]:
        out.append(
            "particle count fluid + deposited + erodible + lost not constant: "
            f"{fmt_count(balance['total_min'])}–{fmt_count(balance['total_max'])}"
        )
    return out
