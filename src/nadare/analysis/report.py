"""Reports of results directories: report.md (figures linked by relative path) and a
self-contained report.html (figures embedded as base64 PNG, inline CSS, no scripts).

``write_report`` describes one run; ``write_comparison`` sets several runs of variants of
one scenario side by side (gate passing counts, structure forces, runout and kinetic
energy against time, and a table of key numbers). Every input file is optional: what is
missing is left out of the report (or said to be missing), never an error.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.io.results import read_run_status  # noqa: E402
from nadare.io.tables import read_table  # noqa: E402

MAX_SNAPSHOTS = 6
MAP_FIGURES = [
    ("map_pft.png", "Peak flow thickness"),
    ("map_pfv.png", "Peak flow velocity"),
    ("map_ppr.png", "Peak pressure"),
    ("map_deposit.png", "Deposit thickness"),
    ("map_erosion.png", "Erosion depth"),
    ("map_extent.png", "Extent"),
]
COLLISION_LIMIT = 0.05  # collisions per particle-step above which a run is flagged
DENSITY_DRIFT_LIMIT = 0.05  # |interior density ratio drift| above which a run is flagged
DEPOSITED_KIND = 5  # nadare.state.Kind.DEPOSITED


# --------------------------------------------------------------------------- inputs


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


# --------------------------------------------------------------------------- numbers


def _get(d: Any, *keys, default=None):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return default if d is None else d


def _finite(values) -> list[float]:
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
    v = _finite(values)
    return max(v) if v else None


def _last(values) -> float | None:
    v = _finite(values)
    return v[-1] if v else None


def _fmt(value, digits: int = 3, unit: str = "") -> str:
    """A number to ``digits`` significant digits with its unit; "–" when unknown."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        text = str(value)
    else:
        try:
            f = float(value)
        except (TypeError, ValueError):
            return str(value)
        if not math.isfinite(f):
            return "–"
        text = f"{f:.{digits}g}"
    return f"{text} {unit}" if unit else text


def _count(value) -> str:
    return "–" if value is None else str(int(round(float(value))))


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
        if _finite(table.get(col)):
            return col
    return None


def mass_balance(timeseries: dict[str, list[float]]) -> dict[str, Any] | None:
    """Initial and final flowing/deposited/erodible/lost counts and whether
    fluid + deposited + erodible + lost stayed constant over the rows."""
    fluid = timeseries.get("fluid")
    if not fluid:
        return None
    n = len(fluid)
    cols = ("fluid", "deposited", "erodible", "lost")
    series = {c: (timeseries.get(c) or [0.0] * n) for c in cols}
    totals = []
    for i in range(n):
        vals = [series[c][i] if i < len(series[c]) else float("nan") for c in cols]
        totals.append(sum(0.0 if math.isnan(v) else v for v in vals))
    first = {c: series[c][0] for c in cols}
    last = {c: series[c][-1] for c in cols}
    spread = max(totals) - min(totals)
    return {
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
    # gates: final count and volume
    gates = {}
    counts = _get(run, "terrain", "gates", default={}) or {}
    volumes = _get(run, "terrain", "gate_volumes_m3", default={}) or {}
    for g in gate_names(data):
        c = counts.get(g, _last(data.gates.get(f"{g}_count")))
        v = volumes.get(g, _last(data.gates.get(f"{g}_volume")))
        gates[g] = (c, v)
    out["gates"] = gates
    # structures: peak force (N) and when
    structs = {}
    peaks = _get(run, "terrain", "structures", default={}) or {}
    t = data.structures.get("t", [])
    for s in structure_names(data):
        if s in peaks:
            structs[s] = (peaks[s].get("peak_force_N"), peaks[s].get("peak_time_s"))
            continue
        force = data.structures.get(f"{s}_force")
        if force and _finite(force):
            arr = np.asarray(force, dtype=float)
            i = int(np.nanargmax(arr))
            structs[s] = (float(arr[i]), t[i] if i < len(t) else None)
        else:
            structs[s] = (None, None)
    out["structures"] = structs
    out["mass_balance"] = mass_balance(ts)
    out["entrained_volume"] = _get(run, "erosion", "entrained_volume")
    if out["entrained_volume"] is None and out["mass_balance"]:
        out["entrained_volume"] = out["mass_balance"]["entrained_volume"]
    return out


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
            f"run failed at step {failure.get('step')} (t = {_fmt(failure.get('time_s'))} s): "
            f"{failure['reason']}"
        )
    capped = run_json.get("viscosity_capped_particle_steps")
    if capped is None:
        capped = sum(_finite(timeseries.get("viscosity_capped")))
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
            f"{_count(balance['total_min'])}–{_count(balance['total_max'])}"
        )
    return out


