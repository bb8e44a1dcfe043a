"""Koshizuka's semi-implicit MPS step (SPEC §4, algorithm steps 1–4).

One call of :meth:`SemiImplicitStep.advance` moves the particles by one Δt:

1. neighbour list at rⁿ (radius max(re) + skin), reused by every operator of the step;
2. predictor u* = u + Δt (ν∇²u + g), r* = r + Δt u*, then the collision safeguard;
3. n* at r*, free-surface detection, pressure Poisson equation with the mixed source
   term, solved by a warm-started CG;
4. corrector u = u* − (Δt/ρ)⟨∇p⟩, r = r* + Δt (u − u*).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nadare.operators.kernel import ReferenceValues
from nadare.operators.mps import (
    number_density,
    pressure_gradient,
    velocity_divergence,
    viscous_acceleration,
)
from nadare.operators.neighbors import NeighborList, build_neighbor_list, locality_order
from nadare.operators.pressure import PoissonSystem, assemble_poisson, classify_unknowns
from nadare.operators.solvers import PressureSolver, SolveResult
from nadare.physics.collision import Collision
from nadare.state import Kind, Particles


@dataclass
class StepSettings:
    """Numerical parameters of the step (SI units; radii in metres).

    source_mode: "mixed" — RHS = (ρ/Δt)⟨∇·u*⟩ − γ (ρ/Δt²)(n* − n0)/n0
    (Tanaka & Masunaga 2010); "density" — RHS = −(ρ/Δt²)(n* − n0)/n0 (SPEC §4 step 3).
    """

    density: float
    gravity: np.ndarray
    surface_beta: float
    surface_count_beta: float
    source_mode: str
    source_relaxation: float
    neighbor_skin: float
    clip_negative_pressure: bool
    reorder_every: int
    wall_surface: str = "excluded"


@dataclass
class StepInfo:
    iterations: int = 0
    residual: float = 0.0
    converged: bool = True
    unknowns: int = 0
    surface: int = 0
    collisions: int = 0
    timings: dict[str, float] = field(default_factory=dict)


class SemiImplicitStep:
    """The MPS step. Walls are given by their particles (kinds WALL/DUMMY/...)."""

    def __init__(
        self,
        reference: ReferenceValues,
        settings: StepSettings,
        rheology,
        solver: PressureSolver,
        collision: Collision,
    ) -> None:
        self.ref = reference
        self.settings = settings
        self.rheology = rheology
        self.solver = solver
        self.collision = collision
        self.radius = max(reference.re_density, reference.re_laplacian) + settings.neighbor_skin
        self.steps_done = 0
        self.neighbors: NeighborList | None = None
        self.last_number_density: np.ndarray | None = None
        self.last_surface: np.ndarray | None = None

    # -- helpers -------------------------------------------------------------------------
    @staticmethod
    def masks(particles: Particles) -> tuple[np.ndarray, np.ndarray]:
        is_fluid = (particles.kind == Kind.FLUID).astype(np.uint8)
        in_pressure = (particles.kind != Kind.DUMMY).astype(np.uint8)
        return is_fluid, in_pressure

    def update_neighbors(self, particles: Particles) -> NeighborList:
        every = self.settings.reorder_every
        if every > 0 and self.steps_done % every == 0:
            particles.reorder(locality_order(particles.position, self.radius))
        seed = (particles.kind == Kind.FLUID).astype(np.uint8)
        self.neighbors = build_neighbor_list(particles.position, self.radius, seed)
        return self.neighbors

    # -- the step ------------------------------------------------------------------------
    def advance(self, particles: Particles, dt: float) -> StepInfo:
        info = StepInfo()
        clock = _PhaseClock(info.timings)
        nb = self.update_neighbors(particles)
        clock.lap("neighbors")
        is_fluid, in_pressure = self.masks(particles)
        u_star, r_star = self.predict(particles, nb, is_fluid, dt)
        info.collisions = self.collision.apply(r_star, u_star, nb, is_fluid, dt)
        n_star, count = number_density(r_star, nb.offset, nb.index, self.ref.re_density)
        clock.lap("operators")
        system, surface, active = self.assemble(
            r_star, u_star, n_star, count, nb, is_fluid, in_pressure, dt
        )
        clock.lap("ppe_assembly")
        result = self.solve_pressure(particles, system)
        clock.lap("ppe_solve")
        self.correct(particles, r_star, u_star, nb, is_fluid, active, dt)
        clock.lap("operators")
        info.iterations, info.residual, info.converged = (
            result.iterations,
            result.residual,
            result.converged,
        )
        info.unknowns = system.size
        info.surface = int(np.count_nonzero(surface & is_fluid))
        self.last_number_density = n_star
        self.last_surface = surface
        self.steps_done += 1
        return info

    def predict(self, particles: Particles, nb: NeighborList, is_fluid, dt: float):
        """u* = u + Δt(⟨ν∇²u⟩ + g), r* = r + Δt u* for fluid particles (step 1)."""
        nu = np.empty(particles.n)
        self.rheology.kinematic_viscosity(None, particles.pressure, nu)
        accel = np.empty_like(particles.velocity)
        viscous_acceleration(
            particles.position,
            particles.velocity,
            nb.offset,
            nb.index,
            is_fluid,
            nu,
            self.rheology.wall_viscosity,
            self.ref.re_laplacian,
            self.ref.n0_laplacian,
            self.ref.lambda_laplacian,
            accel,
        )
        fluid = is_fluid.astype(bool)
        accel[fluid] += self.settings.gravity
        u_star = particles.velocity + dt * accel
        r_star = particles.position + dt * u_star * fluid[:, None]
        return u_star, r_star

    def assemble(self, r_star, u_star, n_star, count, nb, is_fluid, in_pressure, dt):
        """Free surface, unknowns, coefficients and source term of the PPE (steps 2–3)."""
        ref, s = self.ref, self.settings
        unknown, surface = classify_unknowns(
            r_star,
            nb.offset,
            nb.index,
            n_star,
            count,
            is_fluid,
            in_pressure,
            s.surface_beta,
            ref.n0_density,
            s.surface_count_beta,
            ref.count0,
            ref.re_laplacian,
        )
        active = is_fluid | unknown
        if self.settings.wall_surface == "dirichlet":
            active = active | (surface & (in_pressure & ~is_fluid))
        coeff = np.empty(nb.index.shape[0], dtype=np.float32)
        diag = np.empty(r_star.shape[0])
        assemble_poisson(
            r_star,
            nb.offset,
            nb.index,
            active,
            unknown,
            ref.re_laplacian,
            ref.lambda_laplacian,
            ref.n0_laplacian,
            coeff,
            diag,
        )
        compression = (n_star - ref.n0_density) / ref.n0_density
        if s.source_mode == "mixed":
            div = velocity_divergence(
                r_star, u_star, nb.offset, nb.index, ref.re_density, ref.n0_density
            )
            laplacian_p = (s.density / dt) * div - s.source_relaxation * (
                s.density / dt**2
            ) * compression
        else:
            laplacian_p = -(s.density / dt**2) * compression
        rhs = np.where(unknown.astype(bool), -laplacian_p, 0.0)
        return PoissonSystem(nb.offset, nb.index, coeff, diag, unknown, rhs), surface, active

    def solve_pressure(self, particles: Particles, system: PoissonSystem) -> SolveResult:
        """Solve in place into ``particles.pressure`` (warm start: the previous pressure)."""
        result = self.solver.solve(system, particles.pressure)
        if self.settings.clip_negative_pressure:
            np.maximum(particles.pressure, 0.0, out=particles.pressure)
        return result

    def correct(self, particles, r_star, u_star, nb, is_fluid, active, dt):
        """u = u* − (Δt/ρ)⟨∇p⟩, r = r* + Δt(u − u*) (step 4); ``active`` as in the PPE."""
        grad = np.empty_like(r_star)
        pressure_gradient(
            r_star,
            particles.pressure,
            nb.offset,
            nb.index,
            is_fluid,
            active,
            self.ref.re_density,
            self.ref.n0_density,
            grad,
        )
        du = -(dt / self.settings.density) * grad
        particles.velocity = u_star + du
        particles.position = r_star + dt * du
        particles.velocity[~is_fluid.astype(bool)] = 0.0


class _PhaseClock:
    def __init__(self, sink: dict[str, float]) -> None:
        self.sink = sink
        self.t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.sink[name] = self.sink.get(name, 0.0) + now - self.t
        self.t = now
