"""Run a scenario into a results directory: wires scenario, simulation, I/O and figures."""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from nadare import __version__
from nadare.analysis.figures import plot_particles, plot_timeseries
from nadare.geometry.outflow import TankOutflow
from nadare.geometry.terrain_walls import TerrainBoundary
from nadare.geometry.walls import BoxTank
from nadare.interrupt import StopRequest
from nadare.io.checkpoint import CheckpointError, read_latest
from nadare.io.results import (
    CheckpointWriter,
    ResultsDirectory,
    ResultsError,
    SnapshotWriter,
    TimeseriesWriter,
)
from nadare.io.tables import truncate_after_step, truncate_after_time
from nadare.io.terrain_outputs import PATH_COLUMNS, TerrainWriter
from nadare.scenario.build import (
    Geometry,
    build_particles,
    build_step,
    check_scenario,
    resolve,
)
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
    if geo.terrain is not None or isinstance(geo.walls, BoxTank):
        # Particles that leave the terrain or go over an open tank's walls in plan are
        # removed by the boundary (_boundaries) before the next step; only the vertical
        # bounds stay a failure.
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
        fail_unconverged=s.numerics.on_unconverged == "fail",
    )


def _meta(s: Scenario):
    """What a checkpoint records besides the arrays (the scenario hash guards resume)."""
    digest = scenario_hash(s)

    def meta(sim) -> dict:
        return {
            "time": sim.time,
            "step": sim.step,
            "steps_done": sim.stepper.steps_done,
            "totals": sim.totals.to_dict(),
            "wall_time": sim.wall_time,
            "scenario_sha256": digest,
        }

    return meta


def check(scenario: Scenario) -> list[tuple[str, Scenario, Geometry]]:
    """Every check that ``run`` makes before it touches a results directory, for the
    scenario and each of its variants; returns (name, resolved scenario, geometry) per
    run (name "" for a scenario without variants). Raises :class:`ScenarioError`
    naming the key (and the variant)."""
    from nadare.variants import expand

    runs = expand(scenario) if scenario.variants else [("", scenario)]
    out = []
    for name, sc in runs:
        s = resolve(sc)
        try:
            geo = check_scenario(s)
        except ScenarioError as exc:
            if name:
                raise ScenarioError(f"variant '{name}': {exc}") from None
            raise
        out.append((name, s, geo))
    return out


def default_out(s: Scenario) -> Path:
    """results/NAME (the scenario's name is a single path component: schema)."""
    return Path("results") / s.name


