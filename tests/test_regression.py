"""Behaviour regression: every built-in scenario (each variant of a comparison) gives the
same timeseries, gates, structures, rasters and run.json physics as the stored outputs of
its short run (tests/data/regression, made by scripts/make_regression_data.py; the cases
and their overrides: tests/regression_cases.py).

Tolerances: rtol 1e-7, atol 1e-10. The rerun takes the same code path on one thread
(numba's reductions in one chunk, the same order of operations), so on the machine that
made the data a change that keeps behaviour gives the same numbers to the last bits
(measured: byte-identical). The margin is for rounding that a refactoring may reorder (a
sum split differently) and for another CPU of the same kind (numba compiles for the host
CPU, so the vector width and with it the order of a sum may differ), grown over the
20–100 steps; a viscosity changed by 1e-6 relative moves max_speed by ~1e-9 relative
after 100 steps, a change of physics, a parameter or the time step far more (the step
count changes). Counts, flags and text compare exactly. If the numbers drift on a very
different machine or numpy / numba / libm build, remake the data there from the
reference commit first and compare the change on that machine.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
import regression_cases as rc

RTOL = 1e-7
ATOL = 1e-10


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    data = np.array([[float(v) if v != "" else np.nan for v in r] for r in body], dtype=float)
    return head, data.reshape(len(body), len(head))


def compare_table(stored: Path, fresh: Path) -> None:
    """Same columns (less EXCLUDED_COLUMNS), same row count, each column to RTOL / ATOL
    (NaN equal to NaN)."""
    assert fresh.exists(), f"{fresh.name} was not written"
    head0, a = _read_csv(stored)
    head1, b = _read_csv(fresh)
    keep0 = [c for c in head0 if c not in rc.EXCLUDED_COLUMNS]
    keep1 = [c for c in head1 if c not in rc.EXCLUDED_COLUMNS]
    assert keep1 == keep0, f"{stored.name}: columns differ"
    assert b.shape[0] == a.shape[0], f"{stored.name}: {b.shape[0]} rows, stored {a.shape[0]}"
    for col in keep0:
        np.testing.assert_allclose(
            b[:, head1.index(col)],
            a[:, head0.index(col)],
            rtol=RTOL,
            atol=ATOL,
            equal_nan=True,
            err_msg=f"{stored.name}: column {col!r}",
        )


def compare_raster(stored: Path, fresh: Path) -> None:
    """Same driver, grid, CRS, nodata and type; the data to RTOL / ATOL."""
    assert fresh.exists(), f"rasters/{fresh.name} was not written"
    with rasterio.open(stored) as r0, rasterio.open(fresh) as r1:
        where = f"rasters/{stored.name}"
        assert (r1.driver, r1.count, r1.shape, r1.dtypes) == (
            r0.driver,
            r0.count,
            r0.shape,
            r0.dtypes,
        ), where
        assert r1.crs == r0.crs, f"{where}: CRS {r1.crs}, stored {r0.crs}"
        np.testing.assert_allclose(
            np.array(r1.transform), np.array(r0.transform), rtol=RTOL, atol=ATOL, err_msg=where
        )
        assert r1.nodata == r0.nodata, where
        np.testing.assert_allclose(
            r1.read().astype(float),
            r0.read().astype(float),
            rtol=RTOL,
            atol=ATOL,
            equal_nan=True,
            err_msg=where,
        )


def compare_physics(stored: dict, fresh: dict) -> None:
    assert sorted(fresh) == sorted(stored), "run.json: the physics entries differ"
    bad = {
        k: (fresh[k], stored[k])
        for k in stored
        if not rc.same_value(fresh[k], stored[k], RTOL, ATOL)
    }
    assert not bad, f"run.json (now, stored): {bad}"


def compare_case(stored: Path, fresh: Path) -> None:
    """Every stored output of one case against a fresh run's."""
    for table in rc.TABLES:
        if (stored / table).exists():
            compare_table(stored / table, fresh / table)
        else:
            assert not (fresh / table).exists(), f"{table} is written now, not stored"
    stored_rasters = sorted(p.name for p in (stored / "rasters").glob("*"))
    fresh_rasters = sorted(p.name for p in (fresh / "rasters").glob("*"))
    assert fresh_rasters == stored_rasters, "rasters/: other files"
    for name in stored_rasters:
        if not name.endswith(".prj"):  # a .prj is read with its .asc
            compare_raster(stored / "rasters" / name, fresh / "rasters" / name)
    compare_physics(json.loads((stored / "physics.json").read_text()), rc.read_physics(fresh))


def test_every_builtin_has_a_stored_case():
    """A new built-in (or variant) needs a case and its reference outputs; a stored case
    that is no longer a built-in is stale."""
    expected = rc.builtin_case_names()
    assert sorted(rc.CASES) == expected, "tests/regression_cases.py: CASES"
    stored = sorted(p.name for p in rc.DATA.iterdir() if p.is_dir())
    assert stored == expected, (
        "tests/data/regression: make the missing cases with scripts/make_regression_data.py"
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(rc.CASES))
def test_same_outputs_as_stored(tmp_path, name):
    stored = rc.DATA / name
    assert (stored / "physics.json").is_file(), f"{stored}: no stored outputs"
    fresh = rc.run_case(rc.CASES[name], tmp_path / name)
    compare_case(stored, fresh)
