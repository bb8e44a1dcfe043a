"""Stopping on a 35° slope with a flat runout: the paper's Fig. 6 behaviour.

The release (4 m × 1 m, 2D; × 2 m periodic across the slope in 3D) slides down a 35°
slope (foot at x = 20 m, transition radius 5 m) over a 0.25 m snow cover on x ∈ [4, 16] m
into a 60 m flat runout. Two runs of one scenario:

- full: bingham-dilatant + erosion + deposition, stop when the kinetic energy falls below
  1 % of its peak (AvaFrame's criterion);
- bingham: Bingham only (no dilatant branch), erosion but no deposition, run to the same
  end time without a stop criterion.

Both use wall_viscosity_m2_s = 0.0625 (SPEC §2's "6.25 × 10⁻²" reading; with the printed
625 m²/s the snow sticks to the slope, docs/terrain_avakot.md and the pile notes).
Writes stopping_runout.png (front position along x against time, both models, 2D and 3D)
next to this file and prints a markdown table.

    python docs/validation/stopping.py [--work /tmp/nadare-stopping] [--dims 2 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tomli_w  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1] / "tests"))

from test_erosion import slope_scenario  # noqa: E402

SPACING = {2: 0.125, 3: 0.25}
END = 20.0


def scenario(dim: int, full: bool) -> dict:
    """The case of tests/test_erosion.py, with snapshots and a coarser time series."""
    sc = slope_scenario(dim, "bingham-dilatant" if full else "bingham", full, END, SPACING[dim])
    sc["name"] = f"stop{dim}d-{'full' if full else 'bingham'}"
    if not full:
        sc["stop"] = {}
    sc["output"] = {"snapshot_interval_s": 1.0, "timeseries_interval_s": 0.1}
    return sc


def run_case(work: Path, sc: dict, end: float) -> Path:
    sc["numerics"]["end_time_s"] = end
    path = work / f"{sc['name']}.toml"
    path.write_text(tomli_w.dumps(sc))
    out = work / sc["name"]
    subprocess.run(
        [sys.executable, "-m", "nadare", "run", str(path), "--out", str(out), "-q"], check=False
    )
    return out


def series(out: Path) -> dict[str, np.ndarray]:
    sys.path.insert(0, str(HERE.parents[1] / "src"))
    from nadare.io.tables import read_table

    return {k: np.asarray(v) for k, v in read_table(out / "timeseries.csv").items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--work", type=Path, default=Path("/tmp/nadare-stopping"))
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(args.dims), figsize=(6 * len(args.dims), 4), squeeze=False)
    print("| dim | l0 (m) | model | status | stop t (s) | front at stop (m) | eroded | deposited |")
    print("|---|---|---|---|---|---|---|---|")
    for ax, dim in zip(axes[0], args.dims, strict=True):
        full = run_case(args.work, scenario(dim, True), END)
        info = json.loads((full / "run.json").read_text())
        t_stop = info["stop"]["time_s"] or info["time_s"]
        only = run_case(args.work, scenario(dim, False), t_stop)
        for out, label in (
            (full, "bingham-dilatant + erosion + deposition"),
            (only, "bingham only"),
        ):
            d = json.loads((out / "run.json").read_text())
            ts = series(out)
            ax.plot(ts["t"], ts["front"], label=label)
            print(
                f"| {dim}D | {SPACING[dim]} | {label} | {d['status']} | "
                f"{d['time_s']:.2f} | {ts['front'][-1]:.2f} | {d['erosion']['eroded_total']} | "
                f"{d['erosion']['deposited_total']} |"
            )
        ax.axvline(t_stop, color="0.5", ls=":", lw=1)
        ax.axhline(20.0, color="0.7", lw=0.8)
        ax.text(0.2, 20.3, "foot of the slope", fontsize=8, color="0.4")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("front position x (m)")
        ax.set_title(f"{dim}D, l0 = {SPACING[dim]} m (35° slope, flat runout)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "stopping_runout.png", dpi=120)
    print(f"wrote {HERE / 'stopping_runout.png'}")


if __name__ == "__main__":
    main()