def run(
    scenario: Scenario | str | Path,
    out: Path | None = None,
    overrides: list[str] | None = None,
    threads: int | None = None,
    max_steps: int | None = None,
    quiet: bool = False,
    progress: bool = True,
    overwrite: bool = False,
    stop: StopRequest | None = None,
) -> Path:
    """Run a scenario (object, file or built-in name) and return its results directory.

    Everything that can be checked is checked before the results directory is touched;
    then the directory is claimed (refused if it holds files nadare did not write,
    unless ``overwrite``, or if another run holds it) and the previous run's files are
    replaced. ``stop``: polled once per step (signals, a comparison's stop).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise ScenarioError("overrides apply to scenario files, not to Scenario objects")
    s = resolve(scenario)
    geo = check_scenario(s)
    stepper = build_step(s, geo)
    particles = build_particles(s, geo)
    results = ResultsDirectory(Path(out) if out else default_out(s))
    results.claim(overwrite)
    try:
        results.prepare(fresh=True)
        results.write_text("scenario.toml", resolved_toml(s))
        return _execute(
            s, geo, particles, stepper, results, threads, max_steps, quiet, progress, None, stop
        )
    finally:
        results.release()


FINISHED = ("completed", "stopped")


def resume(
    directory: Path,
    threads: int | None = None,
    max_steps: int | None = None,
    quiet: bool = False,
    progress: bool = True,
    force: bool = False,
    stop: StopRequest | None = None,
) -> Path:
    """Continue the run in ``directory`` from its newest readable checkpoint.

    Refuses a scenario.toml that no longer matches the checkpoint's scenario hash unless
    ``force``; a finished run is left as it is."""
    directory = Path(directory)
    if not (directory / "scenario.toml").is_file():
        raise ScenarioError(
            f"--resume {directory}: not a nadare results directory (no scenario.toml)"
        )
    info = _read_run_json(directory)
    if info.get("status") in FINISHED:
        log.info("%s: the run has finished (%s); nothing to resume", directory, info["status"])
        return directory
    s = resolve(load_scenario(directory / "scenario.toml"))
    try:
        ckpt = read_latest(directory)
    except CheckpointError as exc:
        raise ScenarioError(f"--resume: {exc}; start the run again without --resume") from None
    stored = ckpt.meta.get("scenario_sha256")
    now = scenario_hash(s)
    if stored is None:
        log.warning(
            "%s: the checkpoint has no scenario hash (an older nadare): not checked", directory
        )
    if stored and stored != now and not force:
        raise ScenarioError(
            f"--resume {directory}: scenario.toml was changed after the checkpoint was written "
            f"(scenario hash {now[:12]}…, checkpoint {stored[:12]}…); restore it, or pass "
            "--force to continue with the changed scenario"
        )
    if stored and stored != now:
        log.warning("%s: resuming with a changed scenario.toml (--force)", directory)
    geo = check_scenario(s)
    stepper = build_step(s, geo)
    if ckpt.particles.dim != s.dimension:
        raise ScenarioError(f"--resume {directory}: the checkpoint is {ckpt.particles.dim}D")
    results = ResultsDirectory(directory)
    results.claim(overwrite=True)  # resuming deletes nothing, whatever else is there
    try:
        step, t = int(ckpt.meta["step"]), float(ckpt.meta["time"])
        truncate_after_step(results.file("timeseries.csv"), step)
        for name in TERRAIN_TABLES:
            truncate_after_time(results.path / name, t)
        return _execute(
            s,
            geo,
            ckpt.particles,
            stepper,
            results,
            threads,
            max_steps,
            quiet,
            progress,
            ckpt,
            stop,
        )
    finally:
        results.release()


def _read_run_json(directory: Path) -> dict:
    try:
        data = json.loads((Path(directory) / "run.json").read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


#: Tables of terrain runs with a row per output interval (column t), cut on resume.
TERRAIN_TABLES = ("gates.csv", "structures.csv")

#: Below this many particles a run uses one thread unless --threads says otherwise.
SMALL_RUN_PARTICLES = 8000


def _set_threads(threads: int | None, n: int) -> int | None:
    import numba

    if not threads and n < SMALL_RUN_PARTICLES:
        # Small runs: a parallel region costs more than it saves, and a busy second core
        # makes numba's barriers stall (measured 100× slower on a shared 2-core machine).
        threads = 1
    numba.set_num_threads(int(threads) if threads else numba.config.NUMBA_NUM_THREADS)
    return threads


class _Outputs:
    """The writers of one run, in the order they fire."""

    def __init__(self, s: Scenario, geo, results: ResultsDirectory, resume_time) -> None:
        appending = resume_time is not None
        self.snapshots = SnapshotWriter(
            results,
            s.output.snapshot_interval_s,
            _figure_callback(s.numerics.spacing_m, s.name) if s.output.figures else None,
            resume_time,
        )
        self.terrain = None
        if geo.terrain is not None:
            self.terrain = TerrainWriter(
                results, geo.terrain, s, s.output.timeseries_interval_s, append=appending
            )
        self.checkpoints = CheckpointWriter(
            results,
            s.output.checkpoint_interval_s,
            _meta(s),
            self.terrain.state if self.terrain is not None else None,
        )
        timeseries = TimeseriesWriter(
            results,
            s.output.timeseries_interval_s,
            append=appending,
            extra_columns=PATH_COLUMNS if self.terrain is not None else None,
        )
        self.writers = [timeseries, self.snapshots, self.checkpoints]
        if self.terrain is not None:
            self.writers.insert(0, self.terrain)


def _execute(
    s, geo, particles, stepper, results, threads, max_steps, quiet, progress, ckpt, stop
) -> Path:
    threads = _set_threads(threads, particles.n)
    handler = _setup_logging(results, quiet)
    try:
        resume_time = None if ckpt is None else float(ckpt.meta["time"])
        outputs = _Outputs(s, geo, results, resume_time)
        bar = _Progress(s.numerics.end_time_s, resume_time or 0.0, progress and not quiet)
        boundaries = _boundaries(s, geo)
        sim = Simulation(
            particles, stepper, _run_settings(s, geo), outputs.writers, bar, boundaries, stop
        )
        sim.results = results
        if outputs.terrain is not None:
            sim.row_extras.append(outputs.terrain.path_row)
        started = datetime.now(UTC).isoformat(timespec="seconds")
        if ckpt is not None:
            _restore(sim, ckpt, boundaries, outputs)
            started = _read_run_json(results.path).get("started", started)
            if ckpt.skipped:
                log.warning(
                    "%s: %s; using %s", results.path, "; ".join(ckpt.skipped), ckpt.path.name
                )
            log.info(
                "resuming %s at t = %.6g s, step %d (from %s)",
                s.name,
                sim.time,
                sim.step,
                ckpt.path.name,
            )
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
        write_summary = lambda: results.write_json(  # noqa: E731
            "run.json", _summary(s, sim, threads, started)
        )
        write_summary()
        outputs.checkpoints.after_save = write_summary  # run.json follows the checkpoints
        status = sim.run(max_steps=max_steps)
        bar.close()
        _finish(s, sim, outputs, results, write_summary)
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


def _boundaries(s: Scenario, geo) -> list:
    """The geometry the time loop updates: terrain walls near the flow, or the outflow
    over an open tank's walls (both remove and count the fluid that leaves)."""
    if geo.terrain is not None:
        return [TerrainBoundary(geo.terrain.walls, s.numerics.spacing_m)]
    if isinstance(geo.walls, BoxTank):
        return [TankOutflow(geo.walls.size, geo.layers * s.numerics.spacing_m)]
    return []


