"""Koshizuka's semi-implicit MPS step (SPEC §4, algorithm steps 1–4).

One call of :meth:`SemiImplicitStep.advance` moves the particles by one Δt:

1. neighbour list at rⁿ (radius max(re) + skin), reused by every operator of the step;
2. predictor: shear rate and apparent viscosity, u* = u + Δt (⟨ν∇²u⟩ + g) (explicit, or
   implicit in the viscous term), r* = r + Δt u*, then the collision safeguard;
3. n* at r*, free-surface detection, pressure Poisson equation with the mixed source
   term, solved by a warm-started CG;
4. corrector u = u* − (Δt/ρ)⟨∇p⟩, r = r* + Δt (u − u*), periodic wrap;
5. erosion / deposition (SPEC §3), when the scenario has it: kinds are swapped.

Options for viscoplastic material at rest (docs/numerics.md, "Viscoplastic material at
rest"; all off by default): ``projection = "incremental"`` — the predictor carries −⟨∇pⁿ⟩/ρ
and the PPE gives the increment (Goda 1979), repeated ``coupling_iterations`` times per
step (pressure–viscosity sweeps, stopped when the pressure changes by less than
``coupling_tolerance``); ``surface_pressure = "viscous"`` — free-surface particles take
the normal viscous stress 2η'D'_nn instead of p = 0; ``shear_rate_velocity =
"predicted"`` — γ̇ from the last u* (after the viscous solve) instead of uⁿ.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nadare.operators.kernel import ReferenceValues
from nadare.operators.mps import (
    number_density,
    pressure_gradient,
    shear_rate,
    surface_normal_stress,
    surface_strain_rate,
    velocity_divergence,
    viscous_acceleration,
    wall_distance,
)
from nadare.operators.neighbors import (
    NeighborList,
    build_neighbor_list,
    locality_order,
    sub_list,
)
from nadare.operators.pressure import (
    PoissonSystem,
    applied_laplacian,
    assemble_poisson,
    classify_unknowns,
    conjugate_gradient_columns,
)
from nadare.operators.solvers import PressureSolver, SolveResult
from nadare.operators.viscous import (
    implicit_stress_velocity,
    implicit_velocity,
    stress_viscous_acceleration,
)
from nadare.physics.collision import Collision
from nadare.state import Kind, Particles

#: Smallest fluid–wall-face distance (× l0) used in the no-slip mirror factor.
WALL_DISTANCE_FLOOR = 0.1

#: particles.extra key of u* kept for the next step's shear rate (m/s, (n, d)).
PREDICTED_VELOCITY = "predicted_velocity"

#: Relative diagonal shift of the pressure matrix (see :meth:`SemiImplicitStep.assemble`).
PRESSURE_REGULARISATION = 1.0e-9


@dataclass
class StepSettings:
    """Numerical parameters of the step (SI units; radii in metres).

    source_mode: "mixed" — RHS = (ρ/Δt)⟨∇·u*⟩ − γ (ρ/Δt²)(n* − n0)/n0
    (Tanaka & Masunaga 2010); "density" — RHS = −(ρ/Δt²)(n* − n0)/n0 (SPEC §4 step 3).
    viscous: "implicit" or "explicit". viscous_operator: "laplacian" — ⟨ν∇²u⟩ (eq 12);
    "stress" — ⟨∇·(2νD)⟩, which keeps (∇u)ᵀ∇ν (operators/viscous.py, docs/numerics.md).
    period / box_lo: periodic axes (0 = not periodic).
    projection: "standard" — the predictor has no pressure and the PPE gives p^{n+1};
    "incremental" — the predictor has the old pressure gradient and the PPE gives the
    increment p^{n+1} − pⁿ (Goda 1979; docs/numerics.md, "Viscoplastic material at rest", 1.).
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
    viscous: str = "explicit"
    viscous_operator: str = "laplacian"
    wall_viscosity: str = "constant"
    viscous_tolerance: float = 1e-8
    viscous_max_iterations: int = 2000
    mirror_beta_max: float = 6.0
    period: np.ndarray | None = None
    box_lo: np.ndarray | None = None
    projection: str = "standard"
    surface_pressure: str = "zero"
    shear_rate_velocity: str = "corrected"
    coupling_iterations: int = 1
    coupling_tolerance: float = 0.01


