"""Comparisons with external reference data (shared/validation) and closed forms."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Martin & Moyce (1952) column width a (m) for the n² = 2 experiment.
MARTIN_MOYCE_A = 0.05715


def read_reference_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV with '#' comment lines and a header row, as columns."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln and not ln.startswith("#")]
    head = [h.strip() for h in lines[0].split(",")]
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {h: data[:, i] for i, h in enumerate(head)}


@dataclass
class SurgeFrontComparison:
    """Martin & Moyce surge front: simulated Z(T) after the time shift, and the errors."""

    shift: float
    T: np.ndarray
    Z_sim: np.ndarray
    Z_ref: np.ndarray
    mean_relative_error: float
    max_relative_error: float


def compare_surge_front(
    t: np.ndarray,
    front: np.ndarray,
    reference: dict[str, np.ndarray],
    a: float = MARTIN_MOYCE_A,
    g: float = 9.81,
    align_Z: float = 1.44,
    align_T: float = 1.19,
    window: tuple[float, float] = (0.8, 2.8),
) -> SurgeFrontComparison:
    """Z = x_front/a against T = t √(2g/a) (Martin & Moyce 1952, Table 2).

    Time is shifted so that the simulated front passes ``align_Z`` at ``align_T``
    (the usual treatment of the uncertain gate release, shared/validation/README.md);
    errors are |Z_sim − Z_ref| / Z_ref at the reference points with T in ``window``.
    """
    T_sim = np.asarray(t) * np.sqrt(2 * g / a)
    Z_sim = np.maximum.accumulate(np.asarray(front) / a)
    k = int(np.searchsorted(Z_sim, align_Z))
    if k == 0 or k >= Z_sim.size:
        raise ValueError(f"the simulated front never passes Z = {align_Z}")
    T_cross = np.interp(align_Z, Z_sim[k - 1 : k + 1], T_sim[k - 1 : k + 1])
    shift = align_T - T_cross
    T_ref, Z_ref = reference["T"], reference["Z"]
    sel = (T_ref >= window[0]) & (T_ref <= window[1])
    T_eval = T_ref[sel]
    if T_eval.max() > T_sim[-1] + shift:
        raise ValueError(
            f"the simulation ends at T = {T_sim[-1] + shift:.2f}, before T = {T_eval.max():.2f}"
        )
    Z_at = np.interp(T_eval, T_sim + shift, Z_sim)
    rel = np.abs(Z_at - Z_ref[sel]) / Z_ref[sel]
    return SurgeFrontComparison(
        float(shift), T_eval, Z_at, Z_ref[sel], float(rel.mean()), float(rel.max())
    )