def _restore(sim: Simulation, ckpt, boundaries, outputs: _Outputs) -> None:
    """Put a simulation back where checkpoint ``ckpt`` left it."""
    meta = ckpt.meta
    sim.time, sim.step = float(meta["time"]), int(meta["step"])
    sim.stepper.steps_done = int(meta["steps_done"])
    sim.totals = Totals.from_dict(meta["totals"])
    for b in boundaries:
        b.lost = sim.totals.lost
        b.corrected = sim.totals.bed_corrections
    if outputs.terrain is not None:
        outputs.terrain.restore(ckpt.state)
    sim.wall_time = float(meta["wall_time"])
    for w in outputs.writers:
        w.schedule.fired(sim.time)


def _finish(s: Scenario, sim: Simulation, outputs: _Outputs, results, write_summary) -> None:
    """The final snapshot and checkpoint, the terrain outputs, run.json, figures and the
    report; a write that fails (disk full) marks the run failed and keeps the rest."""
    try:
        if sim.status in FINISHED:
            entries = outputs.snapshots.entries
            if not entries or entries[-1][0] < sim.time - 1e-12:
                outputs.snapshots.write(sim, sim.row())
        if sim.status in (*FINISHED, "interrupted") and sim.consistent:
            outputs.checkpoints.save(sim)
        if outputs.terrain is not None:
            sim.terrain_summary = results.adopt_new(lambda: outputs.terrain.finish(sim))
        sim.close()
    except OSError as exc:
        sim.status = "failed"
        sim.reason = f"could not write the results: {exc}"
        log.error("%s", sim.reason)
    try:
        write_summary()
    except OSError as exc:
        log.error("run.json not written: %s", exc)
        raise ResultsError(
            f"{results.path}: the run ended ({sim.status}: {sim.reason}) but run.json could "
            f"not be written: {exc}"
        ) from None
    if s.output.figures and results.file("timeseries.csv").exists():
        try:
            results.adopt_new(lambda: plot_timeseries(results.path), ("figures/timeseries.png",))
        except Exception as exc:  # noqa: BLE001 — a figure never loses the run
            log.warning("time-series figure not drawn: %s", exc)
    _report(results)


def _report(results: ResultsDirectory) -> None:
    """report.md / report.html of the run (a report that fails never loses the run)."""
    try:
        from nadare.analysis.report import write_report

        results.adopt_new(lambda: write_report(results.path), ("report.md", "report.html"))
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
    data["warnings"] = run_warnings(s, tot)
    if sim.failure is not None:
        data["failure"] = {
            "step": sim.failure.step,
            "time_s": sim.failure.time,
            "reason": sim.failure.reason,
        }
    return data


def run_warnings(s: Scenario, tot: Totals) -> list[str]:
    """What makes a finished run's results doubtful, one sentence each (run.json
    "warnings"; the command line prints them)."""
    out = []
    if tot.unconverged_steps:
        out.append(
            f"the pressure solve did not reach numerics.pressure_tolerance = "
            f"{s.numerics.pressure_tolerance:g} in {tot.unconverged_steps} of {tot.steps} "
            f"steps (numerics.pressure_max_iterations = {s.numerics.pressure_max_iterations})"
        )
    return out
