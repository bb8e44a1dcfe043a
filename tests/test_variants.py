"""Variants run through the executor interface: local worker processes and a Dask
LocalCluster give the same results; finished variants are skipped on a rerun."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import run_json, table
from nadare.scenario.load import builtin_text, load_scenario
from nadare.variants import LocalExecutor, default_workers, expand, run_comparison

VARIANTS = """
[[variants]]
name = "coarse"
set = ["numerics.spacing_m=0.025"]

[[variants]]
name = "viscous"
set = ["numerics.spacing_m=0.025", "material.viscosity_m2_s=0.001"]
"""


def tiny(tmp_path):
    text = builtin_text("dambreak-2d").replace("end_time_s = 0.2", "end_time_s = 0.03")
    text = text.replace("[output]", "[output]\nfigures = false")
    path = tmp_path / "tiny.toml"
    path.write_text(text + VARIANTS)
    return load_scenario(path)


def test_variants_expand_with_their_overrides(tmp_path):
    s = tiny(tmp_path)
    names = [(n, v.name, v.numerics.spacing_m, v.material.viscosity_m2_s) for n, v in expand(s)]
    assert names == [
        ("coarse", "dambreak-2d-coarse", 0.025, 1e-6),
        ("viscous", "dambreak-2d-viscous", 0.025, 1e-3),
    ]


def test_gully_bingham_variant_unsets_the_stop_criterion():
    """--set key=none removes the key: the Bingham-only gully runs to end_time_s (the
    paper's "never stops" needs the run to go on), the full model keeps its stop."""
    variants = dict(expand(load_scenario("gully-terrain")))
    assert variants["full"].stop.kinetic_energy_fraction == 0.01
    assert variants["bingham"].stop.kinetic_energy_fraction is None
    assert variants["bingham"].stop.not_before_s == variants["full"].stop.not_before_s
    assert variants["bingham"].material.rheology == "bingham"


def test_dask_cluster_gives_the_local_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    from nadare.variants import DaskExecutor

    s = tiny(tmp_path)
    ended: list[str] = []
    local = run_comparison(
        s, tmp_path / "local", LocalExecutor(workers=2), threads=1, on_done=ended.append
    )
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = run_comparison(
            s, tmp_path / "dask", DaskExecutor(client), threads=1, on_done=ended.append
        )
    # each executor reports every variant once as it ends
    assert sorted(Path(d).relative_to(tmp_path).as_posix() for d in ended) == [
        "dask/coarse",
        "dask/viscous",
        "local/coarse",
        "local/viscous",
    ]
    for name in ("coarse", "viscous"):
        a, b = run_json(local / name), run_json(remote / name)
        assert a["status"] == b["status"] == "completed"
        assert a["scenario_sha256"] == b["scenario_sha256"]
        ta, tb = table(local / name), table(remote / name)
        for column in ("t", "max_speed", "kinetic_energy", "front"):
            np.testing.assert_array_equal(ta[column], tb[column])
    # the two variants really differ
    assert not np.array_equal(
        table(local / "coarse")["kinetic_energy"], table(local / "viscous")["kinetic_energy"]
    )
    assert (remote / "report.html").exists() and (local / "report.md").exists()
    assert json.loads((remote / "variants.json").read_text())["executor"] == "DaskExecutor"
    # rerun: both variants are found finished and skipped
    again = run_comparison(s, tmp_path / "local", LocalExecutor(workers=2), threads=1)
    assert json.loads((again / "variants.json").read_text())["ran"] == []


def test_default_workers_keep_every_core_busy(monkeypatch):
    """cores + 1 processes, never more than the variants: with 3 variants on 2 cores no
    core idles while the last one runs alone."""
    monkeypatch.setattr("nadare.variants.os.cpu_count", lambda: 2)
    assert [default_workers(k) for k in (1, 2, 3, 5, 12)] == [1, 2, 3, 3, 3]
    monkeypatch.setattr("nadare.variants.os.cpu_count", lambda: None)
    assert default_workers(4) == 2


LONG_VARIANTS = """
[[variants]]
name = "water"
set = []

[[variants]]
name = "viscous"
set = ["material.viscosity_m2_s=0.0001"]
"""


def long_comparison(tmp_path) -> Path:
    """Two dam-break variants that run for a minute or more each: long enough to stop."""
    text = builtin_text("dambreak-2d").replace("end_time_s = 0.2", "end_time_s = 3.0")
    text = text.replace("[output]", "[output]\nfigures = false")
    path = tmp_path / "long.toml"
    path.write_text(text + LONG_VARIANTS)
    return path


def start_comparison(path: Path, out: Path):
    """The comparison in its own process, once both variants are stepping; returns the
    process and the worker pids (read from each variant's run.lock)."""
    import os
    import subprocess
    import sys
    import time

    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "nadare", "run", str(path), "--out", str(out), "--workers", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 240
    pids = {}
    while len(pids) < 2 or not all(
        (out / n / "timeseries.csv").exists() and table(out / n)["t"].size > 3 for n in pids
    ):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        for name in ("water", "viscous"):
            try:
                pids[name] = json.loads((out / name / "run.lock").read_text())["pid"]
            except (OSError, ValueError, KeyError):
                pass
        time.sleep(0.1)
    return proc, pids


def gone(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_sigterm_to_a_comparison_stops_every_worker(tmp_path):
    """SIGTERM to the comparison's process left its workers running as orphans."""
    import signal

    out = tmp_path / "out"
    proc, pids = start_comparison(long_comparison(tmp_path), out)
    assert proc.pid not in pids.values()  # the variants run in worker processes
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(120) == 143, proc.communicate()
    for name, pid in pids.items():
        assert gone(pid), f"worker {pid} of {name} still runs"
        info = run_json(out / name)
        assert info["status"] == "interrupted", info["reason"]
        assert "SIGTERM" in info["reason"] and 0 < info["time_s"] < 3.0
        assert (out / name / "checkpoint.h5").exists()
    assert "interrupted" in json.loads((out / "variants.json").read_text())
    assert (out / "report.md").exists()


def test_workers_end_when_the_comparison_is_killed(tmp_path):
    """kill -9 of the comparison's process: each worker notices that its parent has
    gone, ends its run cleanly and exits."""
    import signal
    import time

    out = tmp_path / "out"
    proc, pids = start_comparison(long_comparison(tmp_path), out)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    deadline = time.time() + 120
    while not all(gone(p) for p in pids.values()):
        assert time.time() < deadline, "workers outlived the comparison"
        time.sleep(0.2)
    for name in pids:
        assert run_json(out / name)["status"] == "interrupted"


def test_stopping_a_comparison_on_dask_stops_its_runs(tmp_path):
    """The comparison's stop reaches variants running on a Dask cluster (an Event)."""
    import threading

    distributed = pytest.importorskip("distributed")
    from nadare.interrupt import StopRequest
    from nadare.variants import DaskExecutor

    s = load_scenario(long_comparison(tmp_path))
    stop = StopRequest()
    out = tmp_path / "dask"

    def stop_when_running() -> None:
        import time

        while not all((out / n / "timeseries.csv").exists() for n in ("water", "viscous")):
            time.sleep(0.1)
        time.sleep(1.0)
        stop.set("interrupted by SIGTERM", 15)

    watcher = threading.Thread(target=stop_when_running, daemon=True)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        watcher.start()
        run_comparison(s, out, DaskExecutor(client), threads=1, stop=stop)
        assert not client.processing() or not any(client.processing().values())
    for name in ("water", "viscous"):
        info = run_json(out / name)
        assert info["status"] == "interrupted", info["reason"]
        assert 0 < info["time_s"] < 3.0


def test_running_an_interrupted_comparison_again_continues_its_runs(tmp_path):
    """Variants stopped part-way are resumed from their checkpoints, not started over."""
    from nadare.interrupt import StopRequest

    s = tiny(tmp_path)
    s = s.model_copy(update={"variants": s.variants[:1]})  # one variant: "coarse"
    polls = []
    stop = StopRequest()
    stop.also(lambda: polls.append(1) or ("interrupted by SIGTERM" if len(polls) > 25 else None))
    out = tmp_path / "cmp"
    run_comparison(s, out, LocalExecutor(workers=1), threads=1, stop=stop)
    first = run_json(out / "coarse")
    assert first["status"] == "interrupted" and 0 < first["steps"]
    assert "interrupted" in json.loads((out / "variants.json").read_text())
    run_comparison(s, out, LocalExecutor(workers=1), threads=1)
    again = run_json(out / "coarse")
    assert again["status"] == "completed"
    assert "resuming" in (out / "coarse" / "run.log").read_text()
    steps = table(out / "coarse")["step"]
    assert np.array_equal(steps, np.arange(steps.size)) and steps[-1] > first["steps"]
