"""Command line: ``nadare run | validate | import | scenarios | report`` (SPEC §6)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from nadare.scenario.load import ScenarioError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=False,
    help="nadare — dense flow snow avalanches with the MPS particle method.",
)

DEFAULT_SCENARIO = "piles-42deg"


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@app.command()
def run(
    scenario: Annotated[
        str | None,
        typer.Argument(
            help="scenario file (TOML), AvaFrame avalanche directory or built-in name; "
            "default: the built-in default"
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="results directory (default results/NAME)")
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", "-s", help="override a key: --set numerics.spacing_m=0.01"),
    ] = None,
    threads: Annotated[int | None, typer.Option(help="numba threads")] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="continue the run in this results directory")
    ] = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            help="write into --out although it holds files nadare did not write (they are kept)"
        ),
    ] = False,
    force: Annotated[
        bool, typer.Option(help="with --resume: continue although scenario.toml was changed")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar or log")] = False,
    scheduler: Annotated[
        str | None,
        typer.Option(help="Dask scheduler address (tcp://host:8786) to run the variants on"),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="local worker processes for variants (default: cores + 1)")
    ] = None,
) -> None:
    """Run a scenario and write its results directory; a scenario with variants runs each
    into OUT/<variant>/ and writes the comparison report in OUT/.

    Exit status: 0 completed or stopped, 1 failed, 2 bad input or unusable --out,
    130 / 143 interrupted by Ctrl-C / SIGTERM (resume with --resume)."""
    from nadare import runner
    from nadare.interrupt import StopRequest, catch_signals
    from nadare.io.results import ResultsError
    from nadare.resume import resume as resume_run
    from nadare.scenario.load import load_scenario

    if resume is not None and (scenario is not None or set_ or out is not None):
        given = "a scenario" if scenario is not None else ("--set" if set_ else "--out")
        _fail(
            f"--resume {resume} continues the run with its own scenario.toml; {given} cannot "
            "be given with it"
        )
    if force and resume is None:
        _fail("--force goes with --resume")
    stop = StopRequest()
    try:
        with catch_signals(stop):
            if resume is not None:
                path = resume_run(resume, threads=threads, quiet=quiet, force=force, stop=stop)
            else:
                _announce_import(scenario, set_)
                s = load_scenario(scenario or DEFAULT_SCENARIO, set_ or [])
                if s.ensemble is not None:  # the members run as variants m000, m001, …
                    from nadare.ensemble import ensemble_scenario

                    s = ensemble_scenario(s)
                if s.variants:
                    _compare(s, out, threads, scheduler, workers, overwrite, stop)
                    return
                path = runner.run(
                    s, out, None, threads, quiet=quiet, overwrite=overwrite, stop=stop
                )
    except (ScenarioError, ResultsError) as exc:
        _fail(str(exc))
    _exit_for(path, stop)


def _announce_import(scenario: str | None, overrides: list[str] | None = None) -> None:
    """For an avalanche directory: say (on stderr) what was chosen and what is not used
    (and that the --set overrides apply on top)."""
    from nadare.io.avaframe import is_avalanche_directory
    from nadare.scenario.load import import_avalanche_directory

    if scenario is None or not is_avalanche_directory(scenario):
        return
    imp = import_avalanche_directory(scenario)
    typer.echo(f"{scenario}: AvaFrame avalanche directory", err=True)
    for line in imp.chosen:
        typer.echo(f"  {line}", err=True)
    if overrides:
        typer.echo(f"  then --set: {', '.join(overrides)}", err=True)
    for warning in imp.warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)


@app.command(name="import")
def import_(
    avalanche_directory: Annotated[
        Path, typer.Argument(help="an AvaFrame avalanche directory (a folder with Inputs/)")
    ],
) -> None:
    """Print the scenario (TOML) that ``nadare run AVADIR`` would run, to start a scenario
    file from: ``nadare import AVADIR > case.toml``. The file paths in it are absolute."""
    import tomli_w

    from nadare.io.avaframe import is_avalanche_directory
    from nadare.scenario.load import import_avalanche_directory, load_scenario

    if not is_avalanche_directory(avalanche_directory):
        _fail(f"{avalanche_directory}: not an avalanche directory (no Inputs/ folder)")
    try:
        imp = import_avalanche_directory(avalanche_directory)
        load_scenario(avalanche_directory)  # what it prints must be a scenario that loads
    except ScenarioError as exc:
        _fail(str(exc))
        return
    lines = [f"# nadare import {imp.inputs.root}", "#"]
    lines += [f"# {line}" for line in imp.chosen]
    lines += [f"# warning: {w}" for w in imp.warnings]
    typer.echo("\n".join(lines) + "\n\n" + tomli_w.dumps(imp.data), nl=False)


def _exit_for(path: Path, stop) -> None:
    """Print the run's outcome and exit with its status (see ``run``)."""
    import json

    try:
        info = json.loads((path / "run.json").read_text())
    except (OSError, ValueError) as exc:
        _fail(f"{path}: run.json unreadable after the run: {exc}")
        return
    typer.echo(f"{info['status']}: {info['reason']} — results in {path}")
    for warning in info.get("warnings", []):
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    if info["status"] == "failed":
        raise typer.Exit(1)
    if info["status"] == "interrupted":
        raise typer.Exit(stop.exit_code)


