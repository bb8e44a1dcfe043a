"""An AvaFrame com1DFA run as the parent of a nested run ([nest] parent_avaframe;
docs/avakot.md, docs/nesting.md).

The parent is AvaFrame's depth-averaged model on the whole path; the child is nadare's
3D MPS run on a window around the structure, fed through its inflow section by the flow
com1DFA computes there. The coupling is one-way: the child never acts back on the
parent.

The parent's directory (``nest.parent_out``, or beside the child's results:
``com1DFA-<avalanche directory name>-<12 hex digits>``, the digest of what the parent
depends on) is an avalanche directory of its own:

- ``Inputs/``: a copy of the avalanche directory's inputs (com1DFA writes beside its
  inputs, and the user's directory is left alone);
- ``Outputs/com1DFA/``: com1DFA's results (peak files and the time-step fields
  FT, Vx, Vy, Vz every ``nest.parent_interval_s``);
- ``hydrographs/<gate>.csv``: the flow through the child's inflow line in nadare's
  hydrograph format (io/com1dfa.py, section_hydrograph);
- ``rasters/pft.asc``, ``ppr.asc``, ``pfv.asc``: com1DFA's peak rasters (for the
  child's maps), ``path.geojson``: the child's path, ``figures/hydrograph_<gate>.png``;
- ``run.json`` with ``status`` and ``scenario_sha256`` (the digest), which is how a
  finished parent is found again and reused.

com1DFA runs in the Python that has AvaFrame (this one, or ``$NADARE_AVAFRAME_PYTHON``)
through io/com1dfa_runner.py, a script that imports only AvaFrame, copied into the
parent's folder and run from there.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from nadare.io.com1dfa import (
    Com1DFAError,
    field_steps,
    line_volume,
    peak_file,
    section_hydrograph,
    simulation_names,
)
from nadare.io.results import ResultsDirectory, read_run_json
from nadare.scenario.load import ScenarioError
from nadare.scenario.schema import Scenario

log = logging.getLogger("nadare")

#: The environment variable naming a Python that has AvaFrame installed.
AVAFRAME_PYTHON = "NADARE_AVAFRAME_PYTHON"
RUNNER = Path(__file__).parent / "io" / "com1dfa_runner.py"
#: com1DFA results the coupling needs: the peak rasters and the section's fields.
RESULT_TYPES = "ppr|pft|pfv|FT|Vx|Vy|Vz"
#: com1DFA writes these into the avalanche directory's Inputs; they are not inputs.
_NOT_INPUTS = ("remeshedRasters",)


def avaframe_python() -> str:
    """The Python to run com1DFA with: ``$NADARE_AVAFRAME_PYTHON``, or this one when it
    has AvaFrame; ScenarioError (saying how to get it) otherwise."""
    chosen = os.environ.get(AVAFRAME_PYTHON)
    if chosen:
        return chosen
    if importlib.util.find_spec("avaframe") is not None:
        return sys.executable
    raise ScenarioError(
        "nest.parent_avaframe: the parent run is AvaFrame's com1DFA, and avaframe is not "
        "installed here. Install it (pip install 'nadare[avaframe]'; AvaFrame 2.1 needs "
        f"numpy < 2), or set {AVAFRAME_PYTHON} to a Python that has it"
    )


def describe_parent(s: Scenario) -> str:
    """One line for ``nadare validate``: the com1DFA parent and whether it can run."""
    where = f"com1DFA on {s.nest.parent_avaframe}, the flow through '{s.nest.inflow}'"
    try:
        return f"{where} (AvaFrame's Python: {avaframe_python()})"
    except ScenarioError as exc:
        return f"{where}; cannot run here: {exc}"


def com1dfa_config(s: Scenario) -> dict[str, dict[str, str]]:
    """com1DFA's configuration overrides for the parent: the results and times the
    coupling needs, the simulation type from the inputs present (entrainment and
    resistance when their files are there), then ``nest.parent_set`` ("SECTION.key=value",
    or "key=value" for [GENERAL])."""
    inputs = Path(s.nest.parent_avaframe) / "Inputs"
    kind = ("ent" if any((inputs / "ENT").glob("*.shp")) else "") + (
        "res" if any((inputs / "RES").glob("*.shp")) else ""
    )
    config = {
        "GENERAL": {
            "resType": RESULT_TYPES,
            "tSteps": f"0:{s.nest.parent_interval_s:g}",
            "simTypeList": kind or "null",
        }
    }
    for item in s.nest.parent_set:
        key, sep, value = item.partition("=")
        section, dot, name = key.strip().rpartition(".")
        if not sep or not name:
            raise ScenarioError(
                f"nest.parent_set: {item!r}: a com1DFA setting is SECTION.key=value "
                "(e.g. GENERAL.frictModel=samosATMedium)"
            )
        config.setdefault(section if dot else "GENERAL", {})[name] = value.strip()
    return config


def _inputs(avadir: Path) -> list[Path]:
    """The avalanche directory's input files (sorted), without com1DFA's own products."""
    root = avadir / "Inputs"
    return sorted(
        p
        for p in root.rglob("*")
        if p.is_file() and not any(part in _NOT_INPUTS for part in p.relative_to(root).parts)
    )


def parent_digest(s: Scenario) -> str:
    """SHA-256 of what the parent's results depend on: the input files' names and bytes,
    com1DFA's overrides, the section line, its segments and the gate's name."""
    avadir = Path(s.nest.parent_avaframe)
    h = hashlib.sha256()
    for path in _inputs(avadir):
        h.update(path.relative_to(avadir).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    inflow = _section(s)
    what = {
        "config": com1dfa_config(s),
        "line": inflow,
        "segments": s.nest.parent_segments,
        "gate": s.nest.gate,
    }
    h.update(json.dumps(what, sort_keys=True).encode())
    return h.hexdigest()


def _section(s: Scenario) -> list[list[float]]:
    """The child's inflow line, where the parent's flow is measured."""
    for f in s.inflows:
        if f.name == s.nest.inflow:
            if f.line_m is None:
                raise ScenarioError(f"inflows ({f.name}): an AvaFrame parent needs a line_m")
            return [list(map(float, p)) for p in f.line_m]
    raise ScenarioError(f"nest.inflow: names no [[inflows]] entry ({s.nest.inflow!r})")


def parent_directory(s: Scenario, child_out: Path, digest: str | None = None) -> Path:
    """Where the com1DFA parent's results are (nest.parent_out, or beside the child's);
    ``digest``: parent_digest(s), if already at hand."""
    if s.nest.parent_out:
        return Path(s.nest.parent_out)
    name = Path(s.nest.parent_avaframe).name
    return Path(child_out).parent / f"com1DFA-{name}-{(digest or parent_digest(s))[:12]}"


def prepare(s: Scenario, child_out: Path) -> Path:
    """The com1DFA parent's results directory, run there unless it holds a finished run
    of exactly this parent (same digest)."""
    digest = parent_digest(s)  # reads and hashes every input file: once
    where = parent_directory(s, child_out, digest)
    info = read_run_json(where)
    if info.get("scenario_sha256") == digest and info.get("status") == "completed":
        log.info("nest: reusing the com1DFA parent in %s", where)
        return where
    python = avaframe_python()
    log.info("nest: running com1DFA on %s into %s", s.nest.parent_avaframe, where)
    run_parent(s, where, digest, python)
    return where


def run_parent(s: Scenario, where: Path, digest: str, python: str) -> None:
    """Run com1DFA on a copy of the avalanche directory's inputs in ``where``, then write
    the section's hydrograph, the peak rasters, the path and run.json."""
    results = ResultsDirectory(where, kind="com1dfa-parent")
    results.claim()
    started = time.time()
    avadir = Path(s.nest.parent_avaframe)
    record = {
        "nadare_parent": "com1DFA",
        "avalanche_directory": str(avadir),
        "scenario_sha256": digest,
        "config": com1dfa_config(s),
        "section_m": _section(s),
        "gate": s.nest.gate,
        "status": "running",
    }
    try:
        results.prepare(fresh=True)
        results.write_json("run.json", record)
        results.adopt_new(lambda: _copy_inputs(avadir, where))
        # the runner runs from the parent's folder: beside it in nadare/io, io/avaframe.py
        # would shadow the avaframe package
        shutil.copy2(RUNNER, results.file(RUNNER.name))
        answer = results.adopt_new(lambda: _run_com1dfa(where, record["config"], python))
        names = [n for n in answer["simulations"] if n in simulation_names(_peaks(where))]
        if len(names) != 1:
            raise ScenarioError(
                f"nest.parent_avaframe: com1DFA ran {len(names)} simulations "
                f"({', '.join(names) or 'none'}) in {where}; the coupling needs exactly one "
                "(one REL file, one simulation type: see nest.parent_set)"
            )
        volume = _write_outputs(s, results, names[0])
        record.update(
            status="completed",
            simulation=names[0],
            avaframe_version=answer.get("avaframe_version"),
            section_volume_m3=volume,
            elapsed_s=round(time.time() - started, 1),
        )
        results.write_json("run.json", record)
    except (ScenarioError, Com1DFAError, OSError) as exc:
        record.update(status="failed", reason=str(exc))
        results.write_json("run.json", record)
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"nest: the com1DFA parent in {where}: {exc}") from None
    finally:
        results.release()


