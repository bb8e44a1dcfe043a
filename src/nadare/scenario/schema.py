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


class PlaneSurface(Strict):
    """An inclined plane falling along +x (SPEC §7 film flow): h = tanθ (length − x)."""

    kind: Literal["plane"] = "plane"
    slope_deg: Annotated[float, Field(ge=0, lt=80)]
    length_m: Positive
    width_m: NonNegative = 0.0


class RunoutSurface(Strict):
    """A slope of slope_deg over slope_length_m (horizontal, from x = 0 to the foot), a
    circular transition of transition_radius_m, then a flat runout of runout_length_m."""

    kind: Literal["plane-runout"] = "plane-runout"
    slope_deg: Annotated[float, Field(gt=0, lt=80)]
    slope_length_m: Positive
    runout_length_m: Positive
    transition_radius_m: NonNegative = 0.0
    width_m: NonNegative = 0.0


class GullySurface(RunoutSurface):
    """A plane-runout profile with a parabolic cross-section centred on y = width_m/2:
    bank_height_m higher at y = width_m/2 ± channel_width_m/2."""

    kind: Literal["gully"] = "gully"  # type: ignore[assignment]
    channel_width_m: Positive
    bank_height_m: NonNegative


class ParabolaSurface(Strict):
    """h = drop_m (1 − x/length_m)² for x < length_m, then flat for runout_length_m."""

    kind: Literal["parabola"] = "parabola"
    drop_m: Positive
    length_m: Positive
    runout_length_m: NonNegative = 0.0
    width_m: NonNegative = 0.0


class DemSurface(Strict):
    """A GeoTIFF or ESRI ASCII grid DEM (path relative to the scenario file); CRS from the
    file or its .prj; crop_m = [xmin, ymin, xmax, ymax] in the DEM's CRS."""

    kind: Literal["dem"] = "dem"
    path: str
    crop_m: list[float] | None = None

    @model_validator(mode="after")
    def _crop(self) -> DemSurface:
        if self.crop_m is not None and (
            len(self.crop_m) != 4
            or self.crop_m[2] <= self.crop_m[0]
            or self.crop_m[3] <= self.crop_m[1]
        ):
            raise ValueError(
                "crop_m must be [xmin, ymin, xmax, ymax] with xmax > xmin, ymax > ymin"
            )
        return self


Surfaces = Annotated[
    PlaneSurface | RunoutSurface | GullySurface | ParabolaSurface | DemSurface,
    Field(discriminator="kind"),
]


class TerrainDomain(Strict):
    """Flow over a terrain surface (analytic or DEM). Terrain walls are made only near the
    flow, in tiles of tile_cells × tile_cells lattice columns (docs/terrain.md)."""

    kind: Literal["terrain"] = "terrain"
    surface: Surfaces
    periodic: list[Literal["y"]] = []
    tile_cells: Annotated[int, Field(ge=2, le=64)] = 8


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


