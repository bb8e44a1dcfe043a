"""Store the reference outputs of the behaviour-regression test (tests/test_regression.py).

For every case of tests/regression_cases.py (each built-in scenario; piles-42deg and
gully-terrain: each variant) run the short run in this process on one thread and keep,
in tests/data/regression/<case>/: timeseries.csv, gates.csv / structures.csv where the run
writes them, rasters/* (the terrain rasters as written: small deflate GeoTIFFs, or .asc +
.prj) and physics.json (the physics entries of run.json, regression_cases.PHYSICS).

    case                   end_time_s  steps  run time (1 thread, shared 2-core machine)
    dambreak-2d                 0.05     100    1.7 s
    dambreak-3d                 0.02      20    6.6 s   (39 566 particles)
    hydrostatic-2d              0.02      80    1.0 s
    piles-42deg-w0.50           0.3       32    6.9 s   (gate moved into the flow's reach)
    piles-42deg-w0.75           0.3       32    6.9 s
    piles-42deg-none            0.3       32    6.9 s
    gully-terrain-full          0.4       40    4.3 s
    gully-terrain-bingham       0.4       40    4.3 s
    (numba kernels already compiled; the end times and overrides: regression_cases.py)

Make the data from a clean checkout of the commit whose behaviour is the reference, on
one thread, e.g.

    git worktree add /tmp/regress-base HEAD
    PYTHONPATH=/tmp/regress-base/src NUMBA_NUM_THREADS=1 python scripts/make_regression_data.py
    git worktree remove /tmp/regress-base

``--case NAME`` (repeatable) remakes only those cases. The data folder's README.md
records the commit and the times.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _source_commit(module_file: str) -> str:
    """The commit of the nadare that is imported, and whether its src/ has edits."""
    src = Path(module_file).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(src), "status", "--porcelain", "--", "."],
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        return "unknown"
    return f"{head or 'unknown'}{' (with uncommitted edits in src/)' if dirty else ''}"


def main() -> int:
    sys.path.insert(0, str(ROOT / "tests"))
    import regression_cases as rc

    import nadare

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", action="append", choices=sorted(rc.CASES), help="only these")
    args = ap.parse_args()
    names = args.case or list(rc.CASES)
    missing = sorted(set(rc.builtin_case_names()) - set(rc.CASES))
    if missing:
        print(f"no case in tests/regression_cases.py for: {', '.join(missing)}")
        return 1
    commit = _source_commit(nadare.__file__)
    print(f"nadare from {nadare.__file__} at {commit}")
    rc.DATA.mkdir(parents=True, exist_ok=True)
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            case = rc.CASES[name]
            out = Path(tmp) / name
            t0 = time.perf_counter()
            rc.run_case(case, out)
            times[name] = time.perf_counter() - t0
            phys = rc.read_physics(out)
            dest = rc.DATA / name
            if dest.exists():
                shutil.rmtree(dest)
            dest.mkdir()
            for table in rc.TABLES:
                if (out / table).exists():
                    shutil.copy2(out / table, dest / table)
            if (out / "rasters").is_dir():
                shutil.copytree(out / "rasters", dest / "rasters")
            (dest / "physics.json").write_text(json.dumps(phys, indent=1) + "\n")
            print(
                f"{name:24s} end {case.end_time_s:<5g} s  {phys['status']:9s} "
                f"{phys['steps']:4d} steps  {times[name]:5.1f} s"
            )
    _write_readme(rc, commit, times)
    size = sum(f.stat().st_size for f in rc.DATA.rglob("*") if f.is_file())
    print(f"{rc.DATA}: {size / 1024:.0f} KiB")
    return 0


def _write_readme(rc, commit: str, times: dict[str, float]) -> None:
    readme = rc.DATA / "README.md"
    rows = []
    for name, case in rc.CASES.items():
        phys = json.loads((rc.DATA / name / "physics.json").read_text())
        took = f"{times[name]:.1f} s" if name in times else "(not remade)"
        rows.append(f"| {name} | {case.end_time_s:g} | {phys['steps']} | {took} |")
    readme.write_text(
        "# Reference outputs of the behaviour-regression test\n\n"
        "Made by `scripts/make_regression_data.py` from nadare at commit "
        f"{commit}, on one thread; compared by `tests/test_regression.py`. The cases, "
        "their end times and overrides are in `tests/regression_cases.py`. Each folder: "
        "`timeseries.csv`, `gates.csv` / `structures.csv` (terrain runs with gates / "
        "structures), `rasters/` (as written by the run) and `physics.json` (the physics "
        "entries of run.json).\n\n"
        "| case | end_time_s | steps | run time (last made) |\n|---|---|---|---|\n"
        + "\n".join(rows)
        + "\n\nRemake them only for an intended change of behaviour, from a clean checkout "
        "of the commit that makes it, and say so in the commit.\n"
    )


if __name__ == "__main__":
    raise SystemExit(main())
