"""Nested runs ([nest], docs/nesting.md): run the parent scenario, or reuse a finished
run of exactly it, and drive the child's inflow with the hydrograph of the parent's gate.

The parent's results directory is ``nest.parent_out`` or, by default, beside the
child's: ``<child's folder>/../<parent name>-<hash>`` (the first 12 hex digits of the
resolved parent's SHA-256), so that every child and every variant of a child with the
same parent shares one parent run.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from nadare.io.results import read_run_json
from nadare.scenario.build import resolve
from nadare.scenario.load import ScenarioError, load_scenario, scenario_hash
from nadare.scenario.schema import Scenario
from nadare.scenario.terrain import build_surface
from nadare.simulation.simulation import FINISHED

log = logging.getLogger("nadare")


def parent_scenario(s: Scenario) -> Scenario:
    """The parent of a nested scenario, with its overrides (raises ScenarioError)."""
    nest = s.nest
    source = nest.parent_file or nest.parent_builtin
    parent = load_scenario(source, list(nest.parent_set))
    gates = {g.name: g for g in parent.gates}
    gate = gates.get(nest.gate)
    if gate is None or not gate.hydrograph_segments:
        raise ScenarioError(
            f"nest.gate: the parent ({source}) has no gate {nest.gate!r} with "
            "hydrograph_segments > 0 (add it, or set it with nest.parent_set)"
        )
    if parent.dimension != s.dimension:
        raise ScenarioError(f"nest: the parent is {parent.dimension}D, this run {s.dimension}D")
    return parent


def parent_directory(s: Scenario, parent: Scenario, child_out: Path) -> Path:
    """Where the parent's results are (nest.parent_out, or beside the child's)."""
    if s.nest.parent_out:
        return Path(s.nest.parent_out)
    digest = scenario_hash(resolve(parent))[:12]
    return Path(child_out).parent / f"{parent.name}-{digest}"


def prepare(s: Scenario, child_out: Path, run_parent: Callable[[Scenario, Path], Path]) -> Scenario:
    """The child scenario with its nested inflow reading the parent's hydrograph; the
    parent is run with ``run_parent(parent, directory)`` unless its directory holds a
    finished run of it already."""
    if s.nest is None:
        return s
    build_surface(s)  # the child's terrain and window are sound before the parent runs
    if s.nest.parent_avaframe is not None:
        from nadare import nest_avaframe

        return _fed(s, nest_avaframe.prepare(s, child_out))
    parent = parent_scenario(s)
    where = parent_directory(s, parent, child_out)
    info = read_run_json(where)
    same = info.get("scenario_sha256") == scenario_hash(resolve(parent))
    if same and info.get("status") in FINISHED:
        log.info("nest: reusing the parent's finished run in %s", where)
    else:
        log.info("nest: running the parent %s into %s", parent.name, where)
        run_parent(parent, where)
        status = read_run_json(where).get("status")
        if status not in FINISHED:
            raise ScenarioError(f"nest: the parent run in {where} ended {status}; see its run.log")
    return _fed(s, where)


def _fed(s: Scenario, where: Path) -> Scenario:
    """The child with its nested inflow reading hydrographs/<gate>.csv of the parent's
    results directory ``where``."""
    hydrograph = where / "hydrographs" / f"{s.nest.gate}.csv"
    if not hydrograph.is_file():
        raise ScenarioError(f"nest: the parent run wrote no {hydrograph}")
    child = s.model_copy(deep=True)
    child.nest.parent_out = str(where.resolve())  # so that reruns and variants find it
    for f in child.inflows:
        if f.name == s.nest.inflow:
            f.hydrograph_file = str(hydrograph.resolve())
    return child
