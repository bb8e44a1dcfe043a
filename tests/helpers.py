"""Small helpers shared by the simulation tests."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from nadare.io.checkpoint import read_checkpoint
from nadare.io.tables import read_table
from nadare.io.vtk import read_vtu


def run_json(path: Path) -> dict:
    return json.loads((Path(path) / "run.json").read_text())


def table(path: Path, name: str = "timeseries.csv") -> dict[str, np.ndarray]:
    """A results directory's table (timeseries.csv unless named) as arrays by column."""
    return {k: np.asarray(v) for k, v in read_table(Path(path) / name).items()}


def csv_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a CSV file as dicts of strings (hydrographs/<gate>.csv …)."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def snapshot(path: Path, index: int):
    return read_vtu(Path(path) / "snapshots" / f"particles_{index:05d}.vtu")


def final_state(path: Path):
    """(ids, positions, velocities, pressures) of the final checkpoint, sorted by id."""
    particles, meta = read_checkpoint(Path(path) / "checkpoint.h5")
    order = np.argsort(particles.id)
    return (
        particles.id[order],
        particles.position[order],
        particles.velocity[order],
        particles.pressure[order],
        meta,
    )


def cheap_zoom_parent(spacing_m: float = 0.5, end_time_s: float = 2.2) -> str:
    """A ``--set`` item that makes piles-42deg-zoom's parent cheap: its own parent_set,
    plus a coarser l0 and an end time just past the front's arrival at the feed (~1.7 s)."""
    import tomli_w

    from nadare.scenario.load import load_scenario

    parent_set = load_scenario("piles-42deg-zoom").nest.parent_set
    parent_set += [f"numerics.spacing_m={spacing_m}", f"numerics.end_time_s={end_time_s}"]
    return "nest.parent_set=" + tomli_w.dumps({"v": parent_set}).removeprefix("v = ").strip()


#: Built-ins that read data a clone does not carry: avakot-dam reads AvaFrame's avaKot
#: directory from ../shared (test_builtin_scenarios.py tests its error instead).
EXTERNAL_DATA = ("avakot-dam",)
