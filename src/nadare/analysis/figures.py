"""PNG figures: particle snapshots and time series."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.io.tables import read_table  # noqa: E402
from nadare.state import Kind  # noqa: E402


def plot_particles(
    path: Path,
    position: np.ndarray,
    kind: np.ndarray,
    value: np.ndarray,
    label: str,
    title: str,
    spacing: float,
) -> None:
    """Side view (x–z) of the particles: fluid coloured by ``value``, walls grey, snow
    cover blue, deposit orange.

    In 3D all particles are projected on the x–z plane (fluid drawn over walls).
    """
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    wall = kind != Kind.FLUID
    x, z = position[:, 0], position[:, -1]
    span = max(np.ptp(x), np.ptp(z), spacing)
    size = max(0.5, (spacing / span * 500) ** 2 * 0.6)
    shades = {Kind.ERODIBLE: ("#9ecae1", "snow cover"), Kind.DEPOSITED: ("#e6550d", "deposit")}
    plain = wall & ~np.isin(kind, list(shades))
    ax.scatter(x[plain], z[plain], s=size, c="0.6", marker="s", linewidths=0)
    for k, (colour, name) in shades.items():
        m = kind == k
        if m.any():
            ax.scatter(x[m], z[m], s=size, c=colour, marker="s", linewidths=0, label=name)
    if np.isin(kind, list(shades)).any():
        ax.legend(loc="upper right", fontsize=8)
    fluid = ~wall
    sc = ax.scatter(x[fluid], z[fluid], s=size, c=value[fluid], cmap="viridis", linewidths=0)
    fig.colorbar(sc, ax=ax, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_timeseries(results: Path) -> Path:
    """Front position, max speed and kinetic energy against time (figures/timeseries.png)."""
    results = Path(results)
    table = read_table(results / "timeseries.csv")
    t = np.asarray(table["t"])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True, dpi=110)
    for ax, key, label in zip(
        axes,
        ["front", "max_speed", "kinetic_energy"],
        ["front position (m)", "max speed (m/s)", "kinetic energy (J or J/m)"],
        strict=True,
    ):
        ax.plot(t, table[key])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    out = results / "figures" / "timeseries.png"
    fig.savefig(out)
    plt.close(fig)
    return out