@app.command()
def validate(
    scenario: Annotated[str, typer.Argument(help="scenario file (TOML) or built-in name")],
    set_: Annotated[list[str] | None, typer.Option("--set", "-s")] = None,
) -> None:
    """Check a scenario (and each of its variants) as a run would, without writing
    anything; print particle counts and estimates of memory and run time."""
    from nadare.runner import check
    from nadare.scenario.build import estimate, wall_drag_warning
    from nadare.scenario.load import load_scenario

    try:
        _announce_import(scenario, set_)
        runs = check(load_scenario(scenario, set_ or []))
        estimates = [(name, s, estimate(s, geo)) for name, s, geo in runs]
    except ScenarioError as exc:
        _fail(str(exc))
        return
    for name, s, e in estimates:
        head = f"variant {name}" if name else s.name
        typer.echo(f"{head}: valid ({s.dimension}D, l0 = {s.numerics.spacing_m} m)")
        typer.echo(
            f"  particles: {e['fluid']} fluid, {e['wall']} wall, {e['dummy']} dummy, "
            f"{e['structure']} structure, {e['erodible']} erodible ({e['total']} total; "
            "terrain walls: those near the release — more are made as the flow moves)"
        )
        typer.echo(f"  neighbours per particle: ~{e['neighbors_per_particle']}")
        glued = wall_drag_warning(s)
        if glued:
            typer.secho(f"  warning: {glued}", fg=typer.colors.YELLOW, err=True)
        typer.echo(f"  memory: ~{e['memory_bytes'] / 2**20:.0f} MiB")
        if s.nest is not None and s.nest.parent_avaframe is not None:
            from nadare.nest_avaframe import describe_parent

            typer.echo(f"  parent: {describe_parent(s)}")
        typer.echo(
            f"  steps: ~{e['steps']} (Δt at a peak speed of {e['peak_speed_m_s']:.3g} m/s), "
            f"run time: ~{e['run_time_s']:.0f} s on 2 cores "
            "(rough: from the benchmark cost per particle-step)"
        )


class _VariantProgress:
    """One line every ``every`` s with each running variant's simulated time, read from
    its timeseries.csv (the variants run quietly in other processes), and one line as each
    variant ends."""

    def __init__(
        self,
        out: Path,
        names: list[str],
        end_time: float,
        every: float = 30.0,
        parent: tuple[Path, float] | None = None,
    ):
        import threading
        import time

        self.out, self.names, self.end_time = out, names, end_time
        #: a nested comparison's parent run (directory, end time): shown until it ends
        self.parent = parent
        self.start = time.perf_counter()
        self.ended: set[str] = set()
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(every,), daemon=True)
        self._thread.start()

    def _elapsed(self) -> str:
        import time

        m, sec = divmod(int(time.perf_counter() - self.start), 60)
        return f"{m}m{sec:02d}s"

    @staticmethod
    def _time_in(directory: Path, end_time: float) -> str:
        path = directory / "timeseries.csv"
        try:
            with open(path, "rb") as f:
                f.seek(max(0, path.stat().st_size - 4096))
                last = f.read().decode(errors="replace").strip().splitlines()[-1]
            return f"{float(last.split(',')[0]):.1f}/{end_time:g} s"
        except (OSError, IndexError, ValueError):
            return "starting"

    def _time_of(self, name: str) -> str:
        return self._time_in(self.out / name, self.end_time)

    def _parent_running(self) -> bool:
        from nadare.io.results import read_run_json

        return self.parent is not None and read_run_json(self.parent[0]).get("status") in (
            "running",
            None,
        )

    def _loop(self, every: float) -> None:
        while not self._halt.wait(every):
            running = [n for n in self.names if n not in self.ended]
            if running and self._parent_running():
                where, end = self.parent
                self._say(
                    f"  [{self._elapsed()}] parent {where.name} {self._time_in(where, end)} "
                    "(the variants start when it ends)"
                )
            elif running:
                states = ", ".join(f"{n} {self._time_of(n)}" for n in running)
                self._say(f"  [{self._elapsed()}] {states}")

    def done(self, directory: str) -> None:
        import json

        name = Path(directory).name
        self.ended.add(name)
        try:
            info = json.loads((Path(directory) / "run.json").read_text())
            what = f"{info['status']} at t = {info['time_s']:.2f} s"
        except (OSError, ValueError, KeyError):
            what = "ended"
        self._say(f"  [{self._elapsed()}] {name}: {what}")

    def skipped(self, directory: str) -> None:
        self.ended.add(Path(directory).name)
        self._say(f"  {Path(directory).name}: finished run found in {directory}, skipped")

    @staticmethod
    def _say(line: str) -> None:
        """One line, flushed: the progress must show up in a log file too."""
        import sys

        typer.echo(line)
        sys.stdout.flush()

    def stop(self) -> None:
        self._halt.set()


