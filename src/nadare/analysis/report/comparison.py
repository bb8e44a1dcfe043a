"""The comparison of several runs of variants of one scenario: ``write_comparison`` writes,
into its own directory, figures that set the variants side by side (particles passing each
gate, force on each structure, runout and kinetic energy against time), pictures of every
variant at common times, a table of key numbers per variant, and report.md + report.html.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.analysis.report.document import Doc, fmt, fmt_count, relative_link  # noqa: E402
from nadare.analysis.report.run_data import (  # noqa: E402
    RunData,
    deposit_upstream,
    finite,
    gate_names,
    key_numbers,
    load_run,
    report_warnings,
    runout_column,
    snapshot_times,
    structure_names,
)

#: Times shown side by side in a comparison's flow pictures.
COMPARISON_PICTURE_TIMES = 3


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
    _add_key_numbers(doc, data, gates, structs)
    _add_warnings(doc, data)
    made = _plot_gates(figures, data, gates) + _plot_forces(figures, data, structs)
    made += _plot_parent_volumes(figures, data, gates)
    made += _plot_runout_and_energy(figures, data)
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
            f"{n}: {relative_link(Path(p), directory)}"
            + (" (report.md there)" if (Path(p) / "report.md").exists() else "")
            for n, p in runs.items()
        ]
    )
    return doc.write(directory)


# --------------------------------------------------------------------------- tables


def _add_key_numbers(
    doc: Doc, data: dict[str, RunData], gates: list[str], structs: list[str]
) -> None:
    """One row of key numbers per variant (deposit upstream where any run has it), and
    notes on how they were found."""
    keys = {name: key_numbers(d) for name, d in data.items()}
    deposits = {name: deposit_upstream(d.path, d.scenario) for name, d in data.items()}

    header = ["variant", "status", "stop time (s)", "runout front (m)", "max speed (m/s)"]
    show_ppr = any(k.get("runout_ppr_m") is not None for k in keys.values())
    if show_ppr:
        threshold = next(
            k["runout_pressure_kpa"] for k in keys.values() if k.get("runout_ppr_m") is not None
        )
        header.insert(4, f"runout ppr ≥ {fmt(threshold, 3)} kPa (m)")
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
            fmt(stop, 4) if stop is not None else f"– (end {fmt(k['end_time_s'], 4)})",
            fmt(k["runout_m"], 4) + ("" if k["runout_column"] != "front" else " (x)"),
            fmt(k["max_speed_m_s"]),
        ]
        if show_ppr:
            row.insert(4, fmt(k.get("runout_ppr_m"), 4))
        row += [fmt_count(k["gates"].get(g, (None, None))[0]) for g in gates]
        row += [
            fmt(None if (f := k["structures"].get(s, (None, None))[0]) is None else f / 1000.0)
            for s in structs
        ]
        if show_deposit:
            dep = deposits[name]
            row += [fmt_count(dep[0]), fmt(dep[1], 4)] if dep else ["–", "–"]
        rows.append(row)
    doc.h("Key numbers")
    doc.table(header, rows)
    notes = [
        "runout front: max of front_s (the flow's front, distance along the path from the "
        "release top) where present, else of front (x, marked (x))",
        "passed: particles that crossed the gate by the end of the run",
    ]
    if show_ppr:
        notes.insert(
            1,
            "runout ppr: distance along the path, from its start, to the farthest cell whose "
            "peak pressure reaches the threshold (AIMEC's runout; run.json terrain."
            "runout_ppr_m; the threshold of the first run that has one)",
        )
    if show_deposit:
        notes.append(
            "deposit upstream: deposited particles in the final checkpoint with x below the "
            "mean x of the first gate (the pile line); volume = count · l0^dim"
        )
    doc.ul(notes)


def _add_warnings(doc: Doc, data: dict[str, RunData]) -> None:
    """Every variant's unreadable files and warnings, prefixed by its name, or "None."."""
    doc.h("Warnings")
    warned = []
    for name, d in data.items():
        warned += [f"{name}: {w}" for w in d.problems + report_warnings(d.run, d.timeseries)]
    if warned:
        doc.ul(warned, warn=True)
    else:
        doc.p("None.")


