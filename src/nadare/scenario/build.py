"""Build the objects of a run from a validated :class:`Scenario`.

Physics checks that need the geometry (empty release, release outside the tank,
too many particles) are made here and name the scenario key they concern.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nadare.geometry.lattice import lattice_points
from nadare.geometry.walls import BoxTank, Channel, WallSource, wall_layer_count
from nadare.operators.kernel import ReferenceValues, lattice_offsets, reference_values
from nadare.operators.solvers import make_solver
from nadare.physics.collision import Collision
from nadare.physics.erosion import ErosionDeposition
from nadare.physics.rheology import RHEOLOGIES
from nadare.scenario.load import ScenarioError
from nadare.scenario.schema import Scenario
from nadare.scenario.terrain import TerrainGeometry, build_terrain
from nadare.state import Kind, Particles
from nadare.step.semi_implicit import SemiImplicitStep, StepSettings

#: ρ of snow, not given by the paper (SPEC §2 table: our default), kg/m³.
SNOW_DENSITY = 300.0
#: ν_wall as printed in the paper, "6.25 × 10^2 m²/s" (SPEC §2; possibly 6.25 × 10⁻²).
PAPER_WALL_VISCOSITY = 6.25e2


def resolve(scenario: Scenario) -> Scenario:
    """A copy with every derived default written out (saved with the results)."""
    s = scenario.model_copy(deep=True)
    if s.numerics.re_laplacian is None:
        s.numerics.re_laplacian = s.re_laplacian
    snow = s.material.rheology != "newtonian"
    if s.material.density_kg_m3 is None:
        s.material.density_kg_m3 = SNOW_DENSITY if snow else 1000.0
    if s.material.wall_viscosity_m2_s is None:
        s.material.wall_viscosity_m2_s = PAPER_WALL_VISCOSITY if snow else s.material.viscosity_m2_s
    if s.numerics.fail_speed_m_s is None:
        drop = max(_domain_drop(s), s.numerics.spacing_m)
        s.numerics.fail_speed_m_s = float(10.0 * np.sqrt(2 * abs(s.numerics.gravity_m_s2) * drop))
    if s.output.checkpoint_interval_s is None:
        s.output.checkpoint_interval_s = s.numerics.end_time_s / 4.0
    return s


def _domain_drop(s: Scenario) -> float:
    """Largest height difference of the domain (m), for the blow-up speed."""
    if s.domain.kind != "terrain":
        return s.domain.size_m[-1]
    surf = s.domain.surface
    if surf.kind == "plane":
        return surf.length_m * np.tan(np.radians(surf.slope_deg))
    if surf.kind in ("plane-runout", "gully"):
        return surf.slope_length_m * np.tan(np.radians(surf.slope_deg)) + getattr(
            surf, "bank_height_m", 0.0
        )
    if surf.kind == "parabola":
        return surf.drop_m
    return 3000.0  # a DEM: a mountain's height


@dataclass
class Geometry:
    """Fluid and static wall particles of a run; for terrain runs ``terrain`` holds the
    surface, structures and gates, and the terrain walls are added near the flow."""

    walls: WallSource
    fluid: np.ndarray
    wall: np.ndarray
    wall_kind: np.ndarray
    wall_depth: np.ndarray
    reference: ReferenceValues
    layers: int
    wall_structure: np.ndarray | None = None
    terrain: TerrainGeometry | None = None


AXES = {"x": 0, "y": 1}


def build_walls(s: Scenario) -> WallSource:
    """The domain's wall source; periodic lengths must be whole multiples of l0."""
    size = np.asarray(s.domain.size_m, dtype=float)
    if s.domain.kind == "tank":
        return BoxTank(size)
    periodic = tuple(sorted({AXES[a] for a in s.domain.periodic}))
    l0 = s.numerics.spacing_m
    for k in periodic:
        cells = size[k] / l0
        if abs(cells - round(cells)) > 1e-6:
            raise ScenarioError(
                f"domain.size_m[{k}] = {size[k]} m is periodic but not a whole multiple of "
                f"numerics.spacing_m = {l0} m"
            )
        if size[k] < 2 * (max(s.numerics.re_density, s.re_laplacian) + 0.5) * l0:
            raise ScenarioError(
                f"domain.size_m[{k}] = {size[k]} m is too short to be periodic: it must exceed "
                "twice the Laplacian radius"
            )
    return Channel(size, periodic, s.domain.lid, np.radians(s.domain.incline_deg))


def gravity_vector(s: Scenario, walls: WallSource) -> np.ndarray:
    """g (m/s²), −z, tilted by the channel's incline (downhill along +x)."""
    g = np.zeros(s.dimension)
    angle = getattr(walls, "incline", 0.0)
    g[0] = s.numerics.gravity_m_s2 * np.sin(angle)
    g[-1] = -s.numerics.gravity_m_s2 * np.cos(angle)
    return g


