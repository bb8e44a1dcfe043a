"""Implicit viscous term: (I − Δt ⟨ν∇²⟩) u* = u + Δt g, one solve per velocity component.

With the Laplacian model (eq 12) and pair viscosities ν_ij (harmonic mean between fluid
particles, ν_wall between fluid and wall), row i of the system is

    (1 + Δt c Σ_j ν_ij w_ij) u*_i − Δt c Σ_{j fluid} ν_ij w_ij u*_j = u_i + Δt g,
    c = 2d/(λ n0),

symmetric positive definite (ν_ij = ν_ji). Walls are at rest and no-slip: a wall
particle enters with the mirror velocity −β u_i (Morris et al. 1997), which only adds
Δt c ν_wall w (1 + β) to the diagonal. It is solved with the pressure equation's
matrix-free CG on the
same neighbour list, so Δt follows the Courant number, not the viscosity.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from nadare.operators.kernel import weight
from nadare.operators.mps import _distance, pair_viscosity


@njit(parallel=True, cache=True)
def assemble_viscous(
    position,
    offset,
    index,
    period,
    is_fluid,
    nu,
    nu_wall,
    depth,
    wall_dist,
    beta_max,
    re,
    n0,
    lam,
    dt,
    coeff,
    diag,
):
    """Pair coefficients Δt c ν_ij w_ij (float32, per neighbour entry) and diagonal."""
    n, dim = position.shape
    c = 2.0 * dim / (lam * n0)
    for i in prange(n):
        for a in range(offset[i], offset[i + 1]):
            coeff[a] = 0.0
        if not is_fluid[i]:
            diag[i] = 0.0
            continue
        d = 1.0
        for a in range(offset[i], offset[i + 1]):
            j = index[a]
            r = _distance(position, i, j, period)
            if r >= re:
                continue
            v = (
                dt
                * c
                * weight(r, re)
                * pair_viscosity(nu, i, j, is_fluid, nu_wall, depth, wall_dist, beta_max)
            )
            if is_fluid[j]:
                coeff[a] = v
            d += v
        diag[i] = d


def implicit_velocity(
    position,
    velocity,
    neighbors,
    is_fluid,
    nu,
    nu_wall,
    depth,
    wall_dist,
    beta_max,
    ref,
    dt,
    body,
    solve,
) -> tuple[np.ndarray, int]:
    """u* (n, d) from the implicit viscous step; ``solve(coeff, diag, b, x)`` → iterations.

    ``body``: the acceleration besides viscosity (m/s²), (d,) for gravity alone or (n, d)
    per particle (gravity minus the old pressure gradient of the incremental projection).

    Returns (u*, total CG iterations over the components).
    """
    coeff = np.empty(neighbors.index.shape[0], dtype=np.float32)
    diag = np.empty(position.shape[0])
    assemble_viscous(
        position,
        neighbors.offset,
        neighbors.index,
        neighbors.period,
        is_fluid,
        nu,
        nu_wall,
        depth,
        wall_dist,
        beta_max,
        ref.re_laplacian,
        ref.n0_laplacian,
        ref.lambda_laplacian,
        dt,
        coeff,
        diag,
    )
    fluid = is_fluid.astype(bool)
    u_star = np.zeros_like(velocity)
    iterations = 0
    body = np.broadcast_to(body, velocity.shape)
    for k in range(velocity.shape[1]):
        b = np.where(fluid, velocity[:, k] + dt * body[:, k], 0.0)
        x = np.ascontiguousarray(velocity[:, k])
        iterations += solve(coeff, diag, b, x)
        u_star[:, k] = x
    return u_star, iterations