class LayerRelease(Strict):
    """A layer of thickness_m (normal to the slope) resting on the terrain: over the
    x_m = [a, b] interval (2D, and 3D with y_m), over a polygon (coordinates_m, 3D), or
    over the polygons of a shapefile / GeoJSON ``file`` with a thickness attribute
    (AvaFrame convention; thickness_m is then the default for features without one)."""

    kind: Literal["layer"] = "layer"
    thickness_m: Positive | None = None
    x_m: list[float] | None = None
    y_m: list[float] | None = None
    coordinates_m: list[list[float]] | None = None
    file: str | None = None
    thickness_attribute: str = "thickness"

    @model_validator(mode="after")
    def _one_shape(self) -> LayerRelease:
        given = [k for k in ("x_m", "coordinates_m", "file") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of x_m, coordinates_m or file")
        if self.file is None and self.thickness_m is None:
            raise ValueError("thickness_m is needed without a file")
        return self


class PileStructure(Strict):
    """A row of piles (SPEC §5): either start_m/end_m (plan) or center_m + direction_deg +
    count; width_m (square side or diameter), height_m above the terrain, and exactly one
    of gap_m or porosity (= gap / (gap + width))."""

    kind: Literal["piles"] = "piles"
    name: str
    enabled: bool = True
    width_m: Positive
    height_m: Positive
    shape: Literal["square", "round"] = "square"
    start_m: list[float] | None = None
    end_m: list[float] | None = None
    center_m: list[float] | None = None
    direction_deg: float = 90.0
    count: Annotated[int, Field(ge=1)] | None = None
    gap_m: NonNegative | None = None
    porosity: Annotated[float, Field(ge=0, lt=1)] | None = None


class DamStructure(Strict):
    """A dam or mound along a crest line: crest_m = [[x, y(, z)], …] inline (z absolute)
    or a PolyLineZ ``file`` (AvaFrame convention: z = crest elevation); without z the crest
    stands height_m above the terrain. Faces slope at slope_deg from horizontal."""

    kind: Literal["dam"] = "dam"
    name: str
    enabled: bool = True
    crest_m: list[list[float]] | None = None
    file: str | None = None
    height_m: Positive | None = None
    slope_deg: Annotated[float, Field(gt=0, lt=90)] = 60.0


class WallStructure(Strict):
    """A vertical wall of height_m standing on the terrain along line_m (guide-channel side
    wall); the wall's body lies on ``side`` of the line's direction."""

    kind: Literal["wall"] = "wall"
    name: str
    enabled: bool = True
    line_m: list[list[float]]
    height_m: Positive
    side: Literal["left", "right"] = "left"


Structures = Annotated[PileStructure | DamStructure | WallStructure, Field(discriminator="kind")]


class Gate(Strict):
    """A counting line: line_m = [[x, y], [x, y]] in plan (3D; downstream = right of the
    direction) or x_m (2D: a vertical line, downstream = +x)."""

    name: str
    line_m: list[list[float]] | None = None
    x_m: float | None = None


class Erodible(Strict):
    """Snow cover that can be entrained (SPEC §3): thickness_m over the terrain, or only
    over the polygons given inline (coordinates_m) or in a file."""

    thickness_m: Positive = 0.25
    coordinates_m: list[list[float]] | None = None
    file: str | None = None
    x_m: list[float] | None = None


class ErosionModel(Strict):
    """Erosion of the snow cover and deposition of slow flowing snow (SPEC §3, eq 9).

    τ0 = material cohesion + p tan(friction angle) unless shear_strength_pa is given;
    contact_distance (× l0): a flowing particle touches the bed when a bed particle is
    that close; speed_threshold_m_s: deposition only below it."""

    erosion: bool = True
    deposition: bool = True
    speed_threshold_m_s: Positive = 0.5
    shear_strength_pa: NonNegative | None = None
    contact_distance: Annotated[float, Field(gt=0.5, le=2.1)] = 1.5


class Stop(Strict):
    """Ends a run before end_time_s: kinetic energy below kinetic_energy_fraction of its
    peak (AvaFrame uses 0.01), or at most min_flowing flowing particles; not before
    not_before_s."""

    kinetic_energy_fraction: Annotated[float, Field(gt=0, lt=1)] | None = None
    min_flowing: Annotated[int, Field(ge=0)] | None = None
    not_before_s: NonNegative = 0.0


class Variant(Strict):
    """One design of a comparison: a name and ``--set``-style overrides ("key=value")."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]+$")]
    set: list[str] = []
    description: str = ""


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
    projection: Literal["standard", "incremental"] = "standard"
    shear_rate_velocity: Literal["corrected", "predicted"] = "corrected"
    coupling_iterations: Annotated[int, Field(ge=1, le=100)] = 1
    coupling_tolerance: Annotated[float, Field(gt=0, lt=1)] = 0.01
    surface_pressure: Literal["zero", "viscous"] = "zero"
    wall_surface: Literal["excluded", "dirichlet"] = "excluded"
    source_relaxation: Annotated[float, Field(ge=0, le=1)] = 0.01
    pressure_solver: Literal["cg", "amg"] = "cg"
    viscous: Literal["implicit", "explicit"] = "implicit"
    viscous_operator: Literal["laplacian", "stress"] = Field(
        default="laplacian",
        description="laplacian: ⟨ν∇²u⟩ (eq 12); stress: ∇·(2νD) with the (∇u)ᵀ∇ν part "
        "(docs/numerics.md, 'Viscous operator and wall pairs')",
    )
    viscous_tolerance: Annotated[float, Field(gt=0, lt=1)] = 1.0e-8
    wall_mirror_beta_max: NonNegative = 6.0
    pressure_tolerance: Annotated[float, Field(gt=0, lt=1)] = 1.0e-8
    pressure_max_iterations: Annotated[int, Field(ge=1)] = 5000
    wall_viscosity: Literal["constant", "fluid"] = Field(
        default="constant",
        description="fluid–wall pairs of the viscous term: constant — "
        "material.wall_viscosity_m2_s (SPEC §2); fluid — the fluid particle's own "
        "apparent viscosity (a no-slip wall at which the material yields)",
    )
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
    raster_cell_m: Positive | None = Field(
        default=None,
        description="grid of the peak-field rasters for analytic terrain; "
        "default 2 l0 (DEM runs use the DEM's grid)",
    )
    extent_times_s: list[NonNegative] = []
    path_m: list[list[float]] | None = Field(
        default=None,
        description="path line for the front position (plan); default: the "
        "x axis through the release (analytic) or the steepest descent from the release (DEM)",
    )
    path_file: str | None = None
    pressure_levels_kpa: list[Positive] = [1.0, 10.0, 30.0]
    thickness_levels_m: list[Positive] = [0.1, 0.5, 1.0]
    speed_levels_m_s: list[Positive] = [1.0, 5.0, 10.0]


class Limits(Strict):
    max_particles: Annotated[int, Field(ge=1)] = 2_000_000


class Scenario(Strict):
    name: str
    description: str = ""
    dimension: Literal[2, 3]
    material: Material = Material()
    domain: Annotated[Tank | ChannelDomain | TerrainDomain, Field(discriminator="kind")]
    release: list[
        Annotated[BoxRelease | CylinderRelease | LayerRelease, Field(discriminator="kind")]
    ] = Field(min_length=1)
    structures: list[Structures] = []
    gates: list[Gate] = []
    erodible: Erodible | None = None
    erosion: ErosionModel | None = None
    stop: Stop = Stop()
    variants: list[Variant] = Field(
        default=[],
        description="designs run as separate results directories plus one comparison",
    )
    numerics: Numerics
    output: Output = Output()
    limits: Limits = Limits()

    @model_validator(mode="after")
    def _dimensions(self) -> Scenario:
        d = self.dimension
        if self.domain.kind == "terrain":
            return self._terrain_dimensions()
        for name in ("structures", "gates", "erodible"):
            if getattr(self, name):
                raise ValueError(f"{name} need domain.kind = 'terrain'")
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

    def _terrain_dimensions(self) -> Scenario:
        d = self.dimension
        surf = self.domain.surface
        if d == 3 and surf.kind != "dem" and surf.width_m <= 0:
            raise ValueError("domain.surface.width_m must be > 0 in 3D")
        if d == 2 and self.domain.periodic:
            raise ValueError("domain.periodic needs dimension = 3")
        for i, r in enumerate(self.release):
            if r.kind == "cylinder":
                raise ValueError(f"release[{i}]: a cylinder release needs a tank or channel")
            if r.kind == "box" and len(r.min_m) != d:
                raise ValueError(f"release[{i}].min_m needs {d} values")
            if r.kind == "layer":
                if d == 2 and r.x_m is None:
                    raise ValueError(f"release[{i}]: a 2D layer release needs x_m = [a, b]")
                if r.x_m is not None and (len(r.x_m) != 2 or r.x_m[1] <= r.x_m[0]):
                    raise ValueError(f"release[{i}].x_m must be [a, b] with b > a")
                if d == 3 and r.x_m is not None and (r.y_m is None or len(r.y_m) != 2):
                    raise ValueError(f"release[{i}]: in 3D x_m needs y_m = [c, d]")
        for i, st in enumerate(self.structures):
            if d == 2:
                raise ValueError(f"structures[{i}] ({st.name}): structures need dimension = 3")
        for i, g in enumerate(self.gates):
            if d == 2 and g.x_m is None:
                raise ValueError(f"gates[{i}] ({g.name}): a 2D gate needs x_m")
            if d == 3 and (g.line_m is None or len(g.line_m) != 2):
                raise ValueError(
                    f"gates[{i}] ({g.name}): a 3D gate needs line_m = [[x, y], [x, y]]"
                )
        return self

    @property
    def re_laplacian(self) -> float:
        """Laplacian radius in units of l0 (SPEC §4 defaults)."""
        if self.numerics.re_laplacian is not None:
            return self.numerics.re_laplacian
        return 4.0 if self.dimension == 2 else 3.1
