"""The resolved pile comparison (docs/piles.md, issue 17): run piles-42deg-zoom at a given
l0, with repeats on a perturbed inflow, and summarise runs at several l0 in one table and
one figure.

    python scripts/zoom_study.py run --l0 0.25 --out results/zoom-0.25 [--repeats]
    python scripts/zoom_study.py summarise results/zoom-0.25 results/zoom-0.125 \\
        [--full results/piles-42deg] [--parent results/piles-42deg-parent-<hash>] \\
        [--json docs/figures/piles_zoom.json] \\
        [--figure docs/figures/piles_zoom.png]

``run`` runs the three designs (w0.50, w0.75, none) and, with --repeats, each again on a
perturbed inflow (REPEATS: the hydrograph read a few hundredths of a second later), so
that the spread of the repeats shows what a single realisation can tell apart.

``summarise`` reads each run's gates.csv (volume past the pile line against time),
run.json (peak force on the piles, stop, fed volume) and its final checkpoint (the
deposit in front of the row: deposited snow within 3 m upstream of the pile line) and
structures.csv (the impulse ∫F dt on the piles, from its rows: a steadier measure of the
load than the one-step peak), and
prints a table per l0 and design, the design difference w0.50 − w0.75 with its spread over
the repeats, and writes the JSON and the figure.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

DESIGNS = {
    "w0.50": [],
    "w0.75": ["structures.0.width_m=0.75", "structures.0.count=2"],
    "none": ["structures.0.enabled=false"],
}
#: Repeats on a perturbed inflow: the parent's hydrograph read 0.05 s / 0.03 s later
#: (inflows.0.time_offset_s), so that columns enter at other moments of the child's steps
#: and the flow is another realisation of the same hydrograph; times are shifted back
#: (to the parent's clock) when measured. (A different flux average, smoothing_s 0.05 s
#: against 0.1 s, was tried first: with hydrograph rows 0.1 s apart it leaves the
#: hydrograph as it is, and the runs were identical to 4 s.)
REPEATS = {
    "": [],
    "-t0.05": ["inflows.0.time_offset_s=0.05"],
    "-t0.03": ["inflows.0.time_offset_s=0.03"],
}
PILE_LINE_X = 21.2  # m, the gate 'pile-line' of piles-42deg(-zoom)
FRONT_OF_ROW_M = 3.0  # deposit "in front of the row": within this plan distance upstream
TIMES = (3.0, 3.5, 4.0, 5.0, 6.0)
#: the impulse on the piles is integrated to this time (s), which every run reached
IMPULSE_UNTIL_S = 6.0


def variants_toml(repeats: bool, only: list[str] | None = None) -> str:
    """The --set value of the study's variants (TOML inline array); ``only``: these
    variant names."""
    items = []
    for suffix, extra in REPEATS.items() if repeats else [("", [])]:
        for name, sets in DESIGNS.items():
            if only and f"{name}{suffix}" not in only:
                continue
            all_sets = ", ".join(json.dumps(s) for s in sets + extra)
            items.append(f'{{name = "{name}{suffix}", set = [{all_sets}]}}')
    return "[" + ", ".join(items) + "]"


def run(l0: float, out: Path, repeats: bool, workers: int, only: list[str] | None) -> int:
    cmd = [sys.executable, "-m", "nadare", "run", "piles-42deg-zoom", "--out", str(out)]
    variants = variants_toml(repeats, only)
    cmd += ["--set", f"numerics.spacing_m={l0}", "--set", f"variants={variants}"]
    cmd += ["--workers", str(workers)]
    print(" ".join(cmd), flush=True)
    return subprocess.call(cmd)


def _trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    """∫y dx by the trapezoid rule (np.trapezoid is numpy 2 only)."""
    y, x = np.asarray(y, float), np.asarray(x, float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _table(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {k: np.atleast_1d(data[k]) for k in data.dtype.names}


def deposit_in_front(run_dir: Path) -> float:
    """Deposited snow (m³) within FRONT_OF_ROW_M upstream of the pile line at the end."""
    from nadare.io.checkpoint import read_checkpoint
    from nadare.state import Kind

    p, _ = read_checkpoint(run_dir / "checkpoint.h5")
    x = p.position[p.kind == Kind.DEPOSITED, 0]
    l0 = spacing(run_dir)
    near = (x >= PILE_LINE_X - FRONT_OF_ROW_M) & (x < PILE_LINE_X)
    return float(near.sum()) * l0**3


def spacing(run_dir: Path) -> float:
    """l0 (m) of a run, from its scenario.toml."""
    import tomllib

    return tomllib.loads((run_dir / "scenario.toml").read_text())["numerics"]["spacing_m"]


def time_offset(run_dir: Path) -> float:
    """The inflow's time_offset_s (s): the run's t = 0 on the parent's clock."""
    import tomllib

    inflows = tomllib.loads((run_dir / "scenario.toml").read_text()).get("inflows", [])
    return float(inflows[0].get("time_offset_s", 0.0)) if inflows else 0.0


