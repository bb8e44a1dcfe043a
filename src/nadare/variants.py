"""Variants of a scenario (designs, parameter lists) run through one executor interface.

A scenario with ``[[variants]]`` runs each variant — the base scenario with the variant's
``key=value`` overrides — into ``OUT/<variant>/`` and then writes one comparison in
``OUT/`` (report.md, report.html, figures/). Executors: :class:`LocalExecutor` (worker
processes on this machine, the default) and :class:`DaskExecutor` (a Dask distributed
cluster, ``--scheduler ADDR``), behind :class:`Executor`. A variant whose results
directory already holds a finished run of the same resolved scenario (same hash) is
skipped, so a comparison can be rerun after adding a design or after a crash.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import signal
import threading
import time
import tomllib
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, as_completed, wait
from contextlib import nullcontext
from pathlib import Path
from typing import Protocol

from nadare.interrupt import StopRequest, catch_signals
from nadare.io.results import ResultsDirectory, read_run_status
from nadare.scenario.load import expand_variants as expand  # noqa: F401 (the API name)
from nadare.scenario.load import resolved_toml, scenario_hash
from nadare.scenario.schema import Scenario
from nadare.simulation.simulation import FINISHED

log = logging.getLogger("nadare")


def run_variant(
    toml_text: str,
    out: str,
    threads: int | None,
    overwrite: bool = False,
    stop_event: str | None = None,
    stop: StopRequest | None = None,
) -> str:
    """Run one resolved scenario (TOML text) into ``out``; the unit of work of executors
    (a plain top-level function so that it pickles for worker processes and Dask).

    In a worker process SIGINT / SIGTERM end the run cleanly ("interrupted");
    ``stop_event``: the name of a Dask Event whose setting does the same on a cluster;
    ``stop``: the comparison's own request, for variants run in the calling process."""
    from nadare.resume import resume
    from nadare.runner import run

    own = stop is None
    if stop is None:
        stop = _WORKER_STOP if _WORKER_STOP is not None else StopRequest()
    if stop_event is not None:
        stop.also(_dask_event_poll(stop_event))
    if stop():  # asked to stop before this variant started: leave its directory alone
        return out
    scenario = Scenario.model_validate(tomllib.loads(toml_text))
    quietly = {"threads": threads, "quiet": True, "progress": False, "stop": stop}
    _RUNNING.set()
    try:
        with catch_signals(stop) if own else nullcontext():
            if resumable(Path(out), scenario):
                log.info("variant in %s: continuing the interrupted run", out)
                return str(resume(Path(out), **quietly))
            return str(run(scenario, out=Path(out), overwrite=overwrite, **quietly))
    finally:
        _RUNNING.clear()


def resumable(directory: Path, scenario: Scenario) -> bool:
    """Whether ``directory`` holds an interrupted (or killed) run of exactly this
    scenario with a checkpoint, which running the comparison again continues."""
    from nadare.io.checkpoint import checkpoint_time
    from nadare.scenario.build import resolve

    info = read_run_status(directory)
    return (
        info.get("status") in ("interrupted", "ended unexpectedly")
        and info.get("scenario_sha256") == scenario_hash(resolve(scenario))
        and checkpoint_time(directory) is not None
    )


def _dask_event_poll(name: str, every_s: float = 1.0) -> Callable[[], str | None]:
    """A poll of the Dask Event ``name`` (at most one scheduler round trip per second)."""
    from distributed import Event

    event = Event(name)
    last = [0.0]

    def poll() -> str | None:
        now = time.monotonic()
        if now - last[0] < every_s:
            return None
        last[0] = now
        return "interrupted: the comparison was stopped" if event.is_set() else None

    return poll


class Executor(Protocol):
    def map(
        self,
        fn: Callable,
        *iterables: Iterable,
        on_done: Callable | None = None,
        stop: StopRequest | None = None,
    ) -> list:
        """fn applied to the items, results in order; ``on_done(result)`` as each ends.
        When ``stop()`` gives a reason, the running items are asked to end cleanly, the
        waiting ones are dropped, and map returns once every worker is idle."""


def default_workers(jobs: int) -> int:
    """Worker processes for ``jobs`` single-threaded variants: one per core, plus one.

    The extra process shares the cores, so no core idles while the last variant runs
    alone (three variants on two cores: 1.5 variant-times of wall clock instead of 2).
    """
    return max(1, min(jobs, (os.cpu_count() or 1) + 1))


