"""Run a scenario into a results directory: wires scenario, simulation, I/O and figures."""

from __future__ import annotations

import logging
import os
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from nadare import __version__
from nadare.analysis.figures import plot_particles, plot_timeseries
from nadare.geometry.terrain_walls import TerrainBoundary
from nadare.io.checkpoint import read_checkpoint, read_state
from nadare.io.results import (
    CheckpointWriter,
    ResultsDirectory,
    SnapshotWriter,
    TimeseriesWriter,
)
from nadare.io.tables import truncate_after_step
from nadare.io.terrain_outputs import PATH_COLUMNS, TerrainWriter
from nadare.scenario.build import build_geometry, build_particles, build_step, resolve
from nadare.scenario.load import ScenarioError, load_scenario, resolved_toml, scenario_hash
from nadare.scenario.schema import Scenario
from nadare.simulation.diagnostics import max_speed
from nadare.simulation.simulation import RunSettings, Simulation, Totals
from nadare.state import Kind

log = logging.getLogger("nadare")


def _setup_logging(results: ResultsDirectory, quiet: bool) -> logging.Handler:
    log.setLevel(logging.INFO)
    handler = logging.FileHandler(results.file("run.log"))
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    if not quiet and not any(
        isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler)
        for h in log.handlers
    ):
        console = logging.StreamHandler()
        console.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
        log.addHandler(console)
    return handler


def _figure_callback(spacing: float, name: str):
    def draw(sim, index: int) -> None:
        p = sim.particles
        speed = np.sqrt((p.velocity**2).sum(axis=1))
        plot_particles(
            sim.results.file(f"figures/snapshot_{index:05d}.png"),
            p.position,
            p.kind,
            speed,
            "speed (m/s)",
            f"{name}  t = {sim.time:.3f} s",
            spacing,
        )

    return draw


class _Progress:
    """tqdm bar in simulated seconds (terminal only) and a log line every 10 %."""

    def __init__(self, end_time: float, start: float, enabled: bool) -> None:
        self.end_time = end_time
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=end_time,
                initial=start,
                unit="s(sim)",
                disable=None,
                bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}{postfix}]",
            )
        self.next_log = 0.1 * end_time * (int(start / (0.1 * end_time)) + 1)
        self.wall0 = time.perf_counter()
        self.steps0: int | None = None

    def __call__(self, sim) -> None:
        if self.steps0 is None:
            self.steps0 = sim.step - 1
        rate = (sim.step - self.steps0) / max(time.perf_counter() - self.wall0, 1e-9)
        if self.bar is not None:
            self.bar.update(sim.time - self.bar.n)
            self.bar.set_postfix_str(f"{rate:.1f} steps/s, dt={sim.dt:.2e}", refresh=False)
        if sim.time >= self.next_log - 1e-12:
            log.info(
                "t = %.4g s (%.0f %%), step %d, %.1f steps/s, max speed %.3g m/s",
                sim.time,
                100 * sim.time / self.end_time,
                sim.step,
                rate,
                max_speed(sim.particles),
            )
            self.next_log += 0.1 * self.end_time

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _run_settings(s: Scenario, geo) -> RunSettings:
    l0 = s.numerics.spacing_m
    lo, hi = geo.walls.bounds()
    margin = geo.layers * l0
    if geo.terrain is not None:
        # Particles that leave the terrain in plan are removed by the TerrainBoundary
        # before the next step; only the vertical bounds stay a failure.
        lo[:-1] -= 1e6
        hi[:-1] += 1e6
    lo = lo - margin
    hi = hi + margin
    axis = {"x": 0, "y": 1}[s.output.flow_axis]
    return RunSettings(
        end_time=s.numerics.end_time_s,
        spacing=l0,
        courant=s.numerics.courant,
        max_dt=s.numerics.max_dt_s,
        min_dt=s.numerics.min_dt_s,
        fail_courant=s.numerics.fail_courant,
        fail_speed=s.numerics.fail_speed_m_s,
        diffusion_number=s.numerics.diffusion_number,
        particle_mass=s.material.density_kg_m3 * l0**s.dimension,
        flow_axis=axis,
        front_min_fluid_neighbors=s.output.front_min_fluid_neighbors,
        bounds=(lo, hi),
        stop_kinetic_energy_fraction=s.stop.kinetic_energy_fraction,
        stop_min_flowing=s.stop.min_flowing,
        stop_not_before=s.stop.not_before_s,
    )


def _meta(sim) -> dict:
    return {
        "time": sim.time,
        "step": sim.step,
        "steps_done": sim.stepper.steps_done,
        "totals": sim.totals.to_dict(),
        "wall_time": sim.wall_time,
    }


