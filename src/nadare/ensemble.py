"""Ensembles over uncertain inputs: members drawn from distributions, run as variants,
and exceedance-probability rasters of their peak fields (docs/ensemble.md).

A scenario's ``[ensemble]`` names inputs (dotted ``--set`` keys) and their distributions;
:func:`draw_members` draws ``members`` values of each with
``numpy.random.default_rng(seed)`` (input by input, in the order they are listed) and
turns member k into the variant ``m<k>`` (zero-padded, e.g. ``m007``) whose overrides
set the drawn values. :func:`ensemble_scenario` puts those variants into the scenario,
so that :func:`nadare.variants.run_comparison` runs each member into ``OUT/m<k>/``;
after the runs :func:`write_ensemble` writes ``OUT/ensemble.csv`` (the draws),
``OUT/exceedance/P_<field>_gt_<t>.<asc|tif>`` (the fraction of the completed members
whose peak raster exceeds t at the cell), their maps in ``OUT/figures/`` and
``OUT/ensemble.json``.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from nadare.io.results import ResultsDirectory, read_run_status
from nadare.scenario.load import ScenarioError, apply_overrides, format_error
from nadare.scenario.schema import Ensemble, EnsembleInput, Scenario, Variant
from nadare.simulation.simulation import FINISHED

log = logging.getLogger("nadare")

#: Units of the fields whose exceedance an ensemble can map (the member rasters').
FIELD_UNITS = {"ppr": "kPa", "pft": "m", "pfv": "m/s", "deposit": "m"}
#: Class limits of the probability maps (below the first not drawn; the last: P = 1).
PROBABILITY_LEVELS = (0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)
#: Rejection rounds of a truncated normal before giving up (each draws ≥ 1000 values).
MAX_ROUNDS = 10_000


def member_name(k: int, members: int) -> str:
    """The variant name of member ``k``: m000, m001, … (at least 3 digits)."""
    return f"m{k:0{max(3, len(str(members - 1)))}d}"


def sample(spec: EnsembleInput, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` draws of ``spec``'s distribution (in the key's unit) from ``rng``.

    uniform: ``rng.uniform(low, high)``; normal: ``mean + std·N(0, 1)``, draws outside
    [low, high] (where given) rejected and drawn again; lognormal: ``median·exp(sigma·N)``.
    """
    if spec.distribution == "uniform":
        return rng.uniform(spec.low, spec.high, n)
    if spec.distribution == "lognormal":
        return rng.lognormal(np.log(spec.median), spec.sigma, n)
    lo = -np.inf if spec.low is None else spec.low
    hi = np.inf if spec.high is None else spec.high
    out = np.empty(0)
    for _ in range(MAX_ROUNDS):
        x = rng.normal(spec.mean, spec.std, max(n, 1000) if out.size else n)
        out = np.concatenate([out, x[(x >= lo) & (x <= hi)]])
        if out.size >= n:
            return out[:n]
    raise ScenarioError(
        f"ensemble input {spec.key!r}: the truncated normal drew too few values inside "
        f"[{spec.low}, {spec.high}]"
    )


def draws(ensemble: Ensemble) -> dict[str, np.ndarray]:
    """key -> the ``members`` drawn values, reproducible from ``seed`` (inputs drawn one
    after the other in the order they are listed)."""
    rng = np.random.default_rng(ensemble.seed)
    return {spec.key: sample(spec, ensemble.members, rng) for spec in ensemble.inputs}


def _typical(spec: EnsembleInput) -> float:
    """A value inside the distribution (to check that the key takes a number)."""
    if spec.distribution == "uniform":
        return 0.5 * (spec.low + spec.high)
    if spec.distribution == "lognormal":
        return spec.median
    lo = -np.inf if spec.low is None else spec.low
    hi = np.inf if spec.high is None else spec.high
    return float(np.clip(spec.mean, lo, hi))


def _base_data(scenario: Scenario) -> dict:
    data = scenario.model_dump(mode="json", exclude_none=True)
    data.pop("variants", None)
    data.pop("ensemble", None)
    return data


