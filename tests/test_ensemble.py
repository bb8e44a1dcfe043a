"""Ensembles over uncertain inputs (issue 18): members drawn reproducibly from their
distributions, run as variants m000, m001, …, and exceedance-probability rasters
P(field > t) on the DEM's grid."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest
from terrain_inputs import plane_dem, write_scenario

from nadare.ensemble import draws, draws_csv, ensemble_scenario, probability_map, sample
from nadare.io.gis import read_dem
from nadare.io.results import ResultsDirectory
from nadare.scenario.load import ScenarioError, load_scenario
from nadare.scenario.schema import Ensemble, EnsembleInput
from nadare.variants import LocalExecutor, run_comparison

MEMBERS = 20
THRESHOLDS = {"pft": [0.05, 0.2, 0.4], "ppr": [0.1, 0.5, 1.0], "pfv": [0.5, 1.0, 2.0]}


def _scenario(tmp: Path, ensemble: dict | None, **extra) -> Path:
    """A 2 m × 2 m release on a 35° plane DEM (ASCII grid, 0.5 m cells), l0 = 0.25 m,
    0.2 s simulated (about 20 steps, < 1 s a member), with ``ensemble``."""
    dem = plane_dem(tmp / "dem.asc", 35.0, 12.0, 6.0, 0.5, origin=(500.0, 1000.0))
    square = [[501.0, 1002.0], [503.0, 1002.0], [503.0, 1004.0], [501.0, 1004.0]]
    data = {
        "name": "ens",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant", "wall_viscosity_m2_s": 0.0625},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [{"kind": "layer", "thickness_m": 0.5, "coordinates_m": square}],
        "numerics": {"spacing_m": 0.25, "end_time_s": 0.2, "max_dt_s": 0.01},
        "output": {"snapshot_interval_s": 1.0, "figures": False},
        **extra,
    }
    if ensemble is not None:
        data["ensemble"] = ensemble
    return write_scenario(tmp / "ens.toml", data)


ENSEMBLE = {
    "members": MEMBERS,
    "seed": 18,
    "inputs": [
        {"key": "release.0.thickness_m", "distribution": "uniform", "low": 0.2, "high": 0.9},
        {
            "key": "material.cohesion_pa",
            "distribution": "normal",
            "mean": 100.0,
            "std": 50.0,
            "low": 20.0,
            "high": 180.0,
        },
        {
            "key": "material.friction_angle_deg",
            "distribution": "lognormal",
            "median": 24.0,
            "sigma": 0.1,
        },
    ],
    "exceedance": THRESHOLDS,
}


@pytest.fixture(scope="module")
def ensemble_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ensemble")
    s = load_scenario(_scenario(tmp, ENSEMBLE))
    start = time.perf_counter()
    out = run_comparison(s, tmp / "out", LocalExecutor(2), threads=1)
    return s, out, time.perf_counter() - start


def test_exceedance_rasters_are_monotone_probabilities_on_the_dem_grid(ensemble_run):
    s, out, wall = ensemble_run
    print(f"{MEMBERS} members: {wall:.1f} s")
    info = json.loads((out / "ensemble.json").read_text())
    assert sorted(info["completed"]) == [f"m{k:03d}" for k in range(MEMBERS)]
    assert info["failed"] == [] and len(info["ran"]) == MEMBERS
    dem = read_dem(s.domain.surface.path)
    for field, levels in THRESHOLDS.items():
        previous = None
        for t in levels:
            entry = info["exceedance"][field][f"{t:g}"]
            assert entry["members"] == MEMBERS
            r = read_dem(out / entry["file"])
            assert entry["file"] == f"exceedance/P_{field}_gt_{t:g}.asc"
            assert r.shape == dem.shape and r.transform == dem.transform
            p = r.data
            assert np.all((p >= 0) & (p <= 1))
            # a probability is a whole number of members over MEMBERS
            np.testing.assert_allclose(p * MEMBERS, np.round(p * MEMBERS), atol=1e-4)
            if previous is not None:
                assert np.all(p <= previous + 1e-7), (field, t)
            previous = p
        assert previous is not None and info["exceedance"][field][f"{levels[0]:g}"]["max"] > 0
    # the ensemble really spreads: some cell is reached by some members, not all
    p = read_dem(out / "exceedance/P_pft_gt_0.2.asc").data
    assert np.any((p > 0) & (p < 1)) and np.any(p == 1)
    # the files are the comparison's own (listed in its manifest before written)
    owned = ResultsDirectory(out, kind="comparison")
    for name in ("ensemble.csv", "ensemble.json", "exceedance/P_pft_gt_0.05.asc"):
        assert owned.owns(name), name
    assert json.loads((out / "variants.json").read_text())["ensemble"] == "ensemble.json"


def test_members_hold_their_drawn_values_reproducibly(ensemble_run):
    s, out, _ = ensemble_run
    rows = list(csv.DictReader((out / "ensemble.csv").open()))
    assert [r["member"] for r in rows] == [f"m{k:03d}" for k in range(MEMBERS)]
    thickness = np.array([float(r["release.0.thickness_m"]) for r in rows])
    cohesion = np.array([float(r["material.cohesion_pa"]) for r in rows])
    assert np.all((thickness >= 0.2) & (thickness < 0.9))
    assert np.all((cohesion >= 20.0) & (cohesion <= 180.0))
    assert len(set(thickness)) == MEMBERS
    # the same seed draws the same members; each member's scenario holds its values
    again = draws(s.ensemble)
    np.testing.assert_array_equal(again["release.0.thickness_m"], thickness)
    assert draws_csv(s.ensemble) == (out / "ensemble.csv").read_text()
    m = load_scenario(out / "m007" / "scenario.toml")
    assert m.release[0].thickness_m == thickness[7]
    assert m.material.cohesion_pa == cohesion[7]
    assert m.ensemble is None and m.numerics.spacing_m == s.numerics.spacing_m
    other = Ensemble.model_validate({**ENSEMBLE, "seed": 19})
    assert not np.array_equal(draws(other)["release.0.thickness_m"], thickness)


def test_probability_map_draws(ensemble_run, tmp_path):
    s, out, _ = ensemble_run
    r = read_dem(out / "exceedance/P_pft_gt_0.05.asc")
    dem = read_dem(s.domain.surface.path)
    path = probability_map(tmp_path / "p.png", dem, r.data, "P(pft > 0.05 m)", "P")
    assert path.stat().st_size > 0


def test_distributions_match_their_parameters():
    rng = np.random.default_rng(0)
    n = 20000
    u = sample(EnsembleInput(key="a", distribution="uniform", low=2.0, high=4.0), n, rng)
    assert u.min() >= 2.0 and u.max() < 4.0
    assert abs(u.mean() - 3.0) < 4 * (2.0 / np.sqrt(12)) / np.sqrt(n)
    g = sample(EnsembleInput(key="a", distribution="normal", mean=10.0, std=2.0), n, rng)
    assert abs(g.mean() - 10.0) < 4 * 2.0 / np.sqrt(n)
    assert abs(g.std() - 2.0) < 0.05
    spec = EnsembleInput(key="a", distribution="normal", mean=10.0, std=2.0, low=9.0, high=14.0)
    t = sample(spec, n, rng)
    assert t.size == n and t.min() >= 9.0 and t.max() <= 14.0
    # mean of the normal truncated to [mean - σ/2, mean + 2σ]
    from scipy.stats import truncnorm

    expected = truncnorm.mean(-0.5, 2.0, loc=10.0, scale=2.0)
    assert abs(t.mean() - expected) < 4 * t.std() / np.sqrt(n)
    ln = sample(EnsembleInput(key="a", distribution="lognormal", median=3.0, sigma=0.5), n, rng)
    assert ln.min() > 0
    assert abs(np.median(ln) / 3.0 - 1) < 0.03
    assert abs(np.log(ln).std() - 0.5) < 0.02


def test_bad_ensembles_name_the_key(tmp_path):
    bad = {
        **ENSEMBLE,
        "inputs": [
            {"key": "material.cohesion", "distribution": "uniform", "low": 1.0, "high": 2.0}
        ],
    }
    s = load_scenario(_scenario(tmp_path, bad))
    with pytest.raises(ScenarioError, match=r"ensemble\.inputs\.0\.key.*'material\.cohesion'"):
        ensemble_scenario(s)
    # a list index past the end, and a key that holds a table
    for key in ("release.3.thickness_m", "material"):
        bad["inputs"][0]["key"] = key
        s = load_scenario(_scenario(tmp_path, bad))
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            ensemble_scenario(s)
    # a drawn value the key cannot take is refused before anything runs
    bad["inputs"][0] = {
        "key": "material.friction_angle_deg",
        "distribution": "uniform",
        "low": 95.0,
        "high": 99.0,
    }
    s = load_scenario(_scenario(tmp_path, bad))
    with pytest.raises(ScenarioError, match="friction_angle_deg"):
        run_comparison(s, tmp_path / "never", LocalExecutor(1))
    assert not (tmp_path / "never").exists()
    # variants and an ensemble together
    variants = [{"name": "a", "set": []}]
    with pytest.raises(ScenarioError, match="both .*variants.* and .*ensemble"):
        load_scenario(_scenario(tmp_path, ENSEMBLE, variants=variants))
    with pytest.raises(ScenarioError, match="members"):
        load_scenario(_scenario(tmp_path, {**ENSEMBLE, "members": 1}))
    with pytest.raises(ScenarioError, match=r"ensemble\.inputs\.0\.high"):
        one = {"key": "material.cohesion_pa", "distribution": "uniform", "low": 5.0}
        load_scenario(_scenario(tmp_path, {**ENSEMBLE, "inputs": [one]}))
