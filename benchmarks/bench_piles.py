"""Step cost of the retarding-piles case (the default job) mid-flow, by phase.

Runs the ``piles-42deg`` base design (piles 0.5 m) to ``--at`` seconds once (the
checkpoint is kept in ``--work``), then, ``--repeats`` times, resumes a copy for
``--steps`` steps on one thread and reads the step time and its split from run.json
(the difference to the checkpoint's totals). Run it with another checkout first on
PYTHONPATH to compare versions on the same state, in the same session:

    python benchmarks/bench_piles.py                          # this checkout
    PYTHONPATH=/path/to/other/src python benchmarks/bench_piles.py --label other

Prints a table and writes benchmarks/out/bench_piles_<label>.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def prepare(work: Path, at: float) -> Path:
    """The base design run to ``at`` s (checkpoint at the end), made once."""
    base = work / f"piles-w050-{at:g}s"
    if (base / "checkpoint.h5").exists():
        return base
    cmd = [
        sys.executable, "-m", "nadare", "run", "piles-42deg", "--out", str(base), "-q",
        "--threads", "1", "--set", f"numerics.end_time_s={at}",
        "--set", "output.figures=false", "--set", "variants=[]",
    ]  # fmt: skip
    subprocess.run(cmd, check=True)
    return base


def time_steps(base: Path, work: Path, steps: int) -> dict:
    """Resume a copy of ``base`` for ``steps`` steps; ms per step, total and by phase."""
    from nadare.resume import resume

    copy = work / "resumed"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(base, copy)
    before = json.loads((copy / "run.json").read_text())
    scenario = copy / "scenario.toml"
    text = re.sub(r"(?m)^end_time_s = .*$", "end_time_s = 60.0", scenario.read_text())
    scenario.write_text(text)
    # the edited end time changes the scenario: force the resume (docs/reliability.md)
    resume(copy, threads=1, max_steps=steps, quiet=True, progress=False, force=True)
    after = json.loads((copy / "run.json").read_text())
    n = after["steps"] - before["steps"]
    phases = {
        k: (after["timings_s"][k] - before["timings_s"].get(k, 0.0)) / n * 1e3
        for k in after["timings_s"]
    }
    return {
        "steps": n,
        "ms_per_step": (after["wall_time_s"] - before["wall_time_s"]) / n * 1e3,
        "phases_ms": phases,
        "particles": after["particles"]["total"],
        "fluid": after["particles"]["fluid"],
    }


def floors_on(base: Path) -> dict:
    """The floor figures (benchmarks/floors.py) on the benchmark's state, one thread: the
    triad bandwidth, the step's neighbour list (built as the step builds it, timed)
    against a bare pass over it, and a CG iteration on the pressure system of one step
    from this state against the time its bytes take at the triad bandwidth."""
    import numba
    from floors import cg_iteration, figures

    from nadare.io.checkpoint import read_latest
    from nadare.scenario.build import build_step, check_scenario, resolve
    from nadare.scenario.load import load_scenario

    numba.set_num_threads(1)
    s = resolve(load_scenario(base / "scenario.toml"))
    particles = read_latest(base).particles
    step = build_step(s, check_scenario(s))
    step.settings.reorder_every = 0
    step.request_reorder()  # once, as the run does at its first step: cell order
    step.update_neighbors(particles)  # warm-up
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        step.update_neighbors(particles)
        times.append(time.perf_counter() - t0)
    out = figures(particles.position, step.neighbors, statistics.median(times))
    systems = []
    solve = step.solver.solve
    step.solver.solve = lambda system, x: systems.append(system) or solve(system, x)
    step.advance(particles, 0.004)  # one step (4 ms, the Courant step of the state)
    out["cg"] = cg_iteration(systems[0], out["triad_gb_s"] * 1e9)
    return out


def _cg_text(cg: dict | None) -> str:
    if cg is None:  # an older checkout
        return ""
    return (
        f"; one CG iteration ({cg['unknowns']:,} unknowns, {cg['entries']:,} stored "
        f"entries) {cg['iteration_ms']:.2f} ms against {cg['floor_ms']:.2f} ms for its "
        f"bytes at the triad bandwidth ({cg['iteration_vs_floor']:.1f}x)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/nadare-bench-piles"))
    ap.add_argument("--at", type=float, default=2.5, help="simulated s of the state (s)")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--label", default="this")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    base = prepare(args.work, args.at)
    import nadare

    runs = [time_steps(base, args.work, args.steps) for _ in range(args.repeats)]
    med = statistics.median(r["ms_per_step"] for r in runs)
    phases = {k: statistics.median(r["phases_ms"][k] for r in runs) for k in runs[0]["phases_ms"]}
    print(f"{args.label} ({Path(nadare.__file__).parent}): {runs[0]['particles']} particles")
    print(f"{'phase':<16}{'ms/step':>10}")
    for k, v in sorted(phases.items(), key=lambda kv: -kv[1]):
        print(f"{k:<16}{v:>10.1f}")
    print(f"{'whole step':<16}{med:>10.1f}   (median of {args.repeats} × {args.steps} steps)")
    floor = floors_on(base)
    print(
        f"floors: triad {floor['triad_gb_s']:.1f} GB/s; the step's neighbour list "
        f"({floor['neighbor_pairs']:,} pairs) built in {floor['neighbor_build_ms']:.1f} ms = "
        f"{floor['neighbor_build_mpairs_s']:.0f} Mpairs/s, a bare pass over it "
        f"{floor['bare_pair_loop_mpairs_s']:.0f} Mpairs/s "
        f"(build / bare = {floor['neighbor_build_vs_bare']:.2f})" + _cg_text(floor["cg"])
    )
    out = HERE / "out" / f"bench_piles_{args.label}.json"
    out.parent.mkdir(exist_ok=True)
    record = {
        "label": args.label,
        "source": str(Path(nadare.__file__).parent),
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "state_time_s": args.at,
        "median_ms_per_step": med,
        "median_phases_ms": phases,
        "floor": floor,
        "runs": runs,
    }
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
