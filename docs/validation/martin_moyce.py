"""Martin & Moyce (1952) dam break: resolution study of nadare's 2D MPS model.

Runs the built-in ``dambreak-2d`` scenario (column a x 2a, a = 0.05715 m) at spacings a/20,
a/30 and a/40, single-threaded and one after another, into ``--work``; or, with
``--from DIR``, reuses runs made earlier (DIR/a20, DIR/a30, DIR/a40). For each resolution:

* surge front: Z = x_front/a against T = t sqrt(2g/a) (Table 2), time shifted so that the
  simulated front passes Z = 1.44 at T = 1.19; mean and max relative error of Z over
  T in [0.8, 2.8] (``nadare.analysis.validation.compare_surge_front``). A run that stopped
  early is compared over the part of the window it reached, and then all runs are also
  compared over the window that every run reached (an extra column);
* residual height at the back wall: H = h/(2a) against tau = t sqrt(g/a) (Table 6). From
  each snapshot, h is the centre height of the highest fluid particle with x < 1.5 l0, plus
  l0/2. The table gives the mean |H_sim - H_ref| over the Table 6 points the run reached,
  with the front's time shift applied (as plotted) and without it.

Writes martin_moyce_front.png and martin_moyce_residual.png next to this file and prints a
markdown table.

    python docs/validation/martin_moyce.py [--work /tmp/nadare-mm | --from DIR]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.analysis.validation import (  # noqa: E402
    MARTIN_MOYCE_A,
    compare_surge_front,
    read_reference_csv,
)
from nadare.io.vtk import read_vtu  # noqa: E402

A, G = MARTIN_MOYCE_A, 9.81
DIVISIONS = {20: "-", 30: "--", 40: ":"}  # n in l0 = a/n -> line style
SETTINGS = ("numerics.end_time_s=0.6", "output.snapshot_interval_s=0.01", "output.figures=false")
HERE = Path(__file__).resolve().parent
REF = HERE.parents[1] / "tests" / "data" / "validation"


def run(out: Path, spacing: float, max_minutes: float) -> None:
    """One ``nadare run`` (``python -m nadare``, so it runs the nadare this script imports, e.g.
    from PYTHONPATH); a run over ``max_minutes`` is killed (and then left out)."""
    cmd = [sys.executable, "-m", "nadare", "run", "dambreak-2d", "--out", str(out), "-q"]
    cmd += ["--threads", "1"]
    for setting in (f"numerics.spacing_m={spacing!r}", *SETTINGS):
        cmd += ["--set", setting]
    try:
        subprocess.run(cmd, check=False, timeout=60 * max_minutes)
    except subprocess.TimeoutExpired:
        print(f"{out.name}: over {max_minutes} min, left out")


def front_comparison(ts: np.ndarray, table2: dict[str, np.ndarray], hi: float = 2.8):
    """compare_surge_front over T in [0.8, hi], or over the part of it that a run which
    stopped early reached (the window shrinks one reference point at a time); None if the
    front never passes Z = 1.44."""
    T_ref = table2["T"][(table2["T"] >= 0.8) & (table2["T"] <= hi)]
    for top in sorted(T_ref, reverse=True):
        try:
            return compare_surge_front(ts["t"], ts["front"], table2, a=A, g=G, window=(0.8, top))
        except ValueError:
            continue
    return None


def residual_height(out: Path, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and heights h (m) of the fluid column at the back wall, from the snapshots."""
    pvd = (out / "particles.pvd").read_text()
    times, heights = [], []
    for t, name in re.findall(r'timestep="([^"]+)" part="0" file="([^"]+)"', pvd):
        points, fields = read_vtu(out / name)
        wall = (fields["kind"] == 0) & (points[:, 0] < 1.5 * spacing)
        times.append(float(t))
        heights.append(points[wall, 1].max() + 0.5 * spacing if wall.any() else 0.0)
    return np.array(times), np.array(heights)