def run(
    scenario: Scenario | str | Path,
    out: Path | None = None,
    overrides: list[str] | None = None,
    threads: int | None = None,
    max_steps: int | None = None,
    quiet: bool = False,
    progress: bool = True,
) -> Path:
    """Run a scenario (object, file or built-in name) and return its results directory.

    Everything that can be checked is checked before anything is written.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise ScenarioError("overrides apply to scenario files, not to Scenario objects")
    s = resolve(scenario)
    geo = build_geometry(s)
    particles = build_particles(s, geo)
    results = ResultsDirectory(Path(out) if out else Path("results") / s.name)
    results.prepare(fresh=True)
    results.write_text("scenario.toml", resolved_toml(s))
    return _execute(s, geo, particles, results, threads, max_steps, quiet, progress, None)


def resume(
    directory: Path,
    threads: int | None = None,
    max_steps: int | None = None,
    quiet: bool = False,
    progress: bool = True,
) -> Path:
    """Continue the run in ``directory`` from its checkpoint."""
    results = ResultsDirectory(Path(directory))
    if not results.file("checkpoint.h5").exists():
        raise ScenarioError(f"{directory}: no checkpoint.h5 to resume from")
    s = resolve(load_scenario(results.file("scenario.toml")))
    geo = build_geometry(s)
    particles, meta = read_checkpoint(results.file("checkpoint.h5"))
    truncate_after_step(results.file("timeseries.csv"), int(meta["step"]))
    return _execute(s, geo, particles, results, threads, max_steps, quiet, progress, meta)


#: Below this many particles a run uses one thread unless --threads says otherwise.
SMALL_RUN_PARTICLES = 8000


def _execute(s, geo, particles, results, threads, max_steps, quiet, progress, meta) -> Path:
    import numba

    if not threads and particles.n < SMALL_RUN_PARTICLES:
        # Small runs: a parallel region costs more than it saves, and a busy second core
        # makes numba's barriers stall (measured 100× slower on a shared 2-core machine).
        threads = 1
    numba.set_num_threads(int(threads) if threads else numba.config.NUMBA_NUM_THREADS)
    handler = _setup_logging(results, quiet)
    try:
        stepper = build_step(s, geo)
        resume_time = None if meta is None else float(meta["time"])
        snapshots = SnapshotWriter(
            results,
            s.output.snapshot_interval_s,
            _figure_callback(s.numerics.spacing_m, s.name) if s.output.figures else None,
            resume_time,
        )
        terrain = None
        if geo.terrain is not None:
            terrain = TerrainWriter(
                results,
                geo.terrain,
                s,
                s.output.timeseries_interval_s,
                append=meta is not None,
            )
        checkpoints = CheckpointWriter(
            results,
            s.output.checkpoint_interval_s,
            _meta,
            terrain.state if terrain is not None else None,
        )
        writers = [
            TimeseriesWriter(
                results,
                s.output.timeseries_interval_s,
                append=meta is not None,
                extra_columns=PATH_COLUMNS if terrain is not None else None,
            ),
            snapshots,
            checkpoints,
        ]
        if terrain is not None:
            writers.insert(0, terrain)
        bar = _Progress(s.numerics.end_time_s, resume_time or 0.0, progress and not quiet)
        boundaries = []
        if geo.terrain is not None:
            boundaries.append(TerrainBoundary(geo.terrain.walls, s.numerics.spacing_m))
        sim = Simulation(particles, stepper, _run_settings(s, geo), writers, bar, boundaries)
        sim.results = results
        if terrain is not None:
            sim.row_extras.append(terrain.path_row)
        started = datetime.now(UTC).isoformat(timespec="seconds")
        if meta is not None:
            sim.time, sim.step = float(meta["time"]), int(meta["step"])
            stepper.steps_done = int(meta["steps_done"])
            sim.totals = Totals.from_dict(meta["totals"])
            for b in boundaries:
                b.lost = sim.totals.lost
                b.corrected = sim.totals.bed_corrections
            if terrain is not None:
                terrain.restore(read_state(results.file("checkpoint.h5")))
            sim.wall_time = float(meta["wall_time"])
            for w in writers:
                w.schedule.fired(sim.time)
            log.info("resuming %s at t = %.6g s, step %d", s.name, sim.time, sim.step)
        else:
            log.info(
                "%s: %d fluid, %d wall, %d dummy particles; l0 = %g m; n0 = %.4f, λ = %.4g m²",
                s.name,
                particles.count(Kind.FLUID),
                particles.count(Kind.WALL),
                particles.count(Kind.DUMMY),
                s.numerics.spacing_m,
                geo.reference.n0_density,
                geo.reference.lambda_laplacian,
            )
        sim.status = "running"
        results.write_json("run.json", _summary(s, sim, threads, started))
        status = sim.run(max_steps=max_steps)
        if status in ("completed", "stopped"):
            if not snapshots.entries or snapshots.entries[-1][0] < sim.time - 1e-12:
                snapshots.write(sim, sim.row())
            checkpoints.save(sim)
        if terrain is not None:
            sim.terrain_summary = terrain.finish(sim)
        sim.close()
        bar.close()
        results.write_json("run.json", _summary(s, sim, threads, started))
        if s.output.figures and results.file("timeseries.csv").exists():
            plot_timeseries(results.path)
        _report(results)
        log.info(
            "%s: %s — %s (%d steps, %.1f s wall)",
            s.name,
            status,
            sim.reason,
            sim.step,
            sim.wall_time,
        )
    finally:
        log.removeHandler(handler)
        handler.close()
    return results.path


def _report(results: ResultsDirectory) -> None:
    """report.md / report.html of the run (a report that fails never loses the run)."""
    try:
        from nadare.analysis.report import write_report

        write_report(results.path)
    except Exception as exc:  # noqa: BLE001 — the results are already written
        log.warning("report not written: %s", exc)


def _summary(s: Scenario, sim: Simulation, threads, started: str) -> dict:
    p = sim.particles
    tot = sim.totals
    per = {k: v / max(tot.particle_steps, 1) * 1e6 for k, v in tot.timings.items()}
    data = {
        "nadare_version": __version__,
        "scenario": s.name,
        "scenario_sha256": scenario_hash(s),
        "status": sim.status,
        "reason": sim.reason,
        "started": started,
        "updated": datetime.now(UTC).isoformat(timespec="seconds"),
        "time_s": sim.time,
        "steps": sim.step,
        "wall_time_s": sim.wall_time,
        "threads": threads or int(os.environ.get("NUMBA_NUM_THREADS", 0)) or os.cpu_count(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
        },
        "particles": {
            "total": p.n,
            "fluid": p.count(Kind.FLUID),
            "wall": p.count(Kind.WALL),
            "dummy": p.count(Kind.DUMMY),
            "lost": tot.lost,
            "bed_corrections": tot.bed_corrections,
            "deposited": p.count(Kind.DEPOSITED),
            "erodible": p.count(Kind.ERODIBLE),
        },
        "erosion": {
            "eroded_total": tot.eroded,
            "deposited_total": tot.deposited,
            "entrained_volume": tot.eroded * s.numerics.spacing_m**s.dimension,
            "erosion": bool(s.erosion and s.erosion.erosion),
            "deposition": bool(s.erosion and s.erosion.deposition),
        },
        "stop": {
            "stopped": sim.status == "stopped",
            "time_s": sim.time if sim.status == "stopped" else None,
            "reason": sim.reason if sim.status == "stopped" else None,
            "peak_kinetic_energy": tot.peak_kinetic_energy,
        },
        "timings_s": tot.timings,
        "us_per_particle_step": per,
        "projection": {
            "mode": s.numerics.projection,
            "mean_sweeps": tot.coupling_iterations / max(tot.steps, 1),
            "surface_pressure": s.numerics.surface_pressure,
            "shear_rate_velocity": s.numerics.shear_rate_velocity,
        },
        "pressure_solver": {
            "mean_iterations": tot.iterations / max(tot.steps, 1),
            "max_iterations": tot.max_iterations,
            "unconverged_steps": tot.unconverged_steps,
        },
        "collisions": tot.collisions,
        "viscous_solver": {
            "mode": s.numerics.viscous,
            "operator": s.numerics.viscous_operator,
            "wall_viscosity": s.numerics.wall_viscosity,
            "mean_iterations": tot.viscous_iterations / max(tot.steps, 1),
        },
        "viscosity_capped_particle_steps": tot.viscosity_capped,
        "interior_density_ratio": {
            "first": tot.density_ratio_first,
            "last": tot.density_ratio_last,
            "drift": tot.density_ratio_last - tot.density_ratio_first,
            "min": tot.density_ratio_min,
            "max": tot.density_ratio_max,
        },
    }
    if getattr(sim, "terrain_summary", None) is not None:
        data["terrain"] = sim.terrain_summary
    if sim.failure is not None:
        data["failure"] = {
            "step": sim.failure.step,
            "time_s": sim.failure.time,
            "reason": sim.failure.reason,
        }
    return data
