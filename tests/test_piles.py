"""A reduced retarding-piles case (the built-in piles-42deg, coarser and shorter): the
snow is conserved, gate counts are monotone and bounded, the reports are written."""

from __future__ import annotations

import numpy as np

from helpers import run_json, table
from nadare.io.tables import read_table
from nadare.runner import run

REDUCED = [
    "numerics.spacing_m=0.5",
    "structures.0.width_m=1.0",  # one particle across would not be a pile; porosity stays 0.5
    "structures.0.count=1",
    "numerics.end_time_s=3.2",
    "output.timeseries_interval_s=0",
    "output.snapshot_interval_s=1.0",
    "erodible.thickness_m=0.5",
]


def test_reduced_pile_case(tmp_path):
    out = run("piles-42deg", tmp_path / "piles", REDUCED, quiet=True, progress=False)
    info = run_json(out)
    assert info["status"] in ("completed", "stopped"), info["reason"]
    t = table(out)
    snow = t["fluid"] + t["deposited"] + t["erodible"] + t["lost"]
    assert np.all(snow == snow[0])
    gates = {k: np.asarray(v) for k, v in read_table(out / "gates.csv").items()}
    count = gates["pile-line_count"]
    assert np.all(np.diff(count) >= 0)
    assert count[-1] > 0  # the flow reached the piles
    assert count.max() <= snow[0]
    forces = read_table(out / "structures.csv")
    assert max(forces["piles_force"]) > 0.0
    for name in ("report.md", "report.html"):
        assert (out / name).stat().st_size > 0
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "pile-line" in html