def mean_abs_error(tau: np.ndarray, H: np.ndarray, table6: dict[str, np.ndarray]) -> str:
    reached = table6["tau"] <= tau[-1]
    dH = np.abs(np.interp(table6["tau"][reached], tau, H) - table6["H"][reached])
    return f"{dH.mean():.3f} ({reached.sum()} pts)" if reached.any() else "–"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/nadare-mm"))
    parser.add_argument("--from", dest="reuse", type=Path, help="reuse the runs in this folder")
    parser.add_argument("--max-minutes", type=float, default=12.0)
    args = parser.parse_args()
    work = args.reuse or args.work
    table2 = read_reference_csv(REF / "martin_moyce_1952_n2_2_surge_front_table2.csv")
    table6 = read_reference_csv(REF / "martin_moyce_1952_n2_2_residual_height_table6.csv")

    runs = {}  # n -> (run.json, time series, own comparison)
    for n in DIVISIONS:
        out = work / f"a{n}"
        if args.reuse is None:
            run(out, A / n, args.max_minutes)
        if not (out / "run.json").exists():
            continue
        ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
        cmp = front_comparison(ts, table2)
        if cmp is None:
            print(f"a/{n}: the front never passes Z = 1.44; left out")
            continue
        runs[n] = (json.loads((out / "run.json").read_text()), ts, cmp)
    common = min(cmp.T.max() for _, _, cmp in runs.values())
    # a column over the window every run reached, only if some run stopped before its end
    partial = common < max(cmp.T.max() for _, _, cmp in runs.values())

    fig_z, ax_z = plt.subplots(figsize=(6, 4.5))
    fig_h, ax_h = plt.subplots(figsize=(6, 4.5))
    rows = []
    for n, (info, ts, cmp) in runs.items():
        spacing = A / n
        label = f"a/{n} (l0 = {1e3 * spacing:.2f} mm)"
        T = ts["t"] * np.sqrt(2 * G / A) + cmp.shift
        ax_z.plot(T, np.maximum.accumulate(ts["front"] / A), DIVISIONS[n], label=label)
        t_w, h_w = residual_height(work / f"a{n}", spacing)
        tau, H = t_w * np.sqrt(G / A), h_w / (2 * A)
        tau_shift = cmp.shift / np.sqrt(2)  # the front's shift, from T to tau units
        ax_h.plot(tau + tau_shift, H, DIVISIONS[n], label=label)
        both = front_comparison(ts, table2, hi=common)
        stop = "" if info["status"] == "completed" else f" at t = {info['time_s']:.3f} s"
        stop += "" if info["status"] == "completed" else f" ({info['reason']})"
        rows.append(
            f"| a/{n} | {1e3 * spacing:.3f} | {info['particles']['fluid']} "
            f"| {info['status']}{stop} | {info['steps']} | {info['wall_time_s']:.0f} "
            f"| {cmp.shift:+.3f} | {cmp.T.max():.2f} ({cmp.T.size}) "
            f"| {100 * cmp.mean_relative_error:.1f} % | {100 * cmp.max_relative_error:.1f} % "
            + (f"| {100 * both.mean_relative_error:.1f} % " if partial else "")
            + f"| {mean_abs_error(tau + tau_shift, H, table6)} "
            f"| {mean_abs_error(tau, H, table6)} |"
        )

    ax_z.plot(table2["T"], table2["Z"], "ko", mfc="none", label="Martin & Moyce (1952), Table 2")
    ax_z.axvspan(0.8, 2.8, color="0.9", zorder=0, label="compared, T in [0.8, 2.8]")
    ax_z.set(xlabel=r"$T = t\sqrt{2g/a}$ + shift (Z = 1.44 at T = 1.19)", xlim=(0, 4))
    ax_z.set(ylabel=r"$Z = x_{front}/a$", ylim=(1, 5))
    ax_h.plot(table6["tau"], table6["H"], "ko", mfc="none", label="Martin & Moyce (1952), Table 6")
    ax_h.set(xlabel=r"$\tau = t\sqrt{g/a}$ + the front's shift", xlim=(0, 8))
    ax_h.set(ylabel=r"$H = h/(2a)$ at the back wall", ylim=(0, 1.05))
    for fig, ax, name in ((fig_z, ax_z, "front"), (fig_h, ax_h, "residual")):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("2D dam break, n² = 2: nadare MPS vs Martin & Moyce (1952)", fontsize=9)
        fig.tight_layout()
        fig.savefig(HERE / f"martin_moyce_{name}.png", dpi=120)

    print(
        "| l0 | l0 (mm) | fluid particles | status | steps | wall (s) | shift ΔT "
        "| Z compared up to T (points) | mean rel. error Z | max rel. error Z "
        + (f"| mean rel. error Z, T ≤ {common:.2f} " if partial else "")
        + "| mean \\|ΔH\\| (shifted) | mean \\|ΔH\\| (no shift) |"
    )
    print("|---" * (13 if partial else 12) + "|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
