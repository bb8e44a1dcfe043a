"""Bingham slump test (Pashias et al. 1996): final slump s' against τ' for nadare's 3D model.

A cylinder of Bingham material (φ = 0, c = τ_y), height H0 = diameter = 0.1 m, stands on the
floor of an open tank and is released at t = 0. τ' = τ_y/(ρ g H0), s' = (H0 − H)/H0 with H
the height of the pile on its axis; Pashias et al. (1996), J. Rheol. 40, 1179–1189:
s' = 1 − 2τ'(1 − ln 2τ'). Otsuka et al. (2009, Annual J. Hydraulic Eng. JSCE 53, 1063–1068)
validated their MPS snow model this way.

For each case (resolution l0 = H0/n, τ', plate) this writes a scenario TOML into ``--work``
and runs it single-threaded with ``python -m nadare`` (the interpreter running this
script, so PYTHONPATH picks the nadare), one case after the other; ``--from DIR`` reuses
the runs there. Measured from every snapshot (every 0.05 s): H = the highest centre of the
fluid particles within 1.5 l0 of the axis, plus l0/2 (so H = H0 at t = 0). s' is taken at
t = END_TIME_S = 1.0 s (≈ 10 √(H0/g)); the creep rate ds'/dt is fitted over t ∈ [0.6, 1].

Plates: ``no-slip`` — wall_viscosity_m2_s = (η + m τ_y)/ρ, the material's own unyielded
(γ̇ → 0) viscosity, with the no-slip mirror walls; ``slip`` — wall_viscosity_m2_s = η/ρ
(the plastic viscosity only: no yield stress at the plate, which then barely holds);
``yielding`` — the stress-divergence viscous operator with the wall pairs at each fluid
particle's own apparent viscosity (``viscous_operator = "stress"``, ``wall_viscosity =
"fluid"``: a no-slip plate at which the material yields; docs/numerics.md), with
Δt ≤ 0.25 ms: the configuration of tests/test_slump.py. The other plates run at 0.5 ms.

Writes slump_curve.png (s' against τ', the Pashias curve) and slump_history.png (s'(t))
next to this file and prints a markdown table.

    python docs/validation/slump.py [--work /tmp/nadare-slump | --from DIR]
        [--divisions 10 15] [--taus 0.05 0.1 ...] [--slip-taus 0.1 0.2 0.3]
        [--yielding-taus 0.1 0.2 0.3] [--yielding-divisions 10] [--yielding-dt-ms 0.25]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.io.vtk import read_vtu  # noqa: E402

H0, RHO, G = 0.1, 1000.0, 9.81
ETA, M = 1.0, 100.0  # plastic viscosity (Pa s), regularisation (s, the default)
END_TIME_S, SNAPSHOT_S, CREEP_FROM_S = 1.0, 0.05, 0.6
#: The numerics of a viscoplastic column at rest (docs/numerics.md, "Viscoplastic material
#: at rest"): incremental projection with three pressure–viscosity sweeps per step, the
#: viscous free-surface pressure, the shear rate of the predicted velocity (Δt below).
NUMERICS = """projection = "incremental"
coupling_iterations = 3
surface_pressure = "viscous"
shear_rate_velocity = "predicted"
"""
#: Δt cap (s) per plate: 0.5 ms, and 0.25 ms for the yielding plate (tests/test_slump.py;
#: its results change with Δt down to 0.125 ms, docs/validation.md, fourth study)
MAX_DT_S = {"yielding": 0.00025}
TAUS = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45)
HERE = Path(__file__).resolve().parent


def pashias(tau):
    """s' of Pashias et al. (1996) (cylinder, Tresca yield), for 0 < τ' < 0.5."""
    tau = np.asarray(tau, dtype=float)
    return 1.0 - 2.0 * tau * (1.0 - np.log(2.0 * tau))


PLATE_LABELS = {"yielding": "stress operator, yielding plate"}
#: numerics lines added for a plate (docs/numerics.md, "Viscous operator and wall pairs")
PLATE_NUMERICS = {"yielding": 'viscous_operator = "stress"\nwall_viscosity = "fluid"\n'}


def tank_size(tau: float, plate: str) -> float:
    """Side of the square tank (m): ≥ 4 l0 of floor beyond the pile at every run made."""
    if plate == "slip":
        return 0.6
    return 0.36 if tau < 0.1 else 0.3


def scenario_toml(tau: float, n: int, plate: str) -> str:
    l0 = H0 / n
    tau_y = tau * RHO * G * H0
    nu_wall = (ETA + M * tau_y) / RHO if plate == "no-slip" else ETA / RHO
    size = tank_size(tau, plate)
    return f"""name = "slump-tau{tau:g}-n{n}-{plate}"
description = "Bingham slump test, Pashias et al. (1996): tau' = {tau:g}, l0 = H0/{n}"
dimension = 3

[material]
rheology = "bingham"
density_kg_m3 = {RHO!r}
plastic_viscosity_pa_s = {ETA!r}
cohesion_pa = {tau_y!r}
friction_angle_deg = 0.0
regularisation_s = {M!r}
wall_viscosity_m2_s = {nu_wall!r}