def check_keys(scenario: Scenario) -> None:
    """Every input key names a number of the scenario: it exists (a default counts) and
    the scenario with a typical drawn value set there validates. Raises
    :class:`ScenarioError` naming ``ensemble.inputs.<i>.key`` and the key."""
    full = scenario.model_dump(mode="json")
    base = _base_data(scenario)
    for i, spec in enumerate(scenario.ensemble.inputs):
        where = f"'ensemble.inputs.{i}.key' = {spec.key!r}"
        node: Any = full
        for depth, part in enumerate(spec.key.split(".")):
            here = ".".join(spec.key.split(".")[:depth]) or "the scenario"
            if isinstance(node, dict) and part in node:
                node = node[part]
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                raise ScenarioError(
                    f"{where}: not a key of the scenario ({here} has no {part!r}; keys are "
                    "dotted as --set takes them, e.g. material.cohesion_pa or "
                    "release.0.thickness_m)"
                )
        if node is not None and (isinstance(node, bool) or not isinstance(node, int | float)):
            held = {dict: "a table", list: "a list", str: "a string", bool: "a boolean"}
            what = held.get(type(node), type(node).__name__)
            raise ScenarioError(f"{where}: holds {what}, not a number to draw")
        item = f"{spec.key}={_typical(spec)!r}"
        data = apply_overrides(copy.deepcopy(base), [item], where)
        try:
            Scenario.model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(format_error(exc, where)) from None


def draw_members(scenario: Scenario) -> list[Variant]:
    """The members of ``scenario``'s ensemble as variants m000, m001, …, each setting
    its drawn values (``key=value`` overrides, the exact floats); the keys are checked
    first (:func:`check_keys`)."""
    ensemble = scenario.ensemble
    if ensemble is None:
        raise ScenarioError(f"scenario {scenario.name!r} has no [ensemble]")
    check_keys(scenario)
    values = draws(ensemble)
    out = []
    for k in range(ensemble.members):
        overrides = [f"{key}={float(v[k])!r}" for key, v in values.items()]
        out.append(
            Variant(
                name=member_name(k, ensemble.members),
                set=overrides,
                description=f"ensemble member {k}: {', '.join(overrides)}",
            )
        )
    return out


def ensemble_variants(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """(name, member scenario) per member: the base scenario with the drawn values."""
    from nadare.scenario.load import expand_variants

    return expand_variants(member_base(ensemble_scenario(scenario)))


def ensemble_scenario(scenario: Scenario) -> Scenario:
    """A copy of ``scenario`` whose variants are its ensemble's members (the ensemble is
    kept, so that :func:`nadare.variants.run_comparison` writes the exceedance rasters);
    the draw is reproducible, so calling this again gives the same members."""
    return scenario.model_copy(update={"variants": draw_members(scenario)})


def member_base(scenario: Scenario) -> Scenario:
    """``scenario`` without its ensemble (what each member runs, with its overrides)."""
    return scenario.model_copy(update={"ensemble": None})


def draws_csv(ensemble: Ensemble) -> str:
    """ensemble.csv: a header ``member,<key>,…`` and one row per member (the exact
    drawn values, in each key's unit)."""
    values = draws(ensemble)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["member", *values])
    for k in range(ensemble.members):
        w.writerow(
            [member_name(k, ensemble.members), *(repr(float(v[k])) for v in values.values())]
        )
    return buf.getvalue()


def _raster_of(run: Path, field: str) -> Path | None:
    files = [
        p for p in sorted((run / "rasters").glob(f"{field}.*")) if p.suffix in (".asc", ".tif")
    ]
    return files[0] if files else None


def exceedance(
    runs: dict[str, Path], thresholds: dict[str, list[float]]
) -> tuple[Any, dict[str, dict[float, np.ndarray]], dict[str, list[str]]]:
    """P(field > t) per cell over the members in ``runs`` (name -> run directory) that
    finished (completed or stopped): the number of them whose rasters/<field>.* value
    exceeds t at the cell over their number; NaN where the grid has no data.

    Returns the grid (the first member's raster, a :class:`~nadare.geometry.grid.Raster`),
    field -> t -> probability array, and field -> the members counted. Members whose
    raster is missing or on another grid are left out of that field (logged)."""
    from nadare.io.gis import GisError, read_dem

    done = [n for n, d in runs.items() if read_run_status(d).get("status") in FINISHED]
    like = None
    probabilities: dict[str, dict[float, np.ndarray]] = {}
    counted: dict[str, list[str]] = {}
    for field, levels in thresholds.items():
        t = np.asarray(levels, dtype=np.float64)
        counts = None
        counted[field] = []
        for name in done:
            path = _raster_of(Path(runs[name]), field)
            if path is None:
                log.warning("member %s: no rasters/%s.*, left out of P(%s > t)", name, field, field)
                continue
            try:
                raster = read_dem(path)
            except GisError as exc:
                log.warning("member %s: %s, left out of P(%s > t)", name, exc, field)
                continue
            if like is None:
                like = raster
            if raster.shape != like.shape or raster.transform != like.transform:
                log.warning("member %s: %s is on another grid, left out", name, path)
                continue
            data = np.nan_to_num(raster.data, nan=-np.inf)  # no data exceeds nothing
            hit = data[None, :, :] > t[:, None, None]
            counts = hit.astype(np.int64) if counts is None else counts + hit
            counted[field].append(name)
        if counts is None:
            continue
        nodata = ~np.isfinite(like.data)
        p = counts / len(counted[field])
        p[:, nodata] = np.nan
        probabilities[field] = {float(v): p[i] for i, v in enumerate(t)}
    return like, probabilities, counted


