"""Step cost benchmark: µs per particle-step and its split, peak memory per particle.

Cases (issue 2): the 2D dam break at ~7,000 particles and the 3D dam break at
~100,000 particles (fluid + wall + dummy), a fixed number of steps after warm-up, at 1
and 2 numba threads. Each case runs in its own process so that peak memory is its own.

    python benchmarks/bench_step.py            # both cases, 1 and 2 threads
    python benchmarks/bench_step.py --quick    # smaller, for a smoke test

Prints a table and writes benchmarks/out/bench_step.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

SNOW = ['material.rheology="bingham-dilatant"', 'numerics.viscous="implicit"']
#: the stress-divergence operator: one block CG for the three components (viscous.py)
SNOW_STRESS = [*SNOW, 'numerics.viscous_operator="stress"']
CASES = {
    # name: (scenario, spacing m, warm-up steps, timed steps, extra overrides)
    "2d-7k": ("dambreak-2d", 0.0013, 20, 200, []),
    "3d-100k": ("dambreak-3d", 0.0066, 3, 10, []),
    "3d-100k-snow": ("dambreak-3d", 0.0066, 3, 10, SNOW),
    "3d-100k-snow-stress": ("dambreak-3d", 0.0066, 3, 10, SNOW_STRESS),
}
QUICK = {
    "2d-7k": ("dambreak-2d", 0.0028575, 5, 50, []),
    "3d-100k": ("dambreak-3d", 0.02, 2, 5, []),
    "3d-100k-snow": ("dambreak-3d", 0.02, 2, 5, SNOW),
    "3d-100k-snow-stress": ("dambreak-3d", 0.02, 2, 5, SNOW_STRESS),
}


def measure(
    scenario: str,
    spacing: float,
    warmup: int,
    steps: int,
    threads: int,
    solver: str,
    extra: list[str],
) -> dict:
    """Run inside a child process: build the case, step it, report timings and memory."""
    import numba
    import numpy as np

    from nadare.scenario.build import build_geometry, build_particles, build_step, resolve
    from nadare.scenario.load import load_scenario
    from nadare.simulation.diagnostics import max_speed
    from nadare.state import Kind
    from nadare.step.timestep import stable_dt

    numba.set_num_threads(threads)
    tiny = resolve(load_scenario(scenario, ["numerics.spacing_m=0.02", *extra]))
    tiny_particles = build_particles(tiny, build_geometry(tiny))
    build_step(tiny, build_geometry(tiny)).advance(tiny_particles, 1e-4)
    del tiny_particles  # all kernels are now loaded; what follows is the case's own memory
    s = resolve(
        load_scenario(
            scenario,
            [f"numerics.spacing_m={spacing}", f'numerics.pressure_solver="{solver}"', *extra],
        )
    )
    geo = build_geometry(s)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    particles = build_particles(s, geo)
    stepper = build_step(s, geo)
    totals: dict[str, float] = {}
    iterations = []
    viscous_iterations = []
    wall = 0.0
    for k in range(warmup + steps):
        dt = stable_dt(max_speed(particles), spacing, s.numerics.courant, s.numerics.max_dt_s)
        t0 = time.perf_counter()
        info = stepper.advance(particles, dt)
        if k >= warmup:
            wall += time.perf_counter() - t0
            iterations.append(info.iterations)
            viscous_iterations.append(info.viscous_iterations)
            for key, v in info.timings.items():
                totals[key] = totals.get(key, 0.0) + v
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    n = particles.n
    ps = n * steps
    floor = _floors(particles.position, stepper.neighbors, totals.get("neighbors", 0.0) / steps)
    floor["cg"] = _cg_floor(stepper, particles, dt, floor["triad_gb_s"] * 1e9)
    return {
        "scenario": scenario,
        "spacing_m": spacing,
        "threads": threads,
        "solver": solver,
        "overrides": extra,
        "mean_viscous_iterations": float(np.mean(viscous_iterations)),
        "particles": n,
        "fluid": particles.count(Kind.FLUID),
        "steps": steps,
        "seconds_per_step": wall / steps,
        "particle_steps_per_s": ps / wall,
        "us_per_particle_step": wall / ps * 1e6,
        "split_us_per_particle_step": {k: v / ps * 1e6 for k, v in totals.items()},
        "mean_cg_iterations": float(np.mean(iterations)),
        "neighbor_pairs_per_particle": stepper.neighbors.pairs / n,
        "peak_rss_mib": rss1 / 1024,
        "state_peak_bytes_per_particle": (rss1 - rss0) * 1024 / n,
        "floor": floor,
    }


def _floors(position, neighbors, neighbor_s_per_step: float) -> dict:
    """The floor figures of this run (benchmarks/floors.py) beside what the step did,
    measured after the steps so that they do not count in the step's peak memory."""
    from floors import figures

    return figures(position, neighbors, neighbor_s_per_step)