#: In a worker process: set by SIGTERM at any moment, also between runs, so that a
#: variant about to start does not start (see _worker_init).
_WORKER_STOP: StopRequest | None = None
#: In a worker process: set while a variant runs (the parent watch waits for its end).
_RUNNING = threading.Event()


def _worker_init() -> None:
    """In each worker process: SIGTERM sets the worker's stop request (a running variant
    ends cleanly, a waiting one does not start); Ctrl-C is left to the comparison's
    process, which stops the runs; and a watch thread ends the worker when its parent
    has gone, however it went (kill -9 included), once the running variant has written
    its status, so that no worker outlives the comparison."""
    global _WORKER_STOP
    stop = _WORKER_STOP = StopRequest()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set("interrupted by SIGTERM", signum))
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_watch_parent, args=(parent.pid, stop), daemon=True).start()


def _watch_parent(parent_pid: int, stop: StopRequest, every_s: float = 0.5) -> None:
    """Poll whether the parent process still exists; when it does not, stop the running
    variant, wait for it to end cleanly and leave (nobody is left to take the result)."""
    while os.getppid() == parent_pid:
        time.sleep(every_s)
    stop.set("interrupted: the comparison's process ended", int(signal.SIGTERM))
    while _RUNNING.is_set():
        time.sleep(0.1)
    os._exit(128 + int(signal.SIGTERM))