def _peaks(where: Path) -> Path:
    return where / "Outputs" / "com1DFA" / "peakFiles"


def _copy_inputs(avadir: Path, where: Path) -> None:
    for path in _inputs(avadir):
        target = where / path.relative_to(avadir)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)


def _run_com1dfa(where: Path, config: dict, python: str) -> dict:
    """com1DFA through io/com1dfa_runner.py in ``python``; its output goes to
    ``where``/com1DFA_output.txt (not *.log: com1DFA's cleaning deletes those). The
    runner's answer (simulations, AvaFrame's version)."""
    request = where / "com1DFA_request.json"
    answer = where / "com1DFA_answer.json"
    request.write_text(
        json.dumps(
            {"avalanche_dir": str(where.resolve()), "config": config, "answer": str(answer)},
            indent=1,
        )
    )
    logfile = where / "com1DFA_output.txt"
    with open(logfile, "w") as out:
        try:
            done = subprocess.run(
                [python, str(where / RUNNER.name), str(request)],
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        except OSError as exc:
            raise ScenarioError(
                f"nest.parent_avaframe: cannot start {python} ({exc.strerror or exc}); "
                f"check {AVAFRAME_PYTHON}"
            ) from None
    if done.returncode != 0 or not answer.is_file():
        tail = logfile.read_text(errors="replace").strip().splitlines()[-3:]
        raise ScenarioError(
            f"nest.parent_avaframe: com1DFA failed (exit {done.returncode}); see {logfile}: "
            + " | ".join(tail)
        )
    return json.loads(answer.read_text())


def _write_outputs(s: Scenario, results: ResultsDirectory, simulation: str) -> float:
    """The section's hydrograph, the peak rasters, the path and the hydrograph figure;
    returns the volume (m³) through the section."""
    from nadare.analysis.figures import plot_hydrograph
    from nadare.io.gis import read_dem, read_features, write_geojson
    from nadare.simulation.diagnostics.hydrographs import HYDROGRAPH_COLUMNS

    where, peaks = results.path, _peaks(results.path)
    dem = Path(s.domain.surface.path)
    rows = section_hydrograph(
        field_steps(peaks, simulation), dem, np.array(_section(s)), s.nest.parent_segments
    )
    table = results.file(f"hydrographs/{s.nest.gate}.csv")
    table.parent.mkdir(parents=True, exist_ok=True)
    with open(table, "w", newline="") as f:
        writer = csv.DictWriter(f, HYDROGRAPH_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    features, crs = read_features(s.output.path_file) if s.output.path_file else ([], None)
    crs = read_dem(dem).crs or crs  # the DEM's, else the path's (as the child's terrain)
    (where / "rasters").mkdir(exist_ok=True)
    for result in ("pft", "pfv", "ppr"):
        source = peak_file(peaks, simulation, result)
        shutil.copy2(source, results.file(f"rasters/{result}{source.suffix}"))
        prj = source.with_suffix(".prj")
        if prj.is_file():
            shutil.copy2(prj, results.file(f"rasters/{result}.prj"))
        elif crs is not None and source.suffix == ".asc":  # com1DFA writes none
            results.file(f"rasters/{result}.prj").write_text(crs.to_wkt())
    lines = [(f.geometry, {}) for f in features if f.geometry.geom_type == "LineString"]
    if lines:
        write_geojson(results.file("path.geojson"), lines[:1], crs)
    figure = results.file(f"figures/hydrograph_{s.nest.gate}.png")
    figure.parent.mkdir(parents=True, exist_ok=True)
    plot_hydrograph(table, figure, f"com1DFA through '{s.nest.gate}' ({simulation})")
    return float(line_volume(rows)[1][-1])
