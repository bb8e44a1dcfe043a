"""Pydantic schema of a scenario file (TOML). Units are in the key names (SI).

Unknown keys are rejected. Physics checks that need more than one field live in the
builder (scenario/build.py), which names the key it rejects.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class Material(Strict):
    """Flowing material. rheology: name of a registered model (physics/rheology).

    newtonian uses viscosity_m2_s; bingham and bingham-dilatant (SPEC eqs 6–8) use the
    plastic viscosity, cohesion, friction angle, regularisation m and (dilatant) γ̇0, with
    the paper's values as defaults (SPEC §2).
    """

    rheology: Literal["newtonian", "bingham", "bingham-dilatant"] = "newtonian"
    density_kg_m3: Positive | None = Field(
        default=None, description="default 1000 (newtonian) or 300 (snow models, ours)"
    )
    viscosity_m2_s: NonNegative = 1.0e-6
    plastic_viscosity_pa_s: NonNegative = 0.01
    cohesion_pa: NonNegative = 100.0
    friction_angle_deg: Annotated[float, Field(ge=0, lt=90)] = 24.0
    regularisation_s: Positive = 100.0
    dilatant_shear_rate_1_s: Positive = 5.0
    max_viscosity_pa_s: Positive | None = None
    wall_viscosity_m2_s: NonNegative | None = Field(
        default=None,
        description="ν between wall and fluid particles; default = viscosity_m2_s (newtonian) "
        "or 625 m²/s as printed in the paper (snow models; see SPEC §2)",
    )


class Tank(Strict):
    """Open-topped rectangular tank with inner region [0, size_m] (x[, y], z)."""

    kind: Literal["tank"] = "tank"
    size_m: list[Positive]


class ChannelDomain(Strict):
    """A channel [0, size_m] periodic along ``periodic``, floor at z = 0, optional lid."""

    kind: Literal["channel"] = "channel"
    size_m: list[Positive]
    periodic: list[Literal["x", "y"]] = ["x"]
    lid: bool = False
    incline_deg: Annotated[float, Field(ge=0, le=90)] = 0.0


class BoxRelease(Strict):
    """Fluid filling the lattice points inside [min_m, max_m)."""

    kind: Literal["box"] = "box"
    min_m: list[float]
    max_m: list[float]

    @model_validator(mode="after")
    def _ordered(self) -> BoxRelease:
        if len(self.min_m) != len(self.max_m):
            raise ValueError("min_m and max_m must have the same length")
        for a, b in zip(self.min_m, self.max_m, strict=True):
            if not b > a:
                raise ValueError("each max_m must be greater than the min_m on its axis")
        return self


class CylinderRelease(Strict):
    """Fluid filling the lattice points inside a vertical cylinder (3D) standing on z = base."""

    kind: Literal["cylinder"] = "cylinder"
    center_m: list[float]
    radius_m: Positive
    height_m: Positive
    base_m: float = 0.0


class Numerics(Strict):
    """Discretisation and solver settings. Radii are multiples of the spacing l0."""

    spacing_m: Positive
    end_time_s: Positive
    courant: Annotated[float, Field(gt=0, le=1)] = 0.2
    max_dt_s: Positive = 1.0e-3
    min_dt_s: Positive = 1.0e-8
    gravity_m_s2: float = 9.81
    re_density: Annotated[float, Field(gt=1, le=5)] = 2.1
    re_laplacian: Annotated[float, Field(gt=1, le=6)] | None = Field(
        default=None, description="default 4.0 in 2D, 3.1 in 3D (SPEC §4)"
    )
    wall_layers: Annotated[int, Field(ge=1, le=4)] = 2
    neighbor_skin: NonNegative = 0.1
    surface_beta: Annotated[float, Field(gt=0, lt=1)] = 0.97
    surface_count_beta: Annotated[float, Field(ge=0, le=1)] = 0.8
    pressure_source: Literal["mixed", "density"] = "mixed"
    wall_surface: Literal["excluded", "dirichlet"] = "excluded"
    source_relaxation: Annotated[float, Field(ge=0, le=1)] = 0.01
    pressure_solver: Literal["cg", "amg"] = "cg"
    viscous: Literal["implicit", "explicit"] = "implicit"
    viscous_tolerance: Annotated[float, Field(gt=0, lt=1)] = 1.0e-8
    wall_mirror_beta_max: NonNegative = 6.0
    pressure_tolerance: Annotated[float, Field(gt=0, lt=1)] = 1.0e-8
    pressure_max_iterations: Annotated[int, Field(ge=1)] = 5000
    clip_negative_pressure: bool = True
    collision_distance: Annotated[float, Field(ge=0, lt=1)] = 0.8
    collision_restitution: Annotated[float, Field(ge=0, le=1)] = 0.2
    reorder_every: Annotated[int, Field(ge=0)] = 50
    fail_courant: Positive = 1.0
    fail_speed_m_s: Positive | None = Field(
        default=None, description="speed that counts as a blow-up; default 10 √(2 g Δz_domain)"
    )
    diffusion_number: Positive = 0.1


class Output(Strict):
    """What is written, and how often (simulated seconds)."""

    snapshot_interval_s: Positive = 0.05
    timeseries_interval_s: NonNegative = 0.0
    checkpoint_interval_s: Positive | None = None
    figures: bool = True
    flow_axis: Literal["x", "y"] = "x"
    front_min_fluid_neighbors: Annotated[int, Field(ge=0)] = 3


class Limits(Strict):
    max_particles: Annotated[int, Field(ge=1)] = 2_000_000


class Scenario(Strict):
    name: str
    description: str = ""
    dimension: Literal[2, 3]
    material: Material = Material()
    domain: Annotated[Tank | ChannelDomain, Field(discriminator="kind")]
    release: list[Annotated[BoxRelease | CylinderRelease, Field(discriminator="kind")]] = Field(
        min_length=1
    )
    numerics: Numerics
    output: Output = Output()
    limits: Limits = Limits()

    @model_validator(mode="after")
    def _dimensions(self) -> Scenario:
        d = self.dimension
        if len(self.domain.size_m) != d:
            raise ValueError(
                f"domain.size_m has {len(self.domain.size_m)} values; dimension = {d} needs {d}"
            )
        for i, r in enumerate(self.release):
            if r.kind == "cylinder":
                if d != 3 or len(r.center_m) != 2:
                    raise ValueError(
                        f"release[{i}]: a cylinder needs dimension = 3 and center_m = [x, y]"
                    )
                continue
            if len(r.min_m) != d:
                raise ValueError(
                    f"release[{i}].min_m has {len(r.min_m)} values; dimension = {d} needs {d}"
                )
        if d == 2 and self.output.flow_axis == "y":
            raise ValueError("output.flow_axis = 'y' needs dimension = 3")
        return self

    @property
    def re_laplacian(self) -> float:
        """Laplacian radius in units of l0 (SPEC §4 defaults)."""
        if self.numerics.re_laplacian is not None:
            return self.numerics.re_laplacian
        return 4.0 if self.dimension == 2 else 3.1