class LocalExecutor:
    """Worker processes on this machine (``workers`` of them; default_workers)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers

    def map(
        self,
        fn: Callable,
        *iterables: Iterable,
        on_done: Callable | None = None,
        stop: StopRequest | None = None,
    ) -> list:
        items = list(zip(*iterables, strict=True))
        if not items:
            return []
        workers = self.workers or default_workers(len(items))
        if workers <= 1 or len(items) == 1:
            results = []
            for args in items:
                if stop is not None and stop():
                    break
                results.append(fn(*args, stop=stop) if stop is not None else fn(*args))
                if on_done is not None:
                    on_done(results[-1])
            return results
        # spawn, not fork: forking a process whose numba thread pool is running crashes
        # the children (seen in the test suite as BrokenProcessPool)
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=context, initializer=_worker_init
        )
        try:
            futures = [pool.submit(fn, *args) for args in items]
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                for f in done:
                    if on_done is not None and not f.cancelled():
                        on_done(f.result())
                if pending and stop is not None and stop():
                    for f in pending:
                        f.cancel()
                    _signal_workers(pool, signal.SIGTERM)
                    for f in as_completed(f for f in pending if not f.cancelled()):
                        if on_done is not None:
                            on_done(f.result())
                    break
            return [f.result() for f in futures if f.done() and not f.cancelled()]
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _signal_workers(pool: ProcessPoolExecutor, sig: int) -> None:
    """Send ``sig`` to every worker process of ``pool`` (each ends its run cleanly)."""
    # ProcessPoolExecutor has no public list of its processes; _processes (pid ->
    # Process) has been there since Python 3.2.
    for proc in list(getattr(pool, "_processes", {}).values()):
        try:
            os.kill(proc.pid, sig)
        except (ProcessLookupError, TypeError):
            pass


class DaskExecutor:
    """A Dask distributed cluster: ``address`` of its scheduler (tcp://host:8786) or a
    ``distributed.Client``; the workers need nadare installed and the input files."""

    def __init__(self, address) -> None:
        from distributed import Client

        self.client = address if isinstance(address, Client) else Client(address)
        self.own = not isinstance(address, Client)

    def map(
        self,
        fn: Callable,
        *iterables: Iterable,
        on_done: Callable | None = None,
        stop: StopRequest | None = None,
    ) -> list:
        from distributed import Event
        from distributed import wait as dask_wait

        items = list(zip(*iterables, strict=True))
        name = f"nadare-stop-{uuid.uuid4().hex}"
        event = Event(name, client=self.client)
        futures = [
            self.client.submit(fn, *args, stop_event=name, pure=False, key=f"{name}-{i}")
            for i, args in enumerate(items)
        ]
        pending = list(futures)
        stopping = False
        while pending:
            try:
                dask_wait(pending, timeout=0.5, return_when="FIRST_COMPLETED")
            except TimeoutError:
                pass
            for f in [f for f in pending if f.done()]:
                pending.remove(f)
                if on_done is not None:
                    on_done(f.result())
            if not stopping and pending and stop is not None and stop():
                stopping = True
                event.set()  # running variants end cleanly; waiting ones return at once
        return self.client.gather(futures)

    def close(self) -> None:
        if self.own:
            self.client.close()


def finished(directory: Path, scenario: Scenario) -> bool:
    """Whether ``directory`` holds a finished run of exactly this scenario."""
    from nadare.scenario.build import resolve

    info = Path(directory) / "run.json"
    if not info.exists():
        return False
    data = json.loads(info.read_text())
    return data.get("status") in FINISHED and data.get("scenario_sha256") == scenario_hash(
        resolve(scenario)
    )


def _collect_peak_files(results: ResultsDirectory, runs: dict[str, Path]) -> None:
    """Copy every variant's AvaFrame-style peak files (names unique: release and scenario
    hash) into the comparison's peakFiles/, where AIMEC looks for one module's runs."""
    for run in runs.values():
        for src in sorted((Path(run) / "peakFiles").glob("*")):
            if src.is_file():
                dst = results.file(f"peakFiles/{src.name}")
                dst.parent.mkdir(exist_ok=True)
                shutil.copyfile(src, dst)


def run_comparison(
    scenario: Scenario,
    out: Path,
    executor: Executor | None = None,
    threads: int | None = 1,
    on_done: Callable[[str], None] | None = None,
    on_skip: Callable[[str], None] | None = None,
    overwrite: bool = False,
    stop: StopRequest | None = None,
) -> Path:
    """Run every variant of ``scenario`` into ``out/<variant>`` and write the comparison
    report in ``out``; returns ``out``. ``on_done(results_dir)`` is called as each
    variant ends (in the order they end), ``on_skip(results_dir)`` for each finished one
    found and not run again. Every variant is checked whole before ``out`` is touched;
    ``stop`` (a signal) ends the running variants cleanly and still writes the report."""
    from nadare import nest
    from nadare.runner import _parent_runner, check

    out = Path(out)
    ensemble = scenario.ensemble  # members drawn as variants m000, … (nadare.ensemble)
    if ensemble is not None:
        from nadare.ensemble import ensemble_scenario, member_base

        # the command line has drawn the members already (for its progress lines)
        drawn = scenario if scenario.variants else ensemble_scenario(scenario)
        scenario = member_base(drawn)
    variants = [(n, s) for n, s, _ in check(scenario)]
    if scenario.nest is not None:  # one parent run, shared by the variants that share it
        parent = _parent_runner(threads, True, stop)
        variants = [(n, nest.prepare(s, out, parent)) for n, s in variants]
    results = ResultsDirectory(out, kind="comparison")
    results.claim(overwrite)
    try:
        results.prepare(fresh=False)
        todo = [(n, s) for n, s in variants if not finished(out / n, s)]
        for n, _ in variants:
            if all(n != m for m, _ in todo):
                log.info("variant %s: finished run found in %s, skipped", n, out / n)
                if on_skip is not None:
                    on_skip(str(out / n))
        executor = executor or LocalExecutor()
        texts = [resolved_toml(s) for _, s in todo]
        dirs = [str(out / n) for n, _ in todo]
        k = len(todo)
        executor.map(
            run_variant, texts, dirs, [threads] * k, [overwrite] * k, on_done=on_done, stop=stop
        )
        from nadare.analysis.report import write_comparison

        runs = {n: out / n for n, _ in variants}
        results.adopt_new(
            lambda: write_comparison(out, runs, title=scenario.name), ("report.md", "report.html")
        )
        _collect_peak_files(results, runs)
        summary = {
            "scenario": scenario.name,
            "variants": {n: str(out / n) for n, _ in variants},
            "ran": [n for n, _ in todo],
            "executor": type(executor).__name__,
        }
        if ensemble is not None:
            from nadare.ensemble import write_ensemble

            with_ensemble = scenario.model_copy(update={"ensemble": ensemble})
            write_ensemble(results, with_ensemble, runs, summary["ran"])
            summary["ensemble"] = "ensemble.json"
        if stop is not None and stop():
            summary["interrupted"] = stop()
        results.write_text("variants.json", json.dumps(summary, indent=2) + "\n")
    finally:
        results.release()
    return out