[domain]
kind = "tank"
size_m = [{size!r}, {size!r}, {3 * l0!r}]

[[release]]
kind = "cylinder"
center_m = [{size / 2!r}, {size / 2!r}]
radius_m = {H0 / 2!r}
height_m = {H0!r}

[numerics]
spacing_m = {l0!r}
end_time_s = {END_TIME_S!r}
{NUMERICS}{PLATE_NUMERICS.get(plate, "")}max_dt_s = {MAX_DT_S.get(plate, 0.0005)!r}

[output]
snapshot_interval_s = {SNAPSHOT_S!r}
checkpoint_interval_s = {END_TIME_S!r}
figures = false
"""


def case_name(tau: float, n: int, plate: str) -> str:
    return f"n{n}-{plate}-tau{tau:g}"


def run(out: Path, tau: float, n: int, plate: str, max_minutes: float) -> None:
    """One single-threaded ``nadare run``; a run over ``max_minutes`` is killed (left out)."""
    out.mkdir(parents=True, exist_ok=True)
    toml = out.parent / f"{out.name}.toml"
    toml.write_text(scenario_toml(tau, n, plate))
    cmd = [sys.executable, "-m", "nadare", "run", str(toml), "--out", str(out), "-q"]
    try:
        subprocess.run([*cmd, "--threads", "1"], check=False, timeout=60 * max_minutes)
    except subprocess.TimeoutExpired:
        print(f"{out.name}: over {max_minutes} min, left out")


def centre_height(points: np.ndarray, fields: dict, centre: np.ndarray, l0: float) -> float:
    """Highest centre of the fluid particles within 1.5 l0 of the axis, plus l0/2 (m)."""
    fluid = fields["kind"] == 0
    p = points[fluid]
    near = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) < 1.5 * l0
    return float(p[near, 2].max() + 0.5 * l0) if near.any() else 0.0


def measure(out: Path, tau: float, n: int, plate: str) -> dict | None:
    """s'(t), the pile's radius and the run's summary; None while a run is unfinished."""
    info_path = out / "run.json"
    if not info_path.exists():
        return None
    info = json.loads(info_path.read_text())
    if info["status"] == "running":
        return None
    l0, size = H0 / n, tank_size(tau, plate)
    centre = np.array([size / 2, size / 2])
    pvd = (out / "particles.pvd").read_text()
    times, slump, radius = [], [], []
    for t, name in re.findall(r'timestep="([^"]+)" part="0" file="([^"]+)"', pvd):
        points, fields = read_vtu(out / name)
        fluid = fields["kind"] == 0
        times.append(float(t))
        slump.append((H0 - centre_height(points, fields, centre, l0)) / H0)
        r = np.hypot(points[fluid, 0] - centre[0], points[fluid, 1] - centre[1])
        radius.append(float(r.max() + 0.5 * l0))
    times, slump = np.array(times), np.array(slump)
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    late = times >= CREEP_FROM_S - 1e-9
    creep = np.polyfit(times[late], slump[late], 1)[0] if late.sum() >= 2 else np.nan
    last = ts["t"] >= ts["t"][-1] - 0.1 - 1e-9
    numerics = tomllib.loads((out / "scenario.toml").read_text()).get("numerics", {})
    return {
        "tau": tau,
        "n": n,
        "plate": plate,
        "max_dt_ms": 1e3 * numerics.get("max_dt_s", 0.0),
        "status": info["status"],
        "t_end": float(times[-1]),
        "s": float(slump[-1]),
        "s_at_0.6": float(np.interp(0.6, times, slump)),
        "creep_per_s": float(creep),
        "max_speed_last_0.1s": float(ts["max_speed"][last].max()),
        "radius_m": radius[-1],
        "fluid": info["particles"]["fluid"],
        "total": info["particles"]["total"],
        "steps": info["steps"],
        "wall_s": info["wall_time_s"],
        "times": times.tolist(),
        "slump": slump.tolist(),
    }


