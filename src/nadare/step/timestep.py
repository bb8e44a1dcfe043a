"""Adaptive time step (SPEC §4: Courant number ≤ 0.2)."""

from __future__ import annotations


def stable_dt(
    max_speed: float,
    spacing: float,
    courant: float,
    dt_max: float,
    max_viscosity: float = 0.0,
    diffusion_number: float = 0.0,
    gravity: float = 0.0,
) -> float:
    """Δt = min(dt_max, C l0 / |u|max, C √(l0 / |g|), D l0² / νmax) in seconds.

    The force condition C √(l0/|g|) (as in SPH, Monaghan 1992) bounds the first steps
    from rest, when |u|max = 0. The diffusion limit (D ≈ 0.1, explicit viscous term)
    applies only when ``diffusion_number`` > 0; an implicit viscous solve passes 0.
    """
    dt = dt_max
    if gravity > 0.0:
        dt = min(dt, courant * (spacing / gravity) ** 0.5)
    if max_speed > 0.0:
        dt = min(dt, courant * spacing / max_speed)
    if diffusion_number > 0.0 and max_viscosity > 0.0:
        dt = min(dt, diffusion_number * spacing * spacing / max_viscosity)
    return dt
