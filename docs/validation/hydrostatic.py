"""Hydrostatic column at rest: nadare's 2D MPS pressure against p = rho g (H - z).

Runs the built-in ``hydrostatic-2d`` scenario (a 0.1 m wide tank, 0.2 m of liquid,
l0 = 5 mm, nu = 0.01 m^2/s, to t = 1 s, snapshots every 0.1 s) single-threaded into
``--work``/nu1e-2 and, unless ``--no-low-viscosity``, the same with
``material.viscosity_m2_s=1e-3`` into ``--work``/nu1e-3 (the "known limit" of
docs/numerics.md: the lattice at rest is not stable at that viscosity); with ``--from DIR``
it reuses runs made earlier there. From the final snapshot (t = 1 s) of each run:

* the relative pressure error |p - rho g (H - z)| / (rho g (H - z)) of the fluid particles
  more than 3 l0 from the side walls and the floor and more than 6 l0 below the top, the
  criterion of tests/test_hydrostatic.py (max and mean);
* the same, and the mean p - rho g (H - z) in Pa, per band of depth H - z below the
  initial surface, for the particles more than 3 l0 from the side walls;
* the drift of the fluid particles from t = 0 (matched by id), in units of l0.

Writes hydrostatic_pressure.png next to this file and prints markdown tables.

    python docs/validation/hydrostatic.py [--work /tmp/nadare-hydro | --from DIR]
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

from nadare.io.vtk import read_vtu  # noqa: E402

WIDTH, H, L0, RHO, G = 0.1, 0.2, 0.005, 1000.0, 9.81
CASES = {  # folder -> (label, extra --set)
    "nu1e-2": ("ν = 0.01 m²/s (the scenario)", ()),
    "nu1e-3": (
        "ν = 0.001 m²/s (known limit: lattice not stable)",
        ("material.viscosity_m2_s=1e-3",),
    ),
}
BANDS = [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 10), (10, 20), (20, 37)]  # l0
HERE = Path(__file__).resolve().parent


def run(out: Path, settings: tuple[str, ...]) -> None:
    """One ``nadare run`` (``python -m nadare``, so it runs the nadare this script imports)."""
    cmd = [sys.executable, "-m", "nadare", "run", "hydrostatic-2d", "--out", str(out), "-q"]
    cmd += ["--threads", "1"]
    for setting in ("output.figures=false", *settings):
        cmd += ["--set", setting]
    subprocess.run(cmd, check=False)


def snapshot(out: Path, index: int):
    return read_vtu(out / "snapshots" / f"particles_{index:05d}.vtu")


def analyse(out: Path) -> dict:
    points, fields = snapshot(out, 10)
    fluid = fields["kind"] == 0
    x, z, p = points[fluid, 0], points[fluid, 1], fields["pressure"][fluid]
    expected = RHO * G * (H - z)
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.abs(p - expected) / expected
    away = (x > 3 * L0) & (x < WIDTH - 3 * L0)
    inner = away & (z > 3 * L0) & (z < H - 6 * L0)
    depth = (H - z) / L0
    bands = []
    for lo, hi in BANDS:
        sel = away & (depth >= lo) & (depth < hi)
        if sel.any():
            dp = p[sel] - expected[sel]
            bands.append((lo, hi, sel.sum(), dp.mean(), relative[sel].mean(), relative[sel].max()))

    p0, f0 = snapshot(out, 0)
    o0, o1 = np.argsort(f0["id"]), np.argsort(fields["id"])
    moved = f0["kind"][o0] == 0
    drift = np.linalg.norm(points[o1] - p0[o0], axis=1)[moved] / L0
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    return dict(
        info=json.loads((out / "run.json").read_text()),
        depth=depth * L0,
        p=p,
        expected=expected,
        inner=inner,
        n_inner=int(inner.sum()),
        max_rel=relative[inner].max(),
        mean_rel=relative[inner].mean(),
        bands=bands,
        max_drift=drift.max(),
        mean_drift=drift.mean(),
        top=z.max() + 0.5 * L0,
        kinetic_energy=ts["kinetic_energy"][-1],
        max_speed=ts["max_speed"][-1],
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/nadare-hydro"))
    parser.add_argument("--from", dest="reuse", type=Path, help="reuse the runs in this folder")
    parser.add_argument("--no-low-viscosity", action="store_true", help="only the scenario")
    args = parser.parse_args()
    work = args.reuse or args.work
    cases = dict(list(CASES.items())[:1]) if args.no_low_viscosity else CASES

    results = {}
    for name, (_, settings) in cases.items():
        if args.reuse is None:
            run(work / name, settings)
        if (work / name / "snapshots" / "particles_00010.vtu").exists():
            results[name] = analyse(work / name)
        else:
            status = json.loads((work / name / "run.json").read_text())
            print(f"{name}: no snapshot at t = 1 s ({status['status']}: {status['reason']})")

    fig, axes = plt.subplots(len(results), 2, figsize=(9, 4 * len(results)), squeeze=False)
    line = np.linspace(0, H, 2)
    for (ax_p, ax_d), (name, r) in zip(axes, results.items(), strict=True):
        rest = ~r["inner"]
        ax_p.plot(r["depth"][rest], r["p"][rest] / 1e3, ".", ms=3, c="0.6", label="excluded")
        ax_p.plot(r["depth"][r["inner"]], r["p"][r["inner"]] / 1e3, ".", ms=3, label="compared")
        ax_p.plot(line, RHO * G * line / 1e3, "k-", lw=1, label=r"$\rho g (H - z)$")
        ax_p.set(xlabel="depth H − z (m)", ylabel="pressure (kPa)", title=CASES[name][0])
        dp = r["p"] - r["expected"]
        ax_d.plot(r["depth"][rest], dp[rest], ".", ms=3, c="0.6", label="excluded")
        ax_d.plot(r["depth"][r["inner"]], dp[r["inner"]], ".", ms=3, label="compared")
        ax_d.axhline(0, c="k", lw=1)
        ax_d.axhline(-RHO * G * L0 / 4, c="k", ls=":", lw=1, label=r"$-\rho g\, l_0/4$")
        ax_d.set(xlabel="depth H − z (m)", ylabel=r"p − $\rho g (H - z)$ (Pa)")
        ax_d.set_title(f"max drift {r['max_drift']:.2f} l0 at t = 1 s", fontsize=9)
        for ax in (ax_p, ax_d):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("2D hydrostatic column, l0 = 5 mm, t = 1 s (fluid particles)", fontsize=10)
    fig.tight_layout()
    fig.savefig(HERE / "hydrostatic_pressure.png", dpi=120)

    print(
        "| run | status | steps | wall (s) | compared particles | max rel. error "
        "| mean rel. error | max drift (l0) | mean drift (l0) | top (m) | KE at 1 s (J/m) "
        "| max speed at 1 s (m/s) |"
    )
    print("|---" * 12 + "|")
    for name, r in results.items():
        i = r["info"]
        print(
            f"| {name} | {i['status']} | {i['steps']} | {i['wall_time_s']:.0f} | {r['n_inner']} "
            f"| {100 * r['max_rel']:.1f} % | {100 * r['mean_rel']:.2f} % "
            f"| {r['max_drift']:.3f} | {r['mean_drift']:.3f} | {r['top']:.4f} "
            f"| {r['kinetic_energy']:.2e} | {r['max_speed']:.2e} |"
        )
    for name, r in results.items():
        print(f"\n{name}: per depth band (particles more than 3 l0 from the side walls)\n")
        print(
            "| depth H − z (l0) | particles | mean p − ρg(H − z) (Pa) | mean rel. error "
            "| max rel. error |"
        )
        print("|---" * 5 + "|")
        for lo, hi, n, dp, mean, mx in r["bands"]:
            print(f"| {lo}–{hi} | {n} | {dp:+.1f} | {100 * mean:.1f} % | {100 * mx:.1f} % |")


if __name__ == "__main__":
    main()