def measure(run_dir: Path) -> dict:
    """The numbers of one run (volumes in m³, force in kN, times in s)."""
    info = json.loads((run_dir / "run.json").read_text())
    gates = _table(run_dir / "gates.csv")
    t, v = gates["t"] + time_offset(run_dir), gates["pile-line_volume"]
    final = float(v[-1])
    t90 = float(t[np.argmax(v >= 0.9 * final)]) if final > 0 else float("nan")
    piles = info["terrain"]["structures"].get("piles", {})
    forces = _table(run_dir / "structures.csv")
    upto = forces["t"] <= IMPULSE_UNTIL_S + 1e-9
    impulse = (
        float(_trapezoid(forces["piles_force"][upto], forces["t"][upto])) / 1000.0
        if "piles_force" in forces
        else 0.0
    )
    fed = info["terrain"].get("inflows", {}).get("feed", {}).get("entered_volume_m3")
    return {
        "l0_m": spacing(run_dir),
        "status": info["status"],
        "stop_s": info["time_s"],
        "wall_s": info["wall_time_s"],
        "fed_m3": fed,
        "passed_m3": final,
        "passed_at": {f"{w:g}": float(np.interp(w, t, v)) for w in TIMES},
        "t90_s": t90,
        "peak_pile_force_kN": piles.get("peak_force_N", 0.0) / 1000.0,
        "pile_impulse_kNs": impulse,
        "deposit_in_front_m3": deposit_in_front(run_dir),
        "curve": {"t": t.tolist(), "volume_m3": v.tolist()},
    }


def _ended(run_dir: Path) -> bool:
    """A run that has ended and written its terrain results (not one still running)."""
    return "terrain" in json.loads((run_dir / "run.json").read_text())


def summarise(dirs: list[Path], full: Path | None, parent: Path | None = None) -> dict:
    """{label: {variant: numbers}} for each comparison directory (label: its l0), and the
    nest's parent run (the whole chute without piles) as variant 'none'."""
    out: dict[str, dict] = {}
    if parent is not None:
        out[f"parent (whole chute) l0 = {spacing(parent):g} m"] = {"none": measure(parent)}
    sources = [(d, "zoom") for d in dirs] + ([(full, "full chute")] if full else [])
    for d, what in sources:
        done = [r.parent for r in sorted(d.glob("*/run.json")) if _ended(r.parent)]
        runs = {r.name: measure(r) for r in done}
        if runs:  # directories of one l0 (e.g. repeats run later) are one group
            l0 = next(iter(runs.values()))["l0_m"]
            out.setdefault(f"{what} l0 = {l0:g} m", {}).update(runs)
    return out


def design_difference(runs: dict) -> dict:
    """w0.50 − w0.75 passed (m³) at TIMES and at the end, per repeat; mean and spread."""
    diffs = []
    for suffix in REPEATS:
        a, b = runs.get(f"w0.50{suffix}"), runs.get(f"w0.75{suffix}")
        if a and b:
            # at common times only: a run that failed or was interrupted ended early
            reached = min(a["stop_s"], b["stop_s"])
            row = {w: a["passed_at"][w] - b["passed_at"][w] for w in a["passed_at"]}
            row = {w: d for w, d in row.items() if float(w) <= reached}
            if all(m["status"] in ("stopped", "completed") for m in (a, b)):
                row["end"] = a["passed_m3"] - b["passed_m3"]
            diffs.append(row)
    if not diffs:
        return {}
    keys = [k for k in diffs[0] if all(k in d for d in diffs)]
    return {
        k: {
            "mean": float(np.mean([d[k] for d in diffs])),
            "min": float(np.min([d[k] for d in diffs])),
            "max": float(np.max([d[k] for d in diffs])),
            "n": len(diffs),
        }
        for k in keys
    }