def release_box(region) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box (m) of a release region."""
    if region.kind == "cylinder":
        c, r = np.asarray(region.center_m, dtype=float), region.radius_m
        return (
            np.array([c[0] - r, c[1] - r, region.base_m]),
            np.array([c[0] + r, c[1] + r, region.base_m + region.height_m]),
        )
    return np.asarray(region.min_m, dtype=float), np.asarray(region.max_m, dtype=float)


def build_geometry(s: Scenario) -> Geometry:
    """Lattice-filled release and wall particles, with the lattice reference values."""
    l0 = s.numerics.spacing_m
    ref = reference_values(l0, s.dimension, s.numerics.re_density * l0, s.re_laplacian * l0)
    layers = wall_layer_count(l0, ref.re_density, ref.re_laplacian)
    if s.numerics.wall_layers > layers:
        raise ScenarioError(
            f"numerics.wall_layers = {s.numerics.wall_layers} exceeds the "
            f"{layers} wall+dummy layers the radii need"
        )
    if s.domain.kind == "terrain":
        radius = max(s.numerics.re_density, s.re_laplacian) + s.numerics.neighbor_skin
        terrain = build_terrain(s, layers, (radius + 2.0) * l0)
        return Geometry(
            terrain,
            terrain.fluid,
            terrain.static,
            terrain.static_kind,
            terrain.static_depth,
            ref,
            layers,
            terrain.static_structure,
            terrain,
        )
    tank = build_walls(s)
    blocks = []
    for i, region in enumerate(s.release):
        lo, hi = release_box(region)
        inner_hi = tank.size
        if (
            np.any(lo < -1e-12)
            or np.any(hi[:-1] > inner_hi[:-1] + 1e-12)
            or (getattr(tank, "lid", False) and hi[-1] > inner_hi[-1] + 1e-12)
        ):
            raise ScenarioError(
                f"release[{i}]: {lo.tolist()}–{hi.tolist()} m is not inside the tank "
                f"[0, {s.domain.size_m}] m (domain.size_m)"
            )
        pts = lattice_points(lo, hi, l0)
        if region.kind == "cylinder":
            centre = np.asarray(region.center_m)
            pts = pts[np.linalg.norm(pts[:, :2] - centre, axis=1) < region.radius_m]
        if pts.shape[0] == 0:
            raise ScenarioError(
                f"release[{i}]: {lo.tolist()}–{hi.tolist()} m holds no particle "
                f"at numerics.spacing_m = {l0} m (the release is empty)"
            )
        blocks.append(pts)
    fluid = np.unique(np.concatenate(blocks), axis=0)
    wall, wall_kind, wall_depth = tank.wall_particles(l0, layers, s.numerics.wall_layers)
    return Geometry(tank, fluid, wall, wall_kind, wall_depth, ref, layers)


def estimate(s: Scenario) -> dict:
    """Particle counts, memory and run-time estimates without building the state."""
    geo = build_geometry(s)
    l0 = s.numerics.spacing_m
    kinds = [geo.wall_kind]
    if geo.terrain is not None:
        walls = geo.terrain.walls
        kinds.append(walls.particles_of(walls.needed(geo.fluid)).kind)
    kind = np.concatenate(kinds)
    n = geo.fluid.shape[0] + kind.shape[0]
    radius = max(s.numerics.re_density, s.re_laplacian) + s.numerics.neighbor_skin
    pairs = lattice_offsets(l0, s.dimension, radius * l0).shape[0]
    bytes_per_particle = 8 * (6 * s.dimension + 14) + pairs * (4 + 4)
    if geo.terrain is not None:
        lo, hi = geo.walls.bounds()
        height = min(_domain_drop(s), hi[-1] - lo[-1])
    else:
        height = max(np.ptp(np.stack(release_box(r)), axis=0)[-1] for r in s.release)
    speed = max(np.sqrt(2 * abs(s.numerics.gravity_m_s2) * height), 1e-3)
    dt = min(s.numerics.max_dt_s, s.numerics.courant * l0 / speed)
    steps = int(np.ceil(s.numerics.end_time_s / dt))
    us_per_particle_step = COST_US_PER_PARTICLE_STEP[s.dimension]
    return {
        "fluid": int(geo.fluid.shape[0]),
        "wall": int(np.count_nonzero(kind == Kind.WALL)),
        "dummy": int(np.count_nonzero(kind == Kind.DUMMY)),
        "structure": int(np.count_nonzero(kind == Kind.STRUCTURE)),
        "erodible": int(np.count_nonzero(kind == Kind.ERODIBLE)),
        "total": int(n),
        "neighbors_per_particle": int(pairs),
        "memory_bytes": int(n * bytes_per_particle),
        "steps": steps,
        "run_time_s": steps * n * us_per_particle_step * 1e-6,
    }


#: Measured cost (µs per particle-step, 2 threads, see benchmarks/RESULTS.md) used by
#: ``nadare validate`` for its run-time estimate.
COST_US_PER_PARTICLE_STEP = {2: 4.0, 3: 5.5}


def build_particles(s: Scenario, geo: Geometry) -> Particles:
    n = geo.fluid.shape[0] + geo.wall.shape[0]
    if geo.terrain is not None:
        walls = geo.terrain.walls
        n += walls.particles_of(walls.needed(geo.fluid)).id.size
    if n > s.limits.max_particles:
        raise ScenarioError(
            f"{n} particles exceed limits.max_particles = {s.limits.max_particles}; "
            f"a spacing of about {suggest_spacing(s, n):.4g} m would fit "
            "(numerics.spacing_m)"
        )
    position = np.concatenate([geo.fluid, geo.wall])
    kind = np.concatenate([np.full(geo.fluid.shape[0], Kind.FLUID, np.int8), geo.wall_kind])
    particles = Particles.from_arrays(position, kind)
    particles.extra["wall_depth"] = np.concatenate([np.zeros(geo.fluid.shape[0]), geo.wall_depth])
    if geo.terrain is not None:
        particles.extra["structure"] = np.concatenate(
            [np.full(geo.fluid.shape[0], -1, np.int32), geo.wall_structure.astype(np.int32)]
        )
        geo.terrain.walls.update(particles)
    return particles


def suggest_spacing(s: Scenario, n: int) -> float:
    return s.numerics.spacing_m * (n / s.limits.max_particles) ** (1.0 / s.dimension) * 1.05


def build_rheology(s: Scenario):
    """The rheology model named by material.rheology, with its parameters (SI)."""
    mat = s.material
    cls = RHEOLOGIES[mat.rheology]
    if mat.rheology == "newtonian":
        return cls(viscosity=mat.viscosity_m2_s, wall_viscosity=mat.wall_viscosity_m2_s)
    extra = {"dilatant_shear_rate": mat.dilatant_shear_rate_1_s} if cls.dilatant else {}
    return cls(
        density=mat.density_kg_m3,
        plastic_viscosity=mat.plastic_viscosity_pa_s,
        cohesion=mat.cohesion_pa,
        friction_angle=mat.friction_angle_deg,
        regularisation=mat.regularisation_s,
        wall_viscosity=mat.wall_viscosity_m2_s,
        max_viscosity=mat.max_viscosity_pa_s,
        **extra,
    )


def build_step(s: Scenario, geo: Geometry) -> SemiImplicitStep:
    """The step for a resolved scenario ``s`` on its geometry ``geo``."""
    num = s.numerics
    gravity = gravity_vector(s, geo.walls)
    period = getattr(geo.walls, "period", np.zeros(s.dimension))
    if geo.terrain is not None:
        period = np.zeros(s.dimension)
        if "y" in s.domain.periodic:
            width = geo.terrain.surface.extent()[3]
            if abs(width / s.numerics.spacing_m - round(width / s.numerics.spacing_m)) > 1e-6:
                raise ScenarioError(
                    f"domain.surface.width_m = {width} m is periodic but not a whole multiple "
                    f"of numerics.spacing_m = {s.numerics.spacing_m} m"
                )
            radius = max(s.numerics.re_density, s.re_laplacian) + 0.5
            if width < 2 * radius * s.numerics.spacing_m:
                raise ScenarioError(
                    f"domain.surface.width_m = {width} m is too narrow to be periodic: it "
                    f"must exceed {2 * radius * s.numerics.spacing_m:.4g} m (twice the "
                    "Laplacian radius)"
                )
            period[1] = width
    settings = StepSettings(
        density=s.material.density_kg_m3,
        gravity=gravity,
        surface_beta=num.surface_beta,
        surface_count_beta=num.surface_count_beta,
        source_mode=num.pressure_source,
        source_relaxation=num.source_relaxation,
        projection=num.projection,
        shear_rate_velocity=num.shear_rate_velocity,
        coupling_iterations=num.coupling_iterations,
        coupling_tolerance=num.coupling_tolerance,
        surface_pressure=num.surface_pressure,
        neighbor_skin=num.neighbor_skin * num.spacing_m,
        clip_negative_pressure=num.clip_negative_pressure,
        reorder_every=num.reorder_every,
        wall_surface=num.wall_surface,
        viscous=num.viscous,
        viscous_operator=num.viscous_operator,
        wall_viscosity=num.wall_viscosity,
        viscous_tolerance=num.viscous_tolerance,
        mirror_beta_max=num.wall_mirror_beta_max,
        period=period,
        box_lo=np.zeros(s.dimension),
    )
    rheology = build_rheology(s)
    solver = make_solver(num.pressure_solver, num.pressure_tolerance, num.pressure_max_iterations)
    collision = Collision(num.collision_distance * num.spacing_m, num.collision_restitution)
    return SemiImplicitStep(geo.reference, settings, rheology, solver, collision, build_erosion(s))


def build_erosion(s: Scenario) -> ErosionDeposition | None:
    """The eq-9 erosion / deposition model of the scenario, or None (SPEC §3)."""
    e = s.erosion
    if e is None or not (e.erosion or e.deposition):
        return None
    return ErosionDeposition(
        cohesion=s.material.cohesion_pa,
        friction_angle=s.material.friction_angle_deg,
        contact=e.contact_distance * s.numerics.spacing_m,
        spacing=s.numerics.spacing_m,
        speed_threshold=e.speed_threshold_m_s,
        strength=e.shear_strength_pa,
        erosion=e.erosion,
        deposition=e.deposition,
    )