@dataclass
class StepInfo:
    iterations: int = 0
    residual: float = 0.0
    converged: bool = True
    viscous_iterations: int = 0
    coupling_iterations: int = 1
    viscosity_capped: int = 0
    unknowns: int = 0
    surface: int = 0
    collisions: int = 0
    eroded: int = 0
    deposited: int = 0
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
        erosion=None,
    ) -> None:
        self.ref = reference
        self.settings = settings
        self.rheology = rheology
        self.solver = solver
        self.collision = collision
        #: erosion / deposition model (physics/erosion.py), applied after the corrector
        self.erosion = erosion
        self.radius = max(reference.re_density, reference.re_laplacian) + settings.neighbor_skin
        dim = reference.dim
        self.period = np.zeros(dim) if settings.period is None else np.asarray(settings.period)
        self.box_lo = np.zeros(dim) if settings.box_lo is None else np.asarray(settings.box_lo)
        self.steps_done = 0
        self.neighbors: NeighborList | None = None
        #: the pairs within re_density + skin: what the short-radius operators read
        self.near_radius = reference.re_density + settings.neighbor_skin
        self.near: NeighborList | None = None
        self.last_number_density: np.ndarray | None = None
        self.last_surface: np.ndarray | None = None
        self.max_viscosity = rheology.viscosity_at_rest()
        self.closed = False
        self.last_shear_rate: np.ndarray | None = None
        self.last_viscosity: np.ndarray | None = None
        self.last_wall_distance: np.ndarray | None = None
        self.last_active: np.ndarray | None = None
        self._reorder_now = False

    def request_reorder(self) -> None:
        """Reorder for locality at the next step (the particle set changed)."""
        self._reorder_now = True

    @property
    def diffusion_limited(self) -> bool:
        """Whether Δt must respect the explicit viscous limit."""
        return self.settings.viscous == "explicit"

    # -- helpers -------------------------------------------------------------------------
    @staticmethod
    def masks(particles: Particles) -> tuple[np.ndarray, np.ndarray]:
        is_fluid = (particles.kind == Kind.FLUID).astype(np.uint8)
        in_pressure = (particles.kind != Kind.DUMMY).astype(np.uint8)
        return is_fluid, in_pressure

    def update_neighbors(self, particles: Particles) -> NeighborList:
        every = self.settings.reorder_every
        if (every > 0 and self.steps_done % every == 0) or self._reorder_now:
            self._reorder_now = False
            particles.reorder(
                locality_order(particles.position, self.radius, self.period, self.box_lo)
            )
        seed = (particles.kind == Kind.FLUID).astype(np.uint8)
        # Inner wall layers (DUMMY) only complete the number density of the particles in
        # front of them: nothing reads their own rows, so they get none.
        allowed = (particles.kind != Kind.DUMMY).astype(np.uint8)
        self.neighbors = build_neighbor_list(
            particles.position, self.radius, seed, self.period, self.box_lo, allowed
        )
        self.near = sub_list(self.neighbors, particles.position, self.near_radius)
        return self.neighbors

    # -- the step ------------------------------------------------------------------------
    def advance(self, particles: Particles, dt: float) -> StepInfo:
        info = StepInfo()
        clock = _PhaseClock(info.timings)
        nb = self.update_neighbors(particles)
        clock.lap("neighbors")
        is_fluid, in_pressure = self.masks(particles)
        incremental = self.settings.projection == "incremental"
        sweeps = self.settings.coupling_iterations if incremental else 1
        near = self.near
        ppe_iterations = 0
        depth = particles.extra.get("wall_depth")
        if depth is None:
            depth = np.zeros(particles.n)
        wall_dist = wall_distance(
            particles.position,
            nb.offset,
            nb.index,
            nb.period,
            is_fluid,
            depth,
            WALL_DISTANCE_FLOOR * self.ref.spacing,
        )
        self.last_wall_distance = wall_dist
        for sweep in range(sweeps):
            old_pressure = particles.pressure.copy() if incremental else None
            u_star, r_star = self.predict(
                particles, nb, is_fluid, depth, wall_dist, dt, info, clock
            )
            info.collisions = self.collision.apply(r_star, u_star, near, is_fluid, dt)
            n_star, count = number_density(
                r_star, near.offset, near.index, near.period, self.ref.re_density
            )
            clock.lap("operators")
            system, surface, active = self.assemble(
                r_star,
                u_star,
                n_star,
                count,
                nb,
                is_fluid,
                in_pressure,
                dt,
                old_pressure,
                yield_pressure=particles.pressure,
            )
            clock.lap("ppe_assembly")
            result = self.solve_pressure(particles, system)
            ppe_iterations += result.iterations
            clock.lap("ppe_solve")
            if sweep + 1 < sweeps:
                change = np.abs(particles.pressure - old_pressure).max()
                scale = np.abs(particles.pressure).max()
                if change <= self.settings.coupling_tolerance * scale:
                    break
        info.coupling_iterations = sweep + 1
        self.correct(particles, r_star, u_star, near, is_fluid, active, dt, old_pressure)
        clock.lap("operators")
        if self.erosion is not None:
            info.eroded, info.deposited = self.erosion.apply(particles, near)
            clock.lap("erosion")
        info.iterations, info.residual, info.converged = (
            ppe_iterations,
            result.residual,
            result.converged,
        )
        info.unknowns = system.size
        info.surface = int(np.count_nonzero(surface & is_fluid))
        self.last_number_density = n_star
        self.last_surface = surface
        self.last_active = active
        self.steps_done += 1
        return info

    @property
    def wall_pair_viscosity(self) -> float:
        """ν_wall (m²/s) of the fluid–wall pairs, or −1: each fluid particle's own ν
        (``wall_viscosity = "fluid"``; see mps.pair_viscosity)."""
        if self.settings.wall_viscosity == "fluid":
            return -1.0
        return self.rheology.wall_viscosity

    @property
    def viscous_stress_moment(self) -> float:
        """κ (m²) of the stress-divergence operator, 0 with the Laplacian (for the
        structure-force reaction, mps.structure_forces)."""
        return self.ref.stress_moment if self.settings.viscous_operator == "stress" else 0.0

    def viscosity(self, particles: Particles, near: NeighborList, is_fluid) -> tuple:
        """Apparent kinematic viscosity per particle (m²/s) and the capped count;
        ``near``: the short-radius list (re_density)."""
        gamma = None
        if self.rheology.needs_shear_rate:
            gamma = shear_rate(
                particles.position,
                self.strain_velocity(particles),
                near.offset,
                near.index,
                near.period,
                is_fluid,
                self.ref.re_density,
                self.ref.n0_density,
                self.ref.dim == 3,
            )
        self.last_shear_rate = gamma
        nu = np.empty(particles.n)
        capped = self.rheology.kinematic_viscosity(gamma, particles.pressure, is_fluid, nu)
        fluid = is_fluid.astype(bool)
        self.max_viscosity = max(float(nu[fluid].max(initial=0.0)), self.wall_pair_viscosity)
        return nu, capped

    def predict(
        self,
        particles: Particles,
        nb: NeighborList,
        is_fluid,
        depth,
        wall_dist,
        dt: float,
        info: StepInfo,
        clock,
    ):
        """u* = u + Δt(⟨ν∇²u⟩ + g), r* = r + Δt u* for fluid particles (step 1).

        ``depth``: the wall particles' depth below the wall face, ``wall_dist``: each fluid
        particle's distance to the wall face (m; the no-slip mirror's inputs)."""
        nu, info.viscosity_capped = self.viscosity(particles, self.near, is_fluid)
        fluid = is_fluid.astype(bool)
        beta_max = self.settings.mirror_beta_max
        self.last_viscosity = nu
        body = self.body_acceleration(particles, is_fluid)
        stress = self.settings.viscous_operator == "stress"
        args = (nu, self.wall_pair_viscosity, depth, wall_dist, beta_max)
        if self.settings.viscous == "implicit":
            clock.lap("operators")
            common = (particles.position, particles.velocity, nb, is_fluid, *args, self.ref, dt)
            if stress:
                u_star, viscous_iterations = implicit_stress_velocity(
                    *common,
                    body,
                    self.settings.viscous_tolerance,
                    self.settings.viscous_max_iterations,
                )
            else:
                u_star, viscous_iterations = implicit_velocity(*common, body, self._viscous_solve)
            info.viscous_iterations += viscous_iterations
            clock.lap("viscous_solve")
        else:
            accel = np.empty_like(particles.velocity)
            common = (particles.position, particles.velocity, nb.offset, nb.index, nb.period)
            if stress:
                stress_viscous_acceleration(
                    *common, is_fluid, *args, self.ref.re_laplacian, self.ref.stress_moment, accel
                )
            else:
                viscous_acceleration(
                    *common,
                    is_fluid,
                    *args,
                    self.ref.re_laplacian,
                    self.ref.n0_laplacian,
                    self.ref.lambda_laplacian,
                    accel,
                )
            accel += body
            u_star = particles.velocity + dt * accel
        u_star[~fluid] = 0.0
        r_star = particles.position + dt * u_star
        if self.settings.shear_rate_velocity == "predicted":
            particles.extra[PREDICTED_VELOCITY] = u_star.copy()
        return u_star, r_star

    def body_acceleration(self, particles: Particles, is_fluid) -> np.ndarray:
        """Acceleration of the predictor besides viscosity (m/s²): g, (d,), or in the
        incremental projection g − ⟨∇pⁿ⟩/ρ per particle, (n, d), with ⟨∇pⁿ⟩ at rⁿ from the
        particles that carried the old pressure (fluid, and walls with pⁿ ≠ 0)."""
        g = self.settings.gravity
        if self.settings.projection != "incremental":
            return g
        carriers = (is_fluid.astype(bool) | (particles.pressure != 0.0)).astype(np.uint8)
        grad = np.empty_like(particles.position)
        near = self.near
        pressure_gradient(
            particles.position,
            particles.pressure,
            near.offset,
            near.index,
            near.period,
            is_fluid,
            carriers,
            self.ref.re_density,
            self.ref.n0_density,
            grad,
        )
        return g[None, :] - grad / self.settings.density

    def strain_velocity(self, particles: Particles) -> np.ndarray:
        """The velocity (m/s) whose strain rate sets the apparent viscosity: uⁿ, or with
        ``shear_rate_velocity = "predicted"`` the previous step's u* (after the viscous
        solve, before the pressure correction; docs/numerics.md, "Shear rate of the
        predicted velocity"). The first step, and particles that were not fluid, use uⁿ."""
        if self.settings.shear_rate_velocity != "predicted":
            return particles.velocity
        predicted = particles.extra.get(PREDICTED_VELOCITY)
        if predicted is None or predicted.shape != particles.velocity.shape:
            return particles.velocity
        return predicted

    def _viscous_solve(self, coeff, diag, b, x) -> int:
        """The d components of the implicit viscous step in one multi-column CG (b, x:
        (n, d)); returns the iterations summed over the components."""
        nb = self.neighbors
        iterations, _ = conjugate_gradient_columns(
            nb.offset,
            nb.index,
            coeff,
            diag,
            (diag > 0).astype(np.uint8),
            b,
            x,
            self.settings.viscous_tolerance,
            self.settings.viscous_max_iterations,
        )
        return int(iterations.sum())

    def assemble(
        self,
        r_star,
        u_star,
        n_star,
        count,
        nb,
        is_fluid,
        in_pressure,
        dt,
        old_pressure,
        *,
        yield_pressure,
    ):
        """Free surface, unknowns, coefficients and source term of the PPE (steps 2–3).

        ``old_pressure`` (incremental projection): pⁿ, whose Laplacian at r* is added to
        the source, so that p^{n+1} − pⁿ satisfies the standard equation (the Dirichlet
        condition p^{n+1} = 0 at the free surface stays as it is). ``yield_pressure``
        (Pa): the pressure the step's ν' was computed with (for the bound on the viscous
        surface value's bulk part, ``surface_value``).
        """
        ref, s = self.ref, self.settings
        unknown, surface = classify_unknowns(
            r_star,
            nb.offset,
            nb.index,
            nb.period,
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
        if s.wall_surface == "dirichlet":
            active = active | (surface & (in_pressure & ~is_fluid))
        coeff = np.empty(nb.index.shape[0], dtype=np.float32)
        diag = np.empty(r_star.shape[0])
        assemble_poisson(
            r_star,
            nb.offset,
            nb.index,
            nb.period,
            active,
            unknown,
            ref.re_laplacian,
            ref.lambda_laplacian,
            ref.n0_laplacian,
            coeff,
            diag,
        )
        # A tiny diagonal shift keeps a closed domain without free surface (a periodic
        # channel with a lid) from being singular; elsewhere it changes nothing measurable.
        diag *= 1.0 + PRESSURE_REGULARISATION
        compression = (n_star - ref.n0_density) / ref.n0_density
        if s.source_mode == "mixed":
            div = velocity_divergence(
                r_star,
                u_star,
                self.near.offset,
                self.near.index,
                self.near.period,
                ref.re_density,
                ref.n0_density,
            )
            laplacian_p = (s.density / dt) * div - s.source_relaxation * (
                s.density / dt**2
            ) * compression
        else:
            laplacian_p = -(s.density / dt**2) * compression
        unknown_mask = unknown.astype(bool)
        dirichlet = None
        if s.surface_pressure == "viscous":
            dirichlet = s.density * self.surface_value(
                r_star, u_star, is_fluid, surface, yield_pressure
            )
            dirichlet[unknown_mask] = 0.0
            if s.clip_negative_pressure:
                np.maximum(dirichlet, 0.0, out=dirichlet)
        # The known part of the pressure: pⁿ (incremental projection) less the Dirichlet
        # values, whose Laplacian moves to the right-hand side.
        known = old_pressure
        if dirichlet is not None:
            known = -dirichlet if known is None else known - dirichlet
        if known is not None:
            laplacian_p = laplacian_p + applied_laplacian(
                nb.offset, nb.index, coeff, diag, unknown, known
            )
        rhs = np.where(unknown_mask, -laplacian_p, 0.0)
        self.closed = not np.any(active.astype(bool) & ~unknown_mask)
        if self.closed and unknown_mask.any():
            # No Dirichlet particle (a box full of fluid): p is fixed only up to a constant,
            # so make the source consistent (zero mean) and fix the gauge after the solve.
            rhs[unknown_mask] -= rhs[unknown_mask].mean()
        system = PoissonSystem(nb.offset, nb.index, coeff, diag, unknown, rhs, dirichlet)
        return system, surface, active

    def surface_value(self, r_star, u_star, is_fluid, surface, yield_pressure) -> np.ndarray:
        """The viscous free-surface pressure per unit density (m²/s²): the normal stress of
        the stress the viscous operator applies (mps.surface_normal_stress), 0 off the
        surface.

        With the stress operator its bulk part ν'(∇·u) uses ν_b = min(ν', ν'(|∇·u|, p)), the
        rheology's viscosity at the rate |∇·u|: the deviatoric part is bounded by the yield
        stress through ν'(γ̇), but ν' tr D is not (an unyielded particle, ν' ≈ 10 m²/s, with
        ∇·u* = 1/s gets 10 kPa), and at H0/15 that spike blew the slump test up; bounded,
        the bulk stress is at most what the rheology gives a shear at that rate
        (docs/numerics.md, "Viscous operator and wall pairs").
        """
        near = self.near
        deviatoric, trace = surface_strain_rate(
            r_star,
            u_star,
            near.offset,
            near.index,
            near.period,
            is_fluid,
            surface,
            self.ref.re_density,
        )
        nu = self.last_viscosity
        if self.settings.viscous_operator != "stress":
            return surface_normal_stress(deviatoric, trace, nu, 0.0)
        bulk_nu = nu
        if self.rheology.needs_shear_rate:
            bulk_nu = np.empty_like(nu)
            self.rheology.kinematic_viscosity(np.abs(trace), yield_pressure, is_fluid, bulk_nu)
            np.minimum(bulk_nu, nu, out=bulk_nu)
        return surface_normal_stress(deviatoric, trace, nu, 1.0 + 2.0 / self.ref.dim, bulk_nu)

    def solve_pressure(self, particles: Particles, system: PoissonSystem) -> SolveResult:
        """Solve in place into ``particles.pressure`` (warm start: the previous pressure)."""
        result = self.solver.solve(system, particles.pressure)
        if system.dirichlet is not None:
            particles.pressure += system.dirichlet
        unknown = system.unknown.astype(bool)
        if self.closed and unknown.any():
            particles.pressure[unknown] -= particles.pressure[unknown].min()
        elif self.settings.clip_negative_pressure:
            np.maximum(particles.pressure, 0.0, out=particles.pressure)
        return result

    def correct(self, particles, r_star, u_star, near, is_fluid, active, dt, old_pressure=None):
        """u = u* − (Δt/ρ)⟨∇p⟩, r = r* + Δt(u − u*) (step 4); ``active`` as in the PPE,
        ``near`` the short-radius list. Incremental projection (``old_pressure`` = pⁿ): the
        gradient is that of the increment p^{n+1} − pⁿ."""
        grad = np.empty_like(r_star)
        pressure = particles.pressure
        if old_pressure is not None:
            pressure = pressure - old_pressure
        pressure_gradient(
            r_star,
            pressure,
            near.offset,
            near.index,
            near.period,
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
        for k in np.flatnonzero(self.period > 0):
            lo, length = self.box_lo[k], self.period[k]
            particles.position[:, k] = lo + np.mod(particles.position[:, k] - lo, length)


class _PhaseClock:
    def __init__(self, sink: dict[str, float]) -> None:
        self.sink = sink
        self.t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.sink[name] = self.sink.get(name, 0.0) + now - self.t
        self.t = now
