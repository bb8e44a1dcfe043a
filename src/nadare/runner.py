"""Run a scenario into a results directory: a built simulation wired to its outputs.

Everything is built from the scenario elsewhere (scenario/build.py the particles and the
step, scenario/simulation.py the time loop, scenario/outputs.py the diagnostics and
writers, scenario/summary.py run.json); this module checks, claims the directory,
runs, and finishes (docs/architecture.md, docs/reliability.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from nadare import nest
from nadare.console import Progress, describe, setup_logging
from nadare.interrupt import StopRequest
from nadare.io.results import ResultsDirectory, read_run_json
from nadare.scenario.build import Geometry, build_particles, build_step, check_scenario, resolve
from nadare.scenario.load import ScenarioError, expand_variants, load_scenario, resolved_toml
from nadare.scenario.outputs import RunOutputs
from nadare.scenario.schema import Scenario
from nadare.scenario.simulation import build_simulation, choose_threads
from nadare.scenario.summary import checkpoint_meta, run_summary

log = logging.getLogger("nadare")


@dataclass
class _Options:
    """How to run (not what): threads, a step limit, the console, the stop request."""

    threads: int | None = None
    max_steps: int | None = None
    quiet: bool = False
    progress: bool = True
    stop: StopRequest | None = None


def check(scenario: Scenario) -> list[tuple[str, Scenario, Geometry]]:
    """Every check that ``run`` makes before it touches a results directory, for the
    scenario and each of its variants: (name, resolved scenario, geometry) per run (name
    "" without variants). Raises :class:`ScenarioError` naming the key (and variant)."""
    out = []
    for name, sc in expand_variants(scenario) if scenario.variants else [("", scenario)]:
        s = resolve(sc)
        try:
            out.append((name, s, check_scenario(s)))
        except ScenarioError as exc:
            raise (ScenarioError(f"variant '{name}': {exc}") if name else exc) from None
    return out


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
    """Run a scenario (object, file or built-in name); returns its results directory
    (default results/NAME). Everything is checked before the directory is claimed
    (refused if it holds files nadare did not write, unless ``overwrite``, or if another
    run holds it); then the previous run's files are replaced. ``stop`` is polled once
    per step (signals, a comparison's stop)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        raise ScenarioError("overrides apply to scenario files, not to Scenario objects")
    out = Path(out) if out else default_results(scenario)
    scenario = nest.prepare(scenario, out, _parent_runner(threads, quiet, stop))
    s = resolve(scenario)
    geo = check_scenario(s)
    stepper, particles = build_step(s, geo), build_particles(s, geo)
    results = ResultsDirectory(out)
    results.claim(overwrite)
    try:
        results.prepare(fresh=True)
        results.write_text("scenario.toml", resolved_toml(s))
        opts = _Options(threads, max_steps, quiet, progress, stop)
        return _execute(s, geo, particles, stepper, results, opts)
    finally:
        results.release()


def default_results(s: Scenario) -> Path:
    """A run's results directory when none is given: results/NAME, or Outputs/nadare in
    the avalanche directory the scenario was imported from (AvaFrame's layout)."""
    if s.imported is not None:
        from nadare.scenario.avadir import default_results as in_avalanche_directory

        return in_avalanche_directory(s.imported.avalanche_directory)
    return Path("results") / s.name


def _parent_runner(threads, quiet, stop):
    """How a nested run runs its parent: like itself, into the parent's directory."""

    def run_parent(parent: Scenario, directory: Path) -> Path:
        return run(parent, directory, None, threads, quiet=quiet, progress=False, stop=stop)

    return run_parent


def _execute(s, geo, particles, stepper, results, opts: _Options, ckpt=None) -> Path:
    threads = choose_threads(opts.threads, particles.n)
    handler = setup_logging(results.file("run.log"), opts.quiet)
    try:
        t0 = None if ckpt is None else float(ckpt.meta["time"])
        outputs = RunOutputs(s, geo.terrain, results, checkpoint_meta(s), t0)
        bar = Progress(s.numerics.end_time_s, t0 or 0.0, opts.progress and not opts.quiet)
        sim = build_simulation(
            s, geo, particles, stepper, outputs.writers, outputs.diagnostics, bar, opts.stop
        )
        started = datetime.now(UTC).isoformat(timespec="seconds")
        if ckpt is not None:
            started = read_run_json(results.path).get("started", started)
            sim.restore(ckpt.meta, ckpt.state)
            outputs.restore(ckpt.state, sim.time)
            if ckpt.skipped:
                log.warning("%s; using %s", "; ".join(ckpt.skipped), ckpt.path.name)
            log.info("resuming at t = %.6g s, step %d (%s)", sim.time, sim.step, ckpt.path.name)
        else:
            log.info("%s: %s", s.name, describe(particles, geo.reference, s.numerics.spacing_m))
        sim.status = "running"

        def write_summary(terrain: dict | None = None) -> None:
            results.write_json("run.json", run_summary(s, sim, threads, started, terrain))

        write_summary()
        outputs.checkpoints.after_save = write_summary  # run.json follows the checkpoints
        sim.run(max_steps=opts.max_steps)
        bar.close()
        outputs.close(sim, write_summary)
        log.info(
            "%s: %s — %s (%d steps, %.1f s wall)",
            *(s.name, sim.status, sim.reason, sim.step, sim.wall_time),
        )
    finally:
        log.removeHandler(handler)
        handler.close()
    return results.path