def table(results: list[dict]) -> str:
    head = (
        "| l0 | plate | Δt ≤ (ms) | τ' | s' Pashias | s' at 1 s | s' − Pashias | s' at 0.6 s"
        " | creep ds'/dt"
        " (1/s, 0.6–1 s) | max speed last 0.1 s (m/s) | pile radius (m) | fluid | total"
        " particles | steps | wall (s) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in results:
        ref = float(pashias(r["tau"]))
        rows.append(
            f"| H0/{r['n']} | {r['plate']} | {r['max_dt_ms']:g} | {r['tau']:g} | {ref:.3f} |"
            f" {r['s']:.3f} |"
            f" {r['s'] - ref:+.3f} | {r['s_at_0.6']:.3f} | {r['creep_per_s']:.3f} |"
            f" {r['max_speed_last_0.1s']:.4f} | {r['radius_m']:.3f} | {r['fluid']} |"
            f" {r['total']} | {r['steps']} | {r['wall_s']:.0f} |"
        )
    return head + "\n".join(rows)


MARKERS = {
    ("no-slip", 10): "o",
    ("no-slip", 15): "s",
    ("no-slip", 20): "D",
    ("slip", 10): "^",
    ("yielding", 10): "x",
    ("yielding", 15): "+",
}


def plot_curve(results: list[dict], path: Path) -> None:
    tau = np.linspace(0.01, 0.5, 300)
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    ax.plot(tau, pashias(tau), "k-", label="Pashias et al. (1996), Tresca yield")
    ax.plot(
        tau, pashias(np.sqrt(3) / 2 * tau), "k:", lw=1, label="same with von Mises (τ' → √3/2 τ')"
    )
    ax.fill_between(tau, pashias(tau) - 0.06, pashias(tau) + 0.06, color="0.9", label="± 0.06")
    for (plate, n), marker in MARKERS.items():
        sel = [r for r in results if r["plate"] == plate and r["n"] == n]
        if sel:
            ax.plot(
                [r["tau"] for r in sel],
                [r["s"] for r in sel],
                marker,
                mfc="none" if plate == "slip" else None,
                label=f"nadare, l0 = H0/{n}, {PLATE_LABELS.get(plate, plate + ' plate')},"
                f" Δt ≤ {sel[0]['max_dt_ms']:g} ms",
            )
    ax.set_xlabel("τ' = τ_y / (ρ g H0)")
    ax.set_ylabel("s' = (H0 − H) / H0")
    ax.set_xlim(0, 0.5)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    ax.set_title(
        f"Bingham slump at t = {END_TIME_S:g} s, H0 = D = 0.1 m, η = 1 Pa s, m = 100 s",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_history(results: list[dict], path: Path) -> None:
    """s'(t) per resolution, of the test's configuration (the yielding plate) where the
    folder has it, else of the no-slip plate."""
    plate = "yielding" if any(r["plate"] == "yielding" for r in results) else "no-slip"
    sel = [r for r in results if r["plate"] == plate]
    ns = sorted({r["n"] for r in sel})
    fig, axes = plt.subplots(1, len(ns), figsize=(5.2 * len(ns), 4.2), squeeze=False)
    for ax, n in zip(axes[0], ns, strict=True):
        sel_n = sorted((r for r in sel if r["n"] == n), key=lambda r: r["tau"])
        for r in sel_n:
            c = f"C{int(round(r['tau'] / 0.05)) % 10}"
            ax.plot(r["times"], r["slump"], "-", color=c, label=f"τ' = {r['tau']:g}")
            ax.axhline(float(pashias(r["tau"])), color=c, ls=":", lw=1)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("s'")
        label = PLATE_LABELS.get(plate, plate + " plate")
        dt = sel_n[0]["max_dt_ms"]
        ax.set_title(f"l0 = H0/{n}, Δt ≤ {dt:g} ms, {label}\n(dotted: Pashias)", fontsize=9)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/nadare-slump"))
    parser.add_argument("--from", dest="reuse", type=Path, help="reuse the runs in this folder")
    parser.add_argument("--divisions", type=int, nargs="*", default=[10, 15])
    parser.add_argument("--taus", type=float, nargs="+", default=list(TAUS))
    parser.add_argument("--slip-taus", type=float, nargs="*", default=[0.1, 0.2, 0.3])
    parser.add_argument("--yielding-taus", type=float, nargs="*", default=[])
    parser.add_argument("--yielding-divisions", type=int, nargs="*", default=[10])
    parser.add_argument(
        "--yielding-dt-ms",
        type=float,
        default=1e3 * MAX_DT_S["yielding"],
        help="Δt cap of the yielding plate (ms); keep one --work folder per value",
    )
    parser.add_argument("--max-minutes", type=float, default=15.0)
    args = parser.parse_args()
    MAX_DT_S["yielding"] = 1e-3 * args.yielding_dt_ms
    work = args.reuse or args.work
    cases = [(t, n, "no-slip") for n in args.divisions for t in args.taus]
    cases += [(t, 10, "slip") for t in args.slip_taus]
    cases += [(t, n, "yielding") for n in args.yielding_divisions for t in args.yielding_taus]
    if args.reuse is None:
        for tau, n, plate in cases:
            run(work / case_name(tau, n, plate), tau, n, plate, args.max_minutes)
    # every finished run in the folder, so runs made by separate invocations are plotted too
    results = []
    for out in sorted(work.glob("n*-*-tau*")):
        m = re.fullmatch(r"n(\d+)-(no-slip|slip|yielding)-tau([0-9.]+)", out.name)
        if m and out.is_dir():
            r = measure(out, float(m[3]), int(m[1]), m[2])
            if r is not None:
                results.append(r)
    results.sort(key=lambda r: (r["plate"] != "no-slip", r["n"], r["tau"]))
    (work / "results.json").write_text(json.dumps(results, indent=1))
    print(table(results))
    plot_curve(results, HERE / "slump_curve.png")
    plot_history(results, HERE / "slump_history.png")


if __name__ == "__main__":
    main()