def raster_stem(field: str, threshold: float) -> str:
    """P_<field>_gt_<t>, t written as %g (P_ppr_gt_30, P_pft_gt_0.5)."""
    return f"P_{field}_gt_{threshold:g}"


def _background(scenario: Scenario, like):
    """The DEM on ``like``'s grid for the maps' hillshade (a flat grid for analytic
    terrain or when the grids differ)."""
    from nadare.geometry.grid import Raster
    from nadare.io.gis import GisError, read_dem

    surface = getattr(scenario.domain, "surface", None)
    if surface is not None and surface.kind == "dem":
        try:
            dem = read_dem(surface.path, surface.crop_m)
            if dem.shape == like.shape and dem.transform == like.transform:
                return dem
        except (GisError, AttributeError):
            pass
    flat = np.where(np.isfinite(like.data), 0.0, np.nan)
    return Raster(flat, like.transform, like.crs, like.driver)


def probability_map(path, dem, probability: np.ndarray, title: str, label: str) -> Path:
    """A map of an exceedance probability (0–1, classes PROBABILITY_LEVELS; cells below
    the first class not drawn) over the hillshade of ``dem``, zoomed to where P > 0."""
    from nadare.analysis.maps import flow_view, plot_map

    shown = np.where(probability > 0, probability, np.nan)
    view = flow_view(dem, np.nan_to_num(probability) > 0)
    return plot_map(
        path, dem, shown, title, label, view=view, cmap="YlOrRd", levels=list(PROBABILITY_LEVELS)
    )


def write_ensemble(
    results: ResultsDirectory, scenario: Scenario, runs: dict[str, Path], ran: list[str]
) -> dict[str, Any]:
    """After the members ran: ensemble.csv, exceedance/P_<f>_gt_<t>.<asc|tif>, their maps
    (figures/P_<f>_gt_<t>.png, when output.figures) and ensemble.json in ``results``
    (each registered in its manifest before it is written); returns ensemble.json's
    content. ``runs``: member name -> run directory; ``ran``: the members run now."""
    from nadare.io.gis import write_raster

    ensemble = scenario.ensemble
    results.write_text("ensemble.csv", draws_csv(ensemble))
    status = {n: read_run_status(d).get("status", "not run") for n, d in runs.items()}
    like, probabilities, counted = exceedance(runs, ensemble.exceedance)
    files: dict[str, dict[str, Any]] = {}
    dem = _background(scenario, like) if like is not None and scenario.output.figures else None
    ext = ".asc" if like is not None and like.driver == "AAIGrid" else ".tif"
    for field, by_t in probabilities.items():
        unit = FIELD_UNITS[field]
        for t, p in by_t.items():
            stem = raster_stem(field, t)
            name = f"exceedance/{stem}{ext}"
            path = results.file(name)
            if ext == ".asc" and like.crs is not None:
                results.file(f"exceedance/{stem}.prj")
            what = f"P({field} > {t:g} {unit})"
            write_raster(path, p, like, description=f"probability {what}", units="1")
            entry = {"file": name, "threshold": t, "unit": unit, "members": len(counted[field])}
            entry["max"] = float(np.nanmax(p, initial=0.0))
            if dem is not None:
                figure = f"figures/{stem}.png"
                try:
                    probability_map(results.file(figure), dem, p, f"{scenario.name}: {what}", what)
                    entry["figure"] = figure
                except Exception as exc:  # noqa: BLE001 — a map must never lose the rasters
                    log.warning("%s: map not drawn (%s)", figure, exc)
            files.setdefault(field, {})[f"{t:g}"] = entry
    values = draws(ensemble)
    summary = {
        "members": ensemble.members,
        "seed": ensemble.seed,
        "inputs": [spec.model_dump(exclude_none=True) for spec in ensemble.inputs],
        "drawn": {
            member_name(k, ensemble.members): {key: float(v[k]) for key, v in values.items()}
            for k in range(ensemble.members)
        },
        "ran": ran,
        "completed": [n for n, s in status.items() if s in FINISHED],
        "failed": [n for n, s in status.items() if s == "failed"],
        "not_completed": {n: s for n, s in status.items() if s not in FINISHED},
        "probability": "P(f > t) at a cell = members whose rasters/f value exceeds t there "
        "/ members that completed (with that raster)",
        "exceedance": files,
    }
    results.write_text("ensemble.json", json.dumps(summary, indent=2) + "\n")
    return summary