def print_tables(study: dict) -> None:
    for label, runs in study.items():
        print(f"\n## {label}\n")
        head = ["variant", "status", "stop", "fed", "passed"]
        head += [f"by {w:g} s" for w in TIMES]
        head += ["t90", "peak pile force kN", "pile impulse to 6 s kN·s", "deposit in front m³"]
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for name, m in runs.items():
            cells = [name, m["status"], f"{m['stop_s']:.2f}"]
            cells.append("–" if m["fed_m3"] is None else f"{m['fed_m3']:.1f}")
            cells.append(f"{m['passed_m3']:.1f}")
            cells += [f"{m['passed_at'][f'{w:g}']:.1f}" for w in TIMES]
            cells += [f"{m['t90_s']:.2f}", f"{m['peak_pile_force_kN']:.1f}"]
            cells.append(f"{m['pile_impulse_kNs']:.1f}")
            cells.append(f"{m['deposit_in_front_m3']:.2f}")
            print("| " + " | ".join(cells) + " |")
        diff = design_difference(runs)
        if diff:
            print(
                "\nw0.50 − w0.75 passed (m³): "
                + "; ".join(
                    f"{k}: {v['mean']:+.2f} [{v['min']:+.2f}, {v['max']:+.2f}] (n = {v['n']})"
                    for k, v in diff.items()
                )
            )


def figure(study: dict, path: Path) -> None:
    """Passing curves per design at each l0 (left) and the design difference (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5))
    styles = ["-", "--", ":", "-."]
    colours = {"w0.50": "C0", "w0.75": "C1", "none": "C2"}
    for k, (label, runs) in enumerate(study.items()):
        for name in DESIGNS:
            m = runs.get(name)
            if m:
                c = m["curve"]
                ax.plot(
                    c["t"],
                    c["volume_m3"],
                    styles[k % 4],
                    color=colours[name],
                    label=f"{name}, {label}",
                )
        a, b = runs.get("w0.50"), runs.get("w0.75")
        if a and b:
            t = np.asarray(a["curve"]["t"])
            d = np.asarray(a["curve"]["volume_m3"]) - np.interp(
                t, b["curve"]["t"], b["curve"]["volume_m3"]
            )
            bx.plot(t, d, styles[k % 4], color="k", label=label)
            reps = [s for s in REPEATS if s and f"w0.50{s}" in runs and f"w0.75{s}" in runs]
            for s in reps:
                ra, rb = runs[f"w0.50{s}"]["curve"], runs[f"w0.75{s}"]["curve"]
                rd = np.asarray(ra["volume_m3"]) - np.interp(ra["t"], rb["t"], rb["volume_m3"])
                bx.plot(ra["t"], rd, styles[k % 4], color="0.6", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("volume past the pile line (m³)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    bx.axhline(0.0, color="0.3", lw=0.5)
    bx.set_xlabel("t (s)")
    bx.set_ylabel("w0.50 − w0.75 passed (m³); grey: perturbed inflow")
    bx.legend(fontsize=7)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("--l0", type=float, required=True)
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--repeats", action="store_true")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--only", help="comma-separated variant names (default: all)")
    s = sub.add_parser("summarise")
    s.add_argument("dirs", type=Path, nargs="+")
    s.add_argument("--full", type=Path)
    s.add_argument("--parent", type=Path)
    s.add_argument("--json", type=Path)
    s.add_argument("--figure", type=Path)
    args = ap.parse_args()
    if args.command == "run":
        only = args.only.split(",") if args.only else None
        return run(args.l0, args.out, args.repeats, args.workers, only)
    study = summarise(args.dirs, args.full, args.parent)
    print_tables(study)
    if args.json:
        slim = {
            lab: {n: {k: v for k, v in m.items() if k != "curve"} for n, m in runs.items()}
            for lab, runs in study.items()
        }
        for lab, runs in study.items():
            slim[lab]["w0.50 - w0.75"] = design_difference(runs)
        args.json.write_text(json.dumps(slim, indent=1))
    if args.figure:
        figure(study, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
