"""A child of a com1DFA parent beside the parent (docs/avakot.md): what passed each of
the child's gates in both models, the force on the structures, and both peak pressures
on one map.

The parent's volume through a gate is measured from com1DFA's time-step fields exactly
as its flow through the child's inflow line is (io/com1dfa.py, section_hydrographs), on
the child's clock (parent time − the inflow's time_offset_s). For a gate along a dam's
crest that is the volume over the crest: com1DFA's dam (its ``dam`` option, on by
default when Inputs/DAM holds one) reflects the particles that reach the crest line, so
its number says how much com1DFA lets over, and nadare's how much the 3D flow over the
dam's body lets over.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.io.com1dfa import field_steps, line_volume, section_hydrographs  # noqa: E402
from nadare.io.results import read_run_json  # noqa: E402
from nadare.io.tables import read_table  # noqa: E402

log = logging.getLogger("nadare")


def parent_gate_volumes(
    parent: Path, dem: Path, gates: dict[str, list], offset: float
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per gate (name -> plan line [[x, y], [x, y]]) of the child: (t (s, the child's
    clock: the parent's minus ``offset``), volume (m³) the com1DFA parent in ``parent``
    passed through the line since its first saved time); ``dem`` the terrain."""
    simulation = read_run_json(parent)["simulation"]
    steps = field_steps(parent / "Outputs" / "com1DFA" / "peakFiles", simulation)
    lines = {name: (np.array(line), 1) for name, line in gates.items()}
    out = {}
    for name, rows in section_hydrographs(steps, dem, lines).items():
        t, v = line_volume(rows)
        out[name] = (t - offset, v)
    return out


def compare(
    results: Path,
    parent: Path,
    dem: Path,
    gates: dict[str, list],
    offset: float,
    title: str,
    figures: bool = True,
) -> dict[str, Any]:
    """run.json's "com1dfa" entry of the child in ``results``: per gate the volume passed
    by the end in the child and in the parent (:func:`parent_gate_volumes`, over the
    child's time span), and figures/com1dfa_gates.png (when ``figures``)."""
    results = Path(results)
    parent_dir = Path(parent)
    parent = parent_gate_volumes(parent_dir, Path(dem), gates, offset)
    child = read_table(results / "gates.csv") if (results / "gates.csv").is_file() else {}
    forces = (
        read_table(results / "structures.csv") if (results / "structures.csv").is_file() else {}
    )
    t_end = float(child["t"][-1]) if child.get("t") else 0.0
    volumes = {}
    for name, (t, v) in parent.items():
        mine = np.asarray(child.get(f"{name}_volume", [0.0]), float)
        volumes[name] = {
            "nadare_m3": float(mine[-1]),
            "com1dfa_m3": float(np.interp(t_end, t, v)) if t.size else 0.0,
            "com1dfa_whole_run_m3": float(v[-1]) if v.size else 0.0,
        }
    out: dict[str, Any] = {"parent": str(parent_dir), "time_offset_s": offset, "gates": volumes}
    if figures and parent:
        out["figure"] = _figure(results, title, parent, child, forces)
    return out


def _figure(results: Path, title: str, parent, child, forces) -> str:
    """figures/com1dfa_gates.png: volume through each gate against time in both models,
    and the force on each structure in the child."""
    panels = 2 if forces.get("t") else 1
    fig, axes = plt.subplots(panels, 1, figsize=(7, 3.2 * panels + 0.8), sharex=True, dpi=110)
    axes = np.atleast_1d(axes)
    for k, (name, (t, v)) in enumerate(parent.items()):
        colour = f"C{k % 10}"
        if child.get(f"{name}_volume"):
            axes[0].plot(child["t"], child[f"{name}_volume"], color=colour, label=f"{name}: nadare")
        axes[0].plot(t, v, "--", color=colour, label=f"{name}: com1DFA")
    axes[0].set_ylabel("volume passed (m³)")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].grid(alpha=0.3)
    axes[0].set_title(f"{title}: nadare (solid) and its com1DFA parent (dashed)")
    if panels == 2:
        for key in forces:
            if key.endswith("_force"):
                name = key[: -len("_force")]
                axes[1].plot(forces["t"], np.asarray(forces[key]) / 1e3, label=name)
        axes[1].set_ylabel("force on the structure (kN)")
        axes[1].legend(fontsize=8)
        axes[1].grid(alpha=0.3)
    t_end = float(child["t"][-1]) if child.get("t") else None
    if t_end:  # com1DFA's curves go on to its own end
        for ax in axes:
            ax.axvline(t_end, color="0.4", lw=0.8, ls=":")
        axes[0].annotate("this run's end", (t_end, 0.0), fontsize=7, rotation=90, va="bottom")
    axes[-1].set_xlim(left=0.0)
    axes[-1].set_xlabel("t (s, this run's clock)")
    fig.tight_layout()
    path = results / "figures" / "com1dfa_gates.png"
    fig.savefig(path)
    plt.close(fig)
    return "figures/com1dfa_gates.png"
