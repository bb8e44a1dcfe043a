"""Command line: ``nadare run | validate | scenarios | report`` (SPEC §6)."""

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
        typer.Argument(help="scenario file (TOML) or built-in name; default: the built-in default"),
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
    into OUT/<variant>/ and writes the comparison report in OUT/."""
    from nadare import runner
    from nadare.scenario.load import load_scenario

    name = scenario or DEFAULT_SCENARIO
    try:
        if resume is not None:
            path = runner.resume(resume, threads=threads, quiet=quiet)
        else:
            s = load_scenario(name, set_ or [])
            if s.variants:
                _compare(s, out, threads, scheduler, workers)
                return
            path = runner.run(s, out, None, threads, quiet=quiet)
    except ScenarioError as exc:
        _fail(str(exc))
    import json

    info = json.loads((path / "run.json").read_text())
    typer.echo(f"{info['status']}: {info['reason']} — results in {path}")
    if info["status"] == "failed":
        raise typer.Exit(1)


@app.command()
def validate(
    scenario: Annotated[str, typer.Argument(help="scenario file (TOML) or built-in name")],
    set_: Annotated[list[str] | None, typer.Option("--set", "-s")] = None,
) -> None:
    """Check a scenario; print particle counts and estimates of memory and run time."""
    from nadare.scenario.build import estimate, resolve
    from nadare.scenario.load import load_scenario

    try:
        s = resolve(load_scenario(scenario, set_ or []))
        e = estimate(s)
    except ScenarioError as exc:
        _fail(str(exc))
    typer.echo(f"{s.name}: valid ({s.dimension}D, l0 = {s.numerics.spacing_m} m)")
    typer.echo(
        f"  particles: {e['fluid']} fluid, {e['wall']} wall, {e['dummy']} dummy, "
        f"{e['structure']} structure, {e['erodible']} erodible ({e['total']} total; terrain "
        "walls: those near the release — more are made as the flow moves)"
    )
    typer.echo(f"  neighbours per particle: ~{e['neighbors_per_particle']}")
    typer.echo(f"  memory: ~{e['memory_bytes'] / 2**20:.0f} MiB")
    typer.echo(
        f"  steps: ~{e['steps']}, run time: ~{e['run_time_s']:.0f} s on 2 cores "
        "(rough: from the benchmark cost per particle-step)"
    )


class _VariantProgress:
    """One line every ``every`` s with each running variant's simulated time, read from
    its timeseries.csv (the variants run quietly in other processes), and one line as each
    variant ends."""

    def __init__(self, out: Path, names: list[str], end_time: float, every: float = 30.0):
        import threading
        import time

        self.out, self.names, self.end_time = out, names, end_time
        self.start = time.perf_counter()
        self.ended: set[str] = set()
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(every,), daemon=True)
        self._thread.start()

    def _elapsed(self) -> str:
        import time

        m, sec = divmod(int(time.perf_counter() - self.start), 60)
        return f"{m}m{sec:02d}s"

    def _time_of(self, name: str) -> str:
        path = self.out / name / "timeseries.csv"
        try:
            with open(path, "rb") as f:
                f.seek(max(0, path.stat().st_size - 4096))
                last = f.read().decode(errors="replace").strip().splitlines()[-1]
            return f"{float(last.split(',')[0]):.1f}/{self.end_time:g} s"
        except (OSError, IndexError, ValueError):
            return "starting"

    def _loop(self, every: float) -> None:
        while not self._halt.wait(every):
            running = [n for n in self.names if n not in self.ended]
            if running:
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


def _compare(s, out, threads, scheduler, workers) -> None:
    import json

    from nadare.variants import DaskExecutor, LocalExecutor, run_comparison

    out = Path(out) if out else Path("results") / s.name
    executor = DaskExecutor(scheduler) if scheduler else LocalExecutor(workers)
    typer.echo(
        f"{s.name}: {len(s.variants)} variants "
        f"({', '.join(v.name for v in s.variants)}) on {type(executor).__name__}"
    )
    watch = _VariantProgress(out, [v.name for v in s.variants], s.numerics.end_time_s)
    try:
        run_comparison(
            s, out, executor, threads=threads or 1, on_done=watch.done, on_skip=watch.skipped
        )
    finally:
        watch.stop()
        if scheduler:
            executor.close()
    failed = 0
    for v in s.variants:
        info = json.loads((out / v.name / "run.json").read_text())
        failed += info["status"] == "failed"
        typer.echo(f"  {v.name}: {info['status']}: {info['reason']}")
    typer.echo(f"comparison: {out / 'report.html'}")
    if failed:
        raise typer.Exit(1)


@app.command()
def report(
    directory: Annotated[Path, typer.Argument(help="a results directory (a run or a comparison)")],
) -> None:
    """(Re)build report.md and report.html of a run, or of a comparison of variants."""
    import json

    from nadare.analysis.report import write_comparison, write_report

    directory = Path(directory)
    if (directory / "run.json").exists():
        md, html = write_report(directory)
    elif (directory / "variants.json").exists():
        runs = {
            k: Path(v)
            for k, v in json.loads((directory / "variants.json").read_text())["variants"].items()
        }
        runs = {k: (v if v.exists() else directory / k) for k, v in runs.items()}
        md, html = write_comparison(directory, runs, title=directory.name)
    else:
        _fail(f"{directory}: neither a run (run.json) nor a comparison (variants.json)")
        return
    typer.echo(f"wrote {md} and {html}")


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    from nadare.scenario.load import builtin_names, load_scenario

    for name in builtin_names():
        s = load_scenario(name)
        first = s.description.split(". ")[0].strip().rstrip(".")
        marker = " (default)" if name == DEFAULT_SCENARIO else ""
        typer.echo(f"{name}{marker}: {s.dimension}D — {first}")


def main() -> None:  # pragma: no cover
    app(sys.argv[1:])
