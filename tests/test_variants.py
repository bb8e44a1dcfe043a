"""Variants run through the executor interface: local worker processes and a Dask
LocalCluster give the same results; finished variants are skipped on a rerun."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import run_json, table
from nadare.scenario.load import builtin_text, load_scenario
from nadare.variants import LocalExecutor, default_workers, expand, run_comparison

VARIANTS = """
[[variants]]
name = "coarse"
set = ["numerics.spacing_m=0.025"]

[[variants]]
name = "viscous"
set = ["numerics.spacing_m=0.025", "material.viscosity_m2_s=0.001"]
"""


def tiny(tmp_path):
    text = builtin_text("dambreak-2d").replace("end_time_s = 0.2", "end_time_s = 0.03")
    text = text.replace("[output]", "[output]\nfigures = false")
    path = tmp_path / "tiny.toml"
    path.write_text(text + VARIANTS)
    return load_scenario(path)


def test_variants_expand_with_their_overrides(tmp_path):
    s = tiny(tmp_path)
    names = [(n, v.name, v.numerics.spacing_m, v.material.viscosity_m2_s) for n, v in expand(s)]
    assert names == [
        ("coarse", "dambreak-2d-coarse", 0.025, 1e-6),
        ("viscous", "dambreak-2d-viscous", 0.025, 1e-3),
    ]


def test_gully_bingham_variant_unsets_the_stop_criterion():
    """--set key=none removes the key: the Bingham-only gully runs to end_time_s (the
    paper's "never stops" needs the run to go on), the full model keeps its stop."""
    variants = dict(expand(load_scenario("gully-terrain")))
    assert variants["full"].stop.kinetic_energy_fraction == 0.01
    assert variants["bingham"].stop.kinetic_energy_fraction is None
    assert variants["bingham"].stop.not_before_s == variants["full"].stop.not_before_s
    assert variants["bingham"].material.rheology == "bingham"


def test_dask_cluster_gives_the_local_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    from nadare.variants import DaskExecutor

    s = tiny(tmp_path)
    ended: list[str] = []
    local = run_comparison(
        s, tmp_path / "local", LocalExecutor(workers=2), threads=1, on_done=ended.append
    )
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = run_comparison(
            s, tmp_path / "dask", DaskExecutor(client), threads=1, on_done=ended.append
        )
    # each executor reports every variant once as it ends
    assert sorted(Path(d).relative_to(tmp_path).as_posix() for d in ended) == [
        "dask/coarse",
        "dask/viscous",
        "local/coarse",
        "local/viscous",
    ]
    for name in ("coarse", "viscous"):
        a, b = run_json(local / name), run_json(remote / name)
        assert a["status"] == b["status"] == "completed"
        assert a["scenario_sha256"] == b["scenario_sha256"]
        ta, tb = table(local / name), table(remote / name)
        for column in ("t", "max_speed", "kinetic_energy", "front"):
            np.testing.assert_array_equal(ta[column], tb[column])
    # the two variants really differ
    assert not np.array_equal(
        table(local / "coarse")["kinetic_energy"], table(local / "viscous")["kinetic_energy"]
    )
    assert (remote / "report.html").exists() and (local / "report.md").exists()
    assert json.loads((remote / "variants.json").read_text())["executor"] == "DaskExecutor"
    # rerun: both variants are found finished and skipped
    again = run_comparison(s, tmp_path / "local", LocalExecutor(workers=2), threads=1)
    assert json.loads((again / "variants.json").read_text())["ran"] == []


def test_default_workers_keep_every_core_busy(monkeypatch):
    """cores + 1 processes, never more than the variants: with 3 variants on 2 cores no
    core idles while the last one runs alone."""
    monkeypatch.setattr("nadare.variants.os.cpu_count", lambda: 2)
    assert [default_workers(k) for k in (1, 2, 3, 5, 12)] == [1, 2, 3, 3, 3]
    monkeypatch.setattr("nadare.variants.os.cpu_count", lambda: None)
    assert default_workers(4) == 2
