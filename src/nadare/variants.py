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
import tomllib
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Protocol

from pydantic import ValidationError

from nadare.scenario.load import (
    ScenarioError,
    _format_error,
    apply_overrides,
    resolved_toml,
    scenario_hash,
)
from nadare.scenario.schema import Scenario

log = logging.getLogger("nadare")

FINISHED = ("completed", "stopped")


def expand(scenario: Scenario) -> list[tuple[str, Scenario]]:
    """(name, scenario) per variant: the base (its variants removed) with the overrides."""
    base = scenario.model_dump(mode="json", exclude_none=True)
    base.pop("variants", None)
    out = []
    for v in scenario.variants:
        data = apply_overrides(json.loads(json.dumps(base)), v.set, f"variant {v.name}")
        data["name"] = f"{scenario.name}-{v.name}"
        if v.description:
            data["description"] = f"{scenario.description} — {v.description}".strip(" —")
        try:
            out.append((v.name, Scenario.model_validate(data)))
        except ValidationError as exc:
            raise ScenarioError(_format_error(exc, f"variant '{v.name}'")) from None
    return out


def run_variant(toml_text: str, out: str, threads: int | None) -> str:
    """Run one resolved scenario (TOML text) into ``out``; the unit of work of executors
    (a plain top-level function so that it pickles for worker processes and Dask)."""
    from nadare.runner import run

    scenario = Scenario.model_validate(tomllib.loads(toml_text))
    return str(run(scenario, out=Path(out), threads=threads, quiet=True, progress=False))


class Executor(Protocol):
    def map(self, fn: Callable, *iterables: Iterable, on_done: Callable | None = None) -> list:
        """fn applied to the items, results in order; ``on_done(result)`` as each ends."""


def default_workers(jobs: int) -> int:
    """Worker processes for ``jobs`` single-threaded variants: one per core, plus one.

    The extra process shares the cores, so no core idles while the last variant runs
    alone (three variants on two cores: 1.5 variant-times of wall clock instead of 2).
    """
    return max(1, min(jobs, (os.cpu_count() or 1) + 1))


class LocalExecutor:
    """Worker processes on this machine (``workers`` of them; default_workers)."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers

    def map(self, fn: Callable, *iterables: Iterable, on_done: Callable | None = None) -> list:
        items = list(zip(*iterables, strict=True))
        if not items:
            return []
        workers = self.workers or default_workers(len(items))
        if workers <= 1 or len(items) == 1:
            results = []
            for args in items:
                results.append(fn(*args))
                if on_done is not None:
                    on_done(results[-1])
            return results
        # spawn, not fork: forking a process whose numba thread pool is running crashes
        # the children (seen in the test suite as BrokenProcessPool)
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = [pool.submit(fn, *args) for args in items]
            if on_done is not None:
                for f in as_completed(futures):
                    on_done(f.result())
            return [f.result() for f in futures]


class DaskExecutor:
    """A Dask distributed cluster: ``address`` of its scheduler (tcp://host:8786) or a
    ``distributed.Client``; the workers need nadare installed and the input files."""

    def __init__(self, address) -> None:
        from distributed import Client

        self.client = address if isinstance(address, Client) else Client(address)
        self.own = not isinstance(address, Client)

    def map(self, fn: Callable, *iterables: Iterable, on_done: Callable | None = None) -> list:
        from distributed import as_completed as dask_completed

        items = list(zip(*iterables, strict=True))
        futures = [self.client.submit(fn, *args, pure=False) for args in items]
        if on_done is not None:
            for f in dask_completed(futures):
                on_done(f.result())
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


def run_comparison(
    scenario: Scenario,
    out: Path,
    executor: Executor | None = None,
    threads: int | None = 1,
    on_done: Callable[[str], None] | None = None,
    on_skip: Callable[[str], None] | None = None,
) -> Path:
    """Run every variant of ``scenario`` into ``out/<variant>`` and write the comparison
    report in ``out``; returns ``out``. ``on_done(results_dir)`` is called as each
    variant ends (in the order they end), ``on_skip(results_dir)`` for each finished one
    found and not run again."""
    from nadare.scenario.build import resolve

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    variants = expand(scenario)
    for _, s in variants:  # every variant must build before anything runs
        resolve(s)
    todo = [(n, s) for n, s in variants if not finished(out / n, s)]
    for n, _ in variants:
        if all(n != m for m, _ in todo):
            log.info("variant %s: finished run found in %s, skipped", n, out / n)
            if on_skip is not None:
                on_skip(str(out / n))
    executor = executor or LocalExecutor()
    texts = [resolved_toml(resolve(s)) for _, s in todo]
    dirs = [str(out / n) for n, _ in todo]
    executor.map(run_variant, texts, dirs, [threads] * len(todo), on_done=on_done)
    from nadare.analysis.report import write_comparison

    write_comparison(out, {n: out / n for n, _ in variants}, title=scenario.name)
    (out / "variants.json").write_text(
        json.dumps(
            {
                "scenario": scenario.name,
                "variants": {n: str(out / n) for n, _ in variants},
                "ran": [n for n, _ in todo],
                "executor": type(executor).__name__,
            },
            indent=2,
        )
        + "\n"
    )
    return out