# --------------------------------------------------------------------------- figures


def _plot_gates(
    figures: Path, data: dict[str, RunData], gates: list[str]
) -> list[tuple[Path, str]]:
    """Cumulative particles passing each gate against time, all variants on one plot."""
    made = []
    for g in gates:
        path = figures / f"gate_{_safe(g)}.png"
        curves = [(n, d.gates.get("t", []), d.gates.get(f"{g}_count", [])) for n, d in data.items()]
        if _plot(
            path, f"Particles passed gate '{g}' (cumulative)", "particles passed", curves, step=True
        ):
            made.append((path, f"Cumulative particles passing gate {g} against time"))
    return made


def _parent_of(data: dict[str, RunData]) -> RunData | None:
    """The parent run of nested variants ([nest] parent_out in their scenario.toml)."""
    for d in data.values():
        where = d.scenario.get("nest", {}).get("parent_out")
        if where and Path(where).is_dir():
            return load_run(Path(where))
    return None


def _plot_parent_volumes(
    figures: Path, data: dict[str, RunData], gates: list[str]
) -> list[tuple[Path, str]]:
    """Nested variants: the volume past each gate that the parent has too, with the
    parent's curve (volumes, not particle counts: the child's l0 may be the parent's or
    finer), and the nest map of the first variant that drew one."""
    parent = _parent_of(data)
    if parent is None:
        return []
    made = []
    label = f"parent ({parent.path.name})"
    for g in gates:
        if f"{g}_volume" not in parent.gates:
            continue
        path = figures / f"gate_{_safe(g)}_volume.png"
        runs = [(label, parent.gates)] + [(n, d.gates) for n, d in data.items()]
        curves = [(n, tab.get("t", []), tab.get(f"{g}_volume", [])) for n, tab in runs]
        if _plot(path, f"Volume passed gate '{g}', with the parent run", "volume (m³)", curves):
            made.append(
                (path, f"Volume past gate {g} against time, the parent's and each variant's")
            )
    maps = [d.path / "figures" / "map_nest.png" for d in data.values()]
    drawn = [m for m in maps if m.exists()]
    if drawn:
        made.append(
            (drawn[0], "The parent's peak flow thickness and path, and the window of the variants")
        )
    return made


def _plot_forces(
    figures: Path, data: dict[str, RunData], structs: list[str]
) -> list[tuple[Path, str]]:
    """Force on each structure (kN) against time, all variants on one plot."""
    made = []
    for s in structs:
        path = figures / f"force_{_safe(s)}.png"
        curves = [
            (n, d.structures.get("t", []), [f / 1000.0 for f in d.structures.get(f"{s}_force", [])])
            for n, d in data.items()
        ]
        if _plot(path, f"Force on {s}", "force (kN)", curves):
            made.append((path, f"Force on structure {s} against time"))
    return made


def _plot_runout_and_energy(figures: Path, data: dict[str, RunData]) -> list[tuple[Path, str]]:
    """Runout (front_s if every run has it, else front) and kinetic energy against time."""
    made = []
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
    return made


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
            bottom=0, top=max(1.0, *(max(finite(y), default=0.0) for _, _, y in curves)) * 1.05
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


# --------------------------------------------------------------------------- flow pictures


def flow_pictures(data: dict[str, RunData]) -> list[tuple[Path, str]]:
    """(snapshot figure, caption) for each variant at up to COMPARISON_PICTURE_TIMES
    snapshot times they all have (spread over the shortest run), time-major."""
    snaps: dict[str, dict[float, Path]] = {}
    for name, d in data.items():
        times = snapshot_times(d.path)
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
    return [(snaps[name][t], f"{name} at t = {fmt(t, 4)} s") for t in chosen for name in snaps]
