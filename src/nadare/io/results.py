"""The results directory of a run (SPEC §6) and the writers that fill it.

Layout::

    scenario.toml   resolved scenario (every default written out)
    run.json        version, scenario hash, status and reason, counts, timings
    run.log         the log
    timeseries.csv  one row per step (or per timeseries_interval_s)
    particles.pvd   ParaView collection of snapshots/particles_NNNNN.vtu
    figures/        PNG snapshots and time-series plots
    checkpoint.h5   latest checkpoint (for --resume)
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nadare.io.checkpoint import write_checkpoint
from nadare.io.tables import CsvTable
from nadare.io.vtk import write_pvd, write_vtu
from nadare.simulation.schedule import TimeInterval

TIMESERIES_COLUMNS = [
    "t",
    "step",
    "dt",
    "fluid",
    "max_speed",
    "kinetic_energy",
    "front",
    "max_pressure",
    "cg_iterations",
    "cg_residual",
    "surface",
    "density_ratio",
    "max_shear_rate",
    "viscosity_capped",
    "viscous_iterations",
    "deposited",
    "erodible",
    "eroded_total",
    "deposited_total",
    "entrained_volume",
    "lost",
]


class ResultsDirectory:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def prepare(self, fresh: bool) -> None:
        """Create the folder; a fresh run clears what a previous run left there."""
        if fresh and self.path.exists():
            for child in ("snapshots", "figures"):
                shutil.rmtree(self.path / child, ignore_errors=True)
            for f in self.path.glob("*"):
                if f.is_file():
                    f.unlink()
        (self.path / "snapshots").mkdir(parents=True, exist_ok=True)
        (self.path / "figures").mkdir(parents=True, exist_ok=True)

    def file(self, name: str) -> Path:
        return self.path / name

    def write_text(self, name: str, text: str) -> None:
        tmp = self.path / (name + ".tmp")
        tmp.write_text(text)
        tmp.replace(self.path / name)

    def write_json(self, name: str, data: dict[str, Any]) -> None:
        text = json.dumps(_finite(data), indent=2, default=_json_default, allow_nan=False)
        self.write_text(name, text + "\n")

    def read_json(self, name: str) -> dict[str, Any]:
        return json.loads((self.path / name).read_text())


def _finite(obj):
    """Non-finite floats become null (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating) and not np.isfinite(obj):
        return None
    return obj


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(type(obj))


class TimeseriesWriter:
    def __init__(
        self,
        results: ResultsDirectory,
        interval: float,
        append: bool,
        extra_columns: list[str] | None = None,
    ) -> None:
        self.schedule = TimeInterval(interval, exact=False)
        columns = TIMESERIES_COLUMNS + list(extra_columns or [])
        self.table = CsvTable(results.file("timeseries.csv"), columns, append)

    def write(self, sim, row: dict[str, float]) -> None:
        self.table.write(row)

    def close(self) -> None:
        self.table.close()


class SnapshotWriter:
    """VTU snapshots + particles.pvd; ``on_snapshot(sim, index)`` may draw a figure."""

    def __init__(
        self,
        results: ResultsDirectory,
        interval: float,
        on_snapshot: Callable | None = None,
        resume_time: float | None = None,
    ) -> None:
        self.results = results
        self.schedule = TimeInterval(interval)
        self.on_snapshot = on_snapshot
        self.entries: list[tuple[float, str]] = []
        if resume_time is not None:
            self.entries = [
                e for e in read_pvd(results.file("particles.pvd")) if e[0] <= resume_time + 1e-12
            ]

    def write(self, sim, row: dict[str, float]) -> None:
        p = sim.particles
        index = len(self.entries)
        name = f"snapshots/particles_{index:05d}.vtu"
        speed = np.sqrt((p.velocity**2).sum(axis=1))
        write_vtu(
            self.results.file(name),
            p.position,
            {
                "velocity": p.velocity,
                "speed": speed,
                "pressure": p.pressure,
                "kind": p.kind,
                "id": p.id,
            },
        )
        self.entries.append((sim.time, name))
        write_pvd(self.results.file("particles.pvd"), self.entries)
        if self.on_snapshot is not None:
            self.on_snapshot(sim, index)

    def close(self) -> None:
        pass


def read_pvd(path: Path) -> list[tuple[float, str]]:
    if not Path(path).exists():
        return []
    text = Path(path).read_text()
    return [(float(t), f) for t, f in re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', text)]


class CheckpointWriter:
    def __init__(
        self,
        results: ResultsDirectory,
        interval: float,
        meta: Callable[[Any], dict[str, Any]],
        state: Callable[[], dict[str, np.ndarray]] | None = None,
    ) -> None:
        self.results = results
        self.schedule = TimeInterval(interval)
        self.meta = meta
        self.state = state

    def write(self, sim, row: dict[str, float]) -> None:
        if sim.step == 0:
            return
        self.save(sim)

    def save(self, sim) -> None:
        write_checkpoint(
            self.results.file("checkpoint.h5"),
            sim.particles,
            self.meta(sim),
            self.state() if self.state is not None else None,
        )

    def close(self) -> None:
        pass