# --------------------------------------------------------------------------- documents


@dataclass
class Doc:
    """A report as a list of blocks, written both as Markdown and as HTML."""

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def h(self, text: str, level: int = 2) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: list[str], warn: bool = False) -> None:
        if items:
            self.blocks.append(("ul", list(items), warn))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        if rows:
            self.blocks.append(("table", header, rows))

    def img(self, path: Path, caption: str, base: Path) -> None:
        self.blocks.append(("img", Path(path), caption, Path(base)))

    def markdown(self) -> str:
        lines = [f"# {self.title}", ""]
        for b in self.blocks:
            if b[0] == "h":
                lines += ["#" * b[1] + " " + b[2], ""]
            elif b[0] == "p":
                lines += [b[1], ""]
            elif b[0] == "ul":
                lines += [f"- {i}" for i in b[1]] + [""]
            elif b[0] == "table":
                lines.append("| " + " | ".join(_md_cell(c) for c in b[1]) + " |")
                lines.append("|" + "---|" * len(b[1]))
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b[2]]
                lines.append("")
            elif b[0] == "img":
                rel = _relative(b[1], b[3])
                lines += [f"![{b[2]}]({rel})", "", f"*{b[2]}*", ""]
        return "\n".join(lines).rstrip() + "\n"

    def html(self) -> str:
        e = html.escape
        parts = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{e(self.title)}</title>",
            f"<style>{CSS}</style></head><body>",
            f"<h1>{e(self.title)}</h1>",
        ]
        for b in self.blocks:
            if b[0] == "h":
                parts.append(f"<h{b[1]}>{e(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                parts.append(f"<p>{e(b[1])}</p>")
            elif b[0] == "ul":
                items = "".join(f"<li>{e(i)}</li>" for i in b[1])
                parts.append(f'<ul class="warn">{items}</ul>' if b[2] else f"<ul>{items}</ul>")
            elif b[0] == "table":
                head = "".join(f"<th>{e(c)}</th>" for c in b[1])
                body = "".join(
                    "<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b[2]
                )
                parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif b[0] == "img":
                try:
                    data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                except OSError:
                    parts.append(f"<p>(figure {e(b[1].name)} could not be read)</p>")
                    continue
                parts.append(
                    f'<figure><img alt="{e(b[2])}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{e(b[2])}</figcaption></figure>"
                )
        parts.append("</body></html>")
        return "\n".join(parts) + "\n"

    def write(self, directory: Path) -> tuple[Path, Path]:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        md, page = directory / "report.md", directory / "report.html"
        md.write_text(self.markdown())
        page.write_text(self.html())
        return md, page


CSS = (
    "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0 1em}"
    "th,td{border:1px solid #bbb;padding:3px 8px;text-align:left;vertical-align:top}"
    "th{background:#eee}figure{margin:1em 0}img{max-width:100%}"
    "figcaption{font-style:italic;color:#555}ul.warn li{color:#a40000}"
)


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _relative(path: Path, base: Path) -> str:
    try:
        return Path(path).resolve().relative_to(Path(base).resolve()).as_posix()
    except ValueError:
        return Path(os.path.relpath(Path(path).resolve(), Path(base).resolve())).as_posix()


# --------------------------------------------------------------------------- one run


def _scenario_rows(sc: dict) -> list[list[str]]:
    """The scenario summary as (item, value) rows."""
    rows: list[list[str]] = []
    if not sc:
        return rows
    rows.append(["dimension", f"{sc.get('dimension', '–')}D"])
    mat = sc.get("material", {})
    rheo = mat.get("rheology", "newtonian")
    keys = {
        "newtonian": ["density_kg_m3", "viscosity_m2_s", "wall_viscosity_m2_s"],
        "bingham": [
            "density_kg_m3",
            "plastic_viscosity_pa_s",
            "cohesion_pa",
            "friction_angle_deg",
            "regularisation_s",
            "max_viscosity_pa_s",
            "wall_viscosity_m2_s",
        ],
    }
    keys["bingham-dilatant"] = keys["bingham"] + ["dilatant_shear_rate_1_s"]
    params = [f"{k} = {mat[k]}" for k in keys.get(rheo, list(mat)) if k in mat and k != "rheology"]
    rows.append(["rheology", rheo + (f" ({', '.join(params)})" if params else "")])
    num = sc.get("numerics", {})
    rows.append(["spacing l0", _fmt(num.get("spacing_m"), 4, "m")])
    rows.append(["end time", _fmt(num.get("end_time_s"), 4, "s")])
    dom = sc.get("domain", {})
    text = str(dom.get("kind", "–"))
    surf = dom.get("surface")
    if isinstance(surf, dict):
        text += ", surface " + _describe(surf)
    elif "size_m" in dom:
        text += f", size_m = {dom['size_m']}"
    rows.append(["domain", text])
    for i, r in enumerate(sc.get("release", [])):
        rows.append([f"release {i + 1}", _describe(r)])
    for s in sc.get("structures", []):
        rows.append([f"structure {s.get('name', '?')}", _describe(s, skip=("name",))])
    for g in sc.get("gates", []):
        where = f"x = {g['x_m']} m" if "x_m" in g else f"line {g.get('line_m')}"
        rows.append([f"gate {g.get('name', '?')}", where])
    ero = sc.get("erosion")
    if isinstance(ero, dict):
        rows.append(
            [
                "erosion",
                f"erosion {'on' if ero.get('erosion', True) else 'off'}, "
                f"deposition {'on' if ero.get('deposition', True) else 'off'}",
            ]
        )
    else:
        rows.append(["erosion", "off (no [erosion])"])
    if isinstance(sc.get("erodible"), dict):
        rows.append(["erodible cover", _describe(sc["erodible"])])
    stop = sc.get("stop", {})
    crit = [f"{k} = {v}" for k, v in stop.items() if k != "not_before_s" and v is not None]
    if crit:
        rows.append(["stop", ", ".join(crit)])
    return rows


def _describe(d: dict, skip=()) -> str:
    kind = d.get("kind")
    rest = [
        f"{k} = {v}"
        for k, v in d.items()
        if k not in ("kind", *skip) and v is not None and not isinstance(v, dict)
    ]
    text = ", ".join(rest)
    return f"{kind} ({text})" if kind else text


def _snapshots(figures: Path) -> list[Path]:
    snaps = sorted(figures.glob("snapshot_*.png"))
    if len(snaps) <= MAX_SNAPSHOTS:
        return snaps
    idx = np.linspace(0, len(snaps) - 1, MAX_SNAPSHOTS).round().astype(int)
    return [snaps[i] for i in dict.fromkeys(idx.tolist())]


def _snapshot_times(directory: Path) -> dict[int, float]:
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


def _snapshot_caption(path: Path, times: dict[int, float]) -> str:
    m = re.search(r"(\d+)$", path.stem)
    if not m:
        return path.stem
    i = int(m.group(1))
    when = f" at t = {_fmt(times[i], 4)} s" if i in times else ""
    return f"Side view, snapshot {i}{when}"


def write_report(directory: Path) -> tuple[Path, Path]:
    """report.md and a self-contained report.html (figures embedded as base64 PNG) for one
    run directory."""
    directory = Path(directory)
    data = load_run(directory)
    sc, run = data.scenario, data.run
    name = sc.get("name") or run.get("scenario") or directory.name
    doc = Doc(f"nadare run: {name}")
    if sc.get("description"):
        doc.p(str(sc["description"]))
    k = key_numbers(data)

    status = run.get("status", "unknown")
    line = f"Status: {status}"
    if run.get("reason"):
        line += f" — {run['reason']}"
    if k["stop_time_s"] is not None:
        line += f" (stopped at t = {_fmt(k['stop_time_s'], 4)} s)"
    elif k["end_time_s"] is not None:
        line += f" (ended at t = {_fmt(k['end_time_s'], 4)} s"
        line += f", {run['steps']} steps)" if "steps" in run else ")"
    doc.p(line)
    failure = run.get("failure")
    if isinstance(failure, dict):
        doc.p(
            f"Failure at step {failure.get('step')} (t = {_fmt(failure.get('time_s'), 4)} s): "
            f"{failure.get('reason')}"
        )
    meta = [f"nadare {run['nadare_version']}"] if run.get("nadare_version") else []
    if run.get("wall_time_s") is not None:
        meta.append(
            f"wall time {_fmt(run['wall_time_s'], 3)} s on {run.get('threads', '?')} threads"
        )
    if run.get("updated"):
        meta.append(f"updated {run['updated']}")
    if meta:
        doc.p("; ".join(meta))

    doc.h("Warnings")
    warnings = data.problems + report_warnings(run, data.timeseries)
    if warnings:
        doc.ul(warnings, warn=True)
    else:
        doc.p("None.")

    rows = _scenario_rows(sc)
    if rows:
        doc.h("Scenario")
        doc.table(["item", "value"], rows)

    doc.h("Key numbers")
    doc.table(["quantity", "value"], _key_rows(k))
    if k["gates"]:
        doc.h("Gates (final)", 3)
        doc.table(
            ["gate", "particles passed", "volume passed (m³)"],
            [[g, _count(c), _fmt(v)] for g, (c, v) in k["gates"].items()],
        )
    if k["structures"]:
        doc.h("Structures (peak force)", 3)
        doc.table(
            ["structure", "peak force (kN)", "at t (s)"],
            [
                [s, _fmt(None if f is None else f / 1000.0), _fmt(t, 4)]
                for s, (f, t) in k["structures"].items()
            ],
        )
    bal = k["mass_balance"]
    if bal is not None:
        doc.h("Mass balance (particle counts)", 3)
        doc.table(
            ["", "flowing", "deposited", "erodible", "lost"],
            [
                ["initial"]
                + [_count(bal["initial"][c]) for c in ("fluid", "deposited", "erodible", "lost")],
                ["final"]
                + [_count(bal["final"][c]) for c in ("fluid", "deposited", "erodible", "lost")],
            ],
        )
        held = "held" if bal["held"] else "NOT held"
        doc.p(
            f"Invariant flowing + deposited + erodible + lost = constant over the time series: "
            f"{held} ({_count(bal['total_min'])}–{_count(bal['total_max'])}). "
            f"Entrained volume: {_fmt(k['entrained_volume'], 4)} m³."
        )

    figures = directory / "figures"
    maps = [(figures / f, c) for f, c in MAP_FIGURES if (figures / f).exists()]
    if maps:
        doc.h("Maps")
        for path, caption in maps:
            doc.img(path, caption, directory)
    if (figures / "timeseries.png").exists():
        doc.h("Time series")
        doc.img(
            figures / "timeseries.png", "Front, speed and kinetic energy against time", directory
        )
    snaps = _snapshots(figures) if figures.is_dir() else []
    if snaps:
        doc.h("Snapshots")
        times = _snapshot_times(directory)
        for path in snaps:
            doc.img(path, _snapshot_caption(path, times), directory)
    return doc.write(directory)


def _key_rows(k: dict) -> list[list[str]]:
    rows = []
    label = {
        "front_s": "runout (max front distance along the path)",
        "front": "runout (max front position)",
    }
    if k["runout_column"]:
        rows.append([label[k["runout_column"]], _fmt(k["runout_m"], 4, "m")])
    if k["travel_angle_deg"] is not None:
        rows.append(["travel angle at the end", _fmt(k["travel_angle_deg"], 3, "°")])
    if k["max_speed_m_s"] is not None:
        rows.append(["max speed", _fmt(k["max_speed_m_s"], 3, "m/s")])
    if k["max_pressure"] is not None:
        rows.append(
            [
                f"max pressure ({k['max_pressure_source']})",
                _fmt(k["max_pressure"], 4, k["max_pressure_unit"]),
            ]
        )
    rows.append(
        [
            "stop time",
            _fmt(k["stop_time_s"], 4, "s")
            if k["stop_time_s"] is not None
            else f"not stopped (end at {_fmt(k['end_time_s'], 4, 's')})",
        ]
    )
    return rows


# --------------------------------------------------------------------------- comparison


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


def _plot(
    path: Path, title: str, ylabel: str, curves: list[tuple[str, list, list]], step=False
) -> bool:
    curves = [(n, t, y) for n, t, y in curves if len(t) and len(t) == len(y)]
    if not curves:
        return False
    fig, ax = plt.subplots(figsize=(7.5, 4.2), dpi=110)
    for name, t, y in curves:
        if step:
            ax.step(t, y, where="post", label=name)
        else:
            ax.plot(t, y, label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if step:  # counts: from zero, whole numbers
        ax.set_ylim(
            bottom=0, top=max(1.0, *(max(_finite(y), default=0.0) for _, _, y in curves)) * 1.05
        )
        ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "unnamed"


#: Times shown side by side in a comparison's flow pictures.
COMPARISON_PICTURE_TIMES = 3


def flow_pictures(data: dict[str, RunData]) -> list[tuple[Path, str]]:
    """(snapshot figure, caption) for each variant at up to COMPARISON_PICTURE_TIMES
    snapshot times they all have (spread over the shortest run), time-major."""
    snaps: dict[str, dict[float, Path]] = {}
    for name, d in data.items():
        times = _snapshot_times(d.path)
        found = {}
        for f in sorted((d.path / "figures").glob("snapshot_*.png")):
            m = re.search(r"(\d+)$", f.stem)
            if m and int(m.group(1)) in times:
                found[round(times[int(m.group(1))], 6)] = f
        snaps[name] = found
    if not snaps or not all(snaps.values()):
        return []
    common = sorted(set.intersection(*(set(v) for v in snaps.values())))
    common = [t for t in common if t > 0.0] or common
    if not common:
        return []
    pick = np.linspace(0, len(common) - 1, min(COMPARISON_PICTURE_TIMES, len(common)))
    chosen = [common[i] for i in dict.fromkeys(pick.round().astype(int).tolist())]
    return [(snaps[name][t], f"{name} at t = {_fmt(t, 4)} s") for t in chosen for name in snaps]


def write_comparison(directory: Path, runs: dict[str, Path], title: str = "") -> tuple[Path, Path]:
    """For several runs of variants of one scenario (name -> results dir): figures in
    directory/figures/ — cumulative particles passing each gate vs time, all variants on one
    plot per gate (the paper's Fig. 10 analogue), force on each structure vs time, runout
    (front_s if present else front) vs time, kinetic energy vs time — plus a table of key
    numbers per variant, and report.md + report.html (self-contained) in ``directory``."""
    directory = Path(directory)
    figures = directory / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    data = {name: load_run(Path(path)) for name, path in runs.items()}
    doc = Doc(f"nadare comparison: {title or directory.name}")
    doc.p(f"{len(data)} variants: {', '.join(data) or 'none'}.")

    gates = list(dict.fromkeys(g for d in data.values() for g in gate_names(d)))
    structs = list(dict.fromkeys(s for d in data.values() for s in structure_names(d)))
    keys = {name: key_numbers(d) for name, d in data.items()}
    deposits = {name: deposit_upstream(d.path, d.scenario) for name, d in data.items()}

    header = ["variant", "status", "stop time (s)", "runout (m)", "max speed (m/s)"]
    header += [f"passed {g}" for g in gates]
    header += [f"peak force {s} (kN)" for s in structs]
    show_deposit = any(v is not None for v in deposits.values())
    if show_deposit:
        header += ["deposit upstream (particles)", "deposit upstream (m³)"]
    rows = []
    for name, k in keys.items():
        stop = k["stop_time_s"]
        row = [
            name,
            str(k["status"] or "missing"),
            _fmt(stop, 4) if stop is not None else f"– (end {_fmt(k['end_time_s'], 4)})",
            _fmt(k["runout_m"], 4) + ("" if k["runout_column"] != "front" else " (x)"),
            _fmt(k["max_speed_m_s"]),
        ]
        row += [_count(k["gates"].get(g, (None, None))[0]) for g in gates]
        row += [
            _fmt(None if (f := k["structures"].get(s, (None, None))[0]) is None else f / 1000.0)
            for s in structs
        ]
        if show_deposit:
            dep = deposits[name]
            row += [_count(dep[0]), _fmt(dep[1], 4)] if dep else ["–", "–"]
        rows.append(row)
    doc.h("Key numbers")
    doc.table(header, rows)
    notes = [
        "runout: max of front_s (distance along the path) where present, else of front (x, "
        "marked (x))",
        "passed: particles that crossed the gate by the end of the run",
    ]
    if show_deposit:
        notes.append(
            "deposit upstream: deposited particles in the final checkpoint with x below the "
            "mean x of the first gate (the pile line); volume = count · l0^dim"
        )
    doc.ul(notes)

    doc.h("Warnings")
    warned = []
    for name, d in data.items():
        warned += [f"{name}: {w}" for w in d.problems + report_warnings(d.run, d.timeseries)]
    if warned:
        doc.ul(warned, warn=True)
    else:
        doc.p("None.")

    made: list[tuple[Path, str]] = []
    for g in gates:
        path = figures / f"gate_{_safe(g)}.png"
        curves = [(n, d.gates.get("t", []), d.gates.get(f"{g}_count", [])) for n, d in data.items()]
        if _plot(
            path, f"Particles passed gate '{g}' (cumulative)", "particles passed", curves, step=True
        ):
            made.append((path, f"Cumulative particles passing gate {g} against time"))
    for s in structs:
        path = figures / f"force_{_safe(s)}.png"
        curves = [
            (n, d.structures.get("t", []), [f / 1000.0 for f in d.structures.get(f"{s}_force", [])])
            for n, d in data.items()
        ]
        if _plot(path, f"Force on {s}", "force (kN)", curves):
            made.append((path, f"Force on structure {s} against time"))
    runout = []
    along = all(runout_column(d.timeseries) in ("front_s", None) for d in data.values())
    for n, d in data.items():
        col = runout_column(d.timeseries)
        if col:
            runout.append((n, d.timeseries.get("t", []), d.timeseries[col]))
    label = "front distance along the path (m)" if along else "front position (m)"
    if _plot(figures / "runout.png", "Runout", label, runout):
        made.append((figures / "runout.png", "Front position against time"))
    energy = [
        (n, d.timeseries.get("t", []), d.timeseries.get("kinetic_energy", []))
        for n, d in data.items()
    ]
    if _plot(figures / "kinetic_energy.png", "Kinetic energy", "kinetic energy (J)", energy):
        made.append((figures / "kinetic_energy.png", "Kinetic energy against time"))
    if made:
        doc.h("Figures")
        for path, caption in made:
            doc.img(path, caption, directory)

    pictures = flow_pictures(data)
    if pictures:
        doc.h("Flow pictures")
        doc.p("Side and plan views of every variant at the same times, coloured by speed.")
        for path, caption in pictures:
            doc.img(path, caption, directory)

    doc.h("Runs")
    doc.ul(
        [
            f"{n}: {_relative(Path(p), directory)}"
            + (" (report.md there)" if (Path(p) / "report.md").exists() else "")
            for n, p in runs.items()
        ]
    )
    return doc.write(directory)