def _cg_floor(stepper, particles, dt: float, triad_bytes_s: float) -> dict:
    """One more step (after the memory was read), whose pressure system gives the CG
    iteration's time against its floor (floors.cg_iteration)."""
    from floors import cg_iteration

    systems = []
    solve = stepper.solver.solve
    stepper.solver.solve = lambda system, x: systems.append(system) or solve(system, x)
    stepper.advance(particles, dt)
    stepper.solver.solve = solve
    return cg_iteration(systems[0], triad_bytes_s)


def _cg_text(cg: dict | None) -> str:
    if cg is None:
        return ""
    return (
        f"; one CG iteration {cg['iteration_ms']:.2f} ms, its bytes at the triad bandwidth "
        f"{cg['floor_ms']:.2f} ms ({cg['iteration_vs_floor']:.1f}x)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    ap.add_argument("--threads", type=int, action="append")
    ap.add_argument("--solver", action="append", choices=["cg", "amg"])
    ap.add_argument("--child", nargs=7, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        scen, spacing, warm, steps, threads, solver, extra = args.child
        row = measure(
            scen, float(spacing), int(warm), int(steps), int(threads), solver, json.loads(extra)
        )
        print(json.dumps(row))
        return
    cases = QUICK if args.quick else CASES
    rows = []
    for name in args.case or sorted(cases):
        scen, spacing, warm, steps, extra = cases[name]
        for threads, solver in [
            (t, v) for v in args.solver or ["cg"] for t in args.threads or [1, 2]
        ]:
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--child",
                    scen,
                    str(spacing),
                    str(warm),
                    str(steps),
                    str(threads),
                    solver,
                    json.dumps(extra),
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["case"] = name
            rows.append(row)
            split = " ".join(f"{k}={v:.2f}" for k, v in row["split_us_per_particle_step"].items())
            print(
                f"{name:8s} {solver:3s} threads={threads} n={row['particles']:7d} "
                f"{row['seconds_per_step'] * 1e3:8.1f} ms/step "
                f"{row['particle_steps_per_s']:10.0f} p-steps/s "
                f"{row['us_per_particle_step']:6.2f} µs/p-step [{split}] "
                f"CG {row['mean_cg_iterations']:.0f} it, "
                f"{row['state_peak_bytes_per_particle']:.0f} B/particle, "
                f"peak {row['peak_rss_mib']:.0f} MiB",
                flush=True,
            )
            f = row["floor"]
            print(
                f"{'':8s} floors: triad {f['triad_gb_s']:.1f} GB/s; neighbour list built at "
                f"{f['neighbor_build_mpairs_s']:.0f} Mpairs/s, a bare pass over it runs at "
                f"{f['bare_pair_loop_mpairs_s']:.0f} Mpairs/s "
                f"(build / bare = {f['neighbor_build_vs_bare']:.2f})" + _cg_text(f["cg"]),
                flush=True,
            )
    machine = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "processor": platform.processor(),
    }
    outdir = Path(__file__).parent / "out"
    outdir.mkdir(exist_ok=True)
    tag = "_".join([*(args.solver or ["cg"]), *(args.case or [])])
    (outdir / f"bench_step_{tag}.json").write_text(
        json.dumps({"machine": machine, "rows": rows}, indent=2)
    )


if __name__ == "__main__":
    main()
