"""Added cost of erosion / deposition per step (issue: target < 10 % of a step).

Runs the 3D 35°-slope case of tests/test_erosion.py (l0 = 0.25 m, snow cover on the
slope) for a fixed number of steps three ways — erosion + deposition on, both off (same
cover, which then acts as wall), and on again — each ``--repeats`` times in fresh
processes, and reports the median step time per particle-step and the share of the
``erosion`` phase in run.json's timings. Prints a table and writes
benchmarks/results_erosion.json.

    python benchmarks/bench_erosion.py [--steps 150] [--repeats 3] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import tomli_w

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from test_erosion import slope_scenario  # noqa: E402


def one(work: Path, name: str, erosion: bool, steps: int, threads: int) -> dict:
    sc = slope_scenario(3, "bingham-dilatant", True, 30.0, 0.25)
    sc["name"] = name
    sc["erosion"] = {"erosion": erosion, "deposition": erosion}
    sc["stop"] = {}
    sc["output"]["timeseries_interval_s"] = 0.1
    path = work / f"{name}.toml"
    path.write_text(tomli_w.dumps(sc))
    out = work / name
    code = (
        "from nadare.runner import run; import sys; "
        f"run(sys.argv[1], out=sys.argv[2], quiet=True, progress=False, max_steps={steps}, "
        f"threads={threads})"
    )
    subprocess.run([sys.executable, "-c", code, str(path), str(out)], check=True)
    info = json.loads((out / "run.json").read_text())
    step_time = sum(info["timings_s"].values())
    return {
        "us_per_particle_step": step_time / info["steps"] / info["particles"]["total"] * 1e6,
        "erosion_share": info["timings_s"].get("erosion", 0.0) / step_time,
        "particles": info["particles"]["total"],
        "eroded": info["erosion"]["eroded_total"],
        "deposited": info["erosion"]["deposited_total"],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    rows = {"on": [], "off": []}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for r in range(args.repeats):
            for mode in ("on", "off"):
                rows[mode].append(one(work, f"{mode}{r}", mode == "on", args.steps, args.threads))
    med = {m: statistics.median(x["us_per_particle_step"] for x in v) for m, v in rows.items()}
    share = statistics.median(x["erosion_share"] for x in rows["on"])
    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor()},
        "steps": args.steps,
        "threads": args.threads,
        "runs": rows,
        "median_us_per_particle_step": med,
        "ratio_on_off": med["on"] / med["off"],
        "median_erosion_phase_share": share,
    }
    print("| mode | µs / particle-step (median) | erosion phase share |")
    print("|---|---|---|")
    print(f"| erosion + deposition on | {med['on']:.2f} | {share:.1%} |")
    print(f"| off | {med['off']:.2f} | – |")
    print(f"ratio on/off = {med['on'] / med['off']:.3f}")
    (HERE / "results_erosion.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