def _parent_of(s, out: Path) -> tuple[Path, float] | None:
    """A nested comparison's parent results directory and end time (None without [nest])."""
    if s.nest is None:
        return None
    from nadare import nest

    if s.nest.parent_avaframe is not None:  # com1DFA reports no progress nadare can read
        from nadare import nest_avaframe

        return nest_avaframe.parent_directory(s, out), 0.0
    parent = nest.parent_scenario(s)
    return nest.parent_directory(s, parent, out), parent.numerics.end_time_s


def _compare(s, out, threads, scheduler, workers, overwrite, stop) -> None:
    import json

    from nadare.runner import default_results
    from nadare.variants import DaskExecutor, LocalExecutor, run_comparison

    out = Path(out) if out else default_results(s)
    executor = DaskExecutor(scheduler) if scheduler else LocalExecutor(workers)
    typer.echo(
        f"{s.name}: {len(s.variants)} variants "
        f"({', '.join(v.name for v in s.variants)}) on {type(executor).__name__}"
    )
    watch = _VariantProgress(
        out, [v.name for v in s.variants], s.numerics.end_time_s, parent=_parent_of(s, out)
    )
    try:
        run_comparison(
            s,
            out,
            executor,
            threads=threads or 1,
            on_done=watch.done,
            on_skip=watch.skipped,
            overwrite=overwrite,
            stop=stop,
        )
    finally:
        watch.stop()
        if scheduler:
            executor.close()
    failed = 0
    for v in s.variants:
        try:
            info = json.loads((out / v.name / "run.json").read_text())
        except (OSError, ValueError):
            typer.echo(f"  {v.name}: not run")
            continue
        failed += info["status"] == "failed"
        typer.echo(f"  {v.name}: {info['status']}: {info['reason']}")
    typer.echo(f"comparison: {out / 'report.html'}")
    if stop():
        typer.echo(f"comparison {stop()}; run the same command again to continue it")
        raise typer.Exit(stop.exit_code)
    if failed:
        raise typer.Exit(1)


@app.command()
def report(
    directory: Annotated[Path, typer.Argument(help="a results directory (a run or a comparison)")],
) -> None:
    """(Re)build report.md and report.html of a run, or of a comparison of variants."""
    from nadare.analysis.report import write_comparison, write_report

    directory = Path(directory)
    if (directory / "run.json").exists():
        kind, write = "run", lambda: write_report(directory)
    elif (directory / "variants.json").exists():
        runs = _comparison_runs(directory)
        kind, write = "comparison", lambda: write_comparison(directory, runs, directory.name)
    else:
        _fail(f"{directory}: neither a run (run.json) nor a comparison (variants.json)")
        return
    md, html = _write_owned(directory, kind, write)
    typer.echo(f"wrote {md} and {html}")


def _write_owned(directory: Path, kind: str, write):
    """Run ``write`` with the files it makes listed in the directory's manifest; while a
    run holds the directory, the report is written unlisted (the run rewrites it)."""
    from nadare.io.results import ResultsDirectory
    from nadare.io.run_lock import lock_holder

    if lock_holder(directory) is not None:
        return write()
    return ResultsDirectory(directory, kind=kind).adopt_new(write, ("report.md", "report.html"))


def _comparison_runs(directory: Path) -> dict[str, Path]:
    """Variant name -> run directory, from a comparison's variants.json."""
    import json

    path = directory / "variants.json"
    try:
        listed = json.loads(path.read_text())["variants"]
        if not isinstance(listed, dict) or not all(isinstance(v, str) for v in listed.values()):
            raise TypeError("'variants' is not a table of name = directory")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        _fail(f"{path}: not a comparison nadare wrote ({type(exc).__name__}: {exc})")
    runs = {str(k): Path(v) for k, v in listed.items()}
    # the comparison may have been moved: fall back on the variant's folder beside it
    return {k: (v if v.exists() else directory / Path(k).name) for k, v in runs.items()}


@app.command()
def scenarios() -> None:
    """List the built-in scenarios (read as they are written: avakot-dam's avalanche
    directory need not be there to list it)."""
    import tomllib

    from nadare.scenario.load import builtin_names, builtin_text

    for name in builtin_names():
        data = tomllib.loads(builtin_text(name))
        first = str(data.get("description", "")).split(". ")[0].strip().rstrip(".")
        marker = " (default)" if name == DEFAULT_SCENARIO else ""
        typer.echo(f"{name}{marker}: {data.get('dimension')}D — {first}")


def main() -> None:  # pragma: no cover
    app(sys.argv[1:])
