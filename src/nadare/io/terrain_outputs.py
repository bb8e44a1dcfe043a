"""Outputs of terrain runs (SPEC §6): peak-field rasters on the DEM grid, gates.csv,
structures.csv, flow extent GeoJSON, maps; and the path diagnostics of timeseries.csv
(front position and speed along the path, travel angle).

Peak fields (AvaFrame / RAMMS convention), updated after every step on the output grid:
``pft`` peak flow thickness (m), normal to the slope = max over time of the fluid volume
in a cell divided by the cell's surface area (plan area / cosθ); ``pfv`` peak flow
velocity (m/s) = max |u| of the particles in the cell; ``ppr`` peak pressure (kPa) =
max ρ|u|²/1000. ``deposit`` is the thickness of the snow (flowing + deposited) at the end
of the run, ``erosion`` the depth of snow cover eroded (at the cover's original place).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from nadare.analysis.maps import plot_map
from nadare.geometry.gates import GateCounter
from nadare.geometry.path import path_coordinate
from nadare.geometry.terrain_geometry import TerrainGeometry
from nadare.io.gis import (
    extent_polygon,
    rasterize_max,
    rasterize_sum,
    with_crs,
    write_geojson,
    write_raster,
)
from nadare.io.tables import CsvTable
from nadare.operators.mps import fluid_neighbor_count, structure_forces
from nadare.simulation.schedule import TimeInterval
from nadare.state import Kind

log = logging.getLogger("nadare")

PATH_COLUMNS = ["front_s", "front_speed", "travel_angle_deg", "front_z"]


class TerrainWriter:
    """Fires every step; writes gates.csv / structures.csv rows every ``interval`` s."""

    def __init__(
        self,
        results,
        terrain: TerrainGeometry,
        scenario,
        interval: float,
        append: bool = False,
    ) -> None:
        self.results = results
        self.terrain = terrain
        self.s = scenario
        self.schedule = TimeInterval(0.0, exact=False)
        self.rows = TimeInterval(interval, exact=False)
        self.dim = scenario.dimension
        l0 = scenario.numerics.spacing_m
        self.volume = l0**self.dim
        self.density = scenario.material.density_kg_m3
        grid = terrain.grid
        self.grid = with_crs(grid, terrain.crs) if terrain.crs is not None else grid
        shape = grid.data.shape
        self.pft = np.zeros(shape)
        self.pfv = np.zeros(shape)
        self.ppr = np.zeros(shape)
        dx, dy = grid.cell_size
        # Thickness normal to the slope (AvaFrame's convention): volume over the cell's
        # surface area = volume / plan area · cosθ, θ the slope of the bed in the cell.
        xc, yc = np.meshgrid(grid.x_centers, grid.y_centers)
        lat = terrain.lattice
        nz = lat.normal(xc.ravel(), yc.ravel() if self.dim == 3 else None)[:, -1]
        cos = np.nan_to_num(nz.reshape(xc.shape), nan=1.0)
        self.cell_area = (dx * dy if self.dim == 3 else dx) / cos
        self.gates = GateCounter(terrain.gates, self.volume, self.dim) if terrain.gates else None
        self.prev: tuple[np.ndarray, np.ndarray] | None = None
        names = terrain.structure_names
        self.names = names
        self.force = np.zeros((len(names), self.dim))
        self.peak_force = np.zeros(len(names))
        self.peak_time = np.zeros(len(names))
        self.extent_times = sorted(scenario.output.extent_times_s)
        # the snow cover at t = 0 (ids as given by build_particles: fluid first, then the
        # static particles in order), for the erosion-depth raster
        cover = np.flatnonzero(terrain.static_kind == Kind.ERODIBLE)
        self.cover_ids = terrain.fluid.shape[0] + cover.astype(np.int64)
        self.cover_xy = terrain.static[cover]
        self.extents: list[tuple[object, dict]] = []
        self.front = (float("nan"), float("nan"))  # (t, s)
        self.last_row = -np.inf
        gate_cols = (
            ["t"]
            + [f"{g.name}_count" for g in terrain.gates]
            + [f"{g.name}_volume" for g in terrain.gates]
        )
        self.gate_table = (
            CsvTable(results.file("gates.csv"), gate_cols, append) if terrain.gates else None
        )
        force_cols = ["t"]
        for n in names:
            force_cols += [f"{n}_fx", f"{n}_fy", f"{n}_fz"][: self.dim] + [f"{n}_force"]
        self.force_table = (
            CsvTable(results.file("structures.csv"), force_cols, append) if names else None
        )

    #: every step it reads the particles, not the timeseries row (Simulation.row_wanted)
    reads_row = False

    # -- per step ---------------------------------------------------------------------
    def write(self, sim, row) -> None:
        p = sim.particles
        fluid = p.kind == Kind.FLUID
        pos = p.position[fluid]
        speed = np.sqrt((p.velocity[fluid] ** 2).sum(axis=1))
        x = pos[:, 0]
        y = pos[:, 1] if self.dim == 3 else np.zeros_like(x)
        thick = rasterize_sum(x, y, np.full(x.size, self.volume), self.grid) / self.cell_area
        np.fmax(self.pft, thick, out=self.pft)
        np.fmax(
            self.pfv, np.nan_to_num(rasterize_max(x, y, speed, self.grid), nan=0.0), out=self.pfv
        )
        pr = self.density * speed**2 / 1000.0
        np.fmax(self.ppr, np.nan_to_num(rasterize_max(x, y, pr, self.grid), nan=0.0), out=self.ppr)
        self._gates(p, fluid)
        self._forces(sim)
        while self.extent_times and sim.time >= self.extent_times[0] - 1e-9:
            t = self.extent_times.pop(0)
            geom = extent_polygon(x, y, self.s.numerics.spacing_m * 1.5)
            self.extents.append((geom, {"t_s": round(float(sim.time), 6), "requested_t_s": t}))
        if self.rows.due(sim.time):
            self._rows(sim.time)
            self.rows.fired(sim.time)

    def _gates(self, p, fluid) -> None:
        if self.gates is None:
            return
        ids = p.id[fluid]
        order = np.argsort(ids)
        ids = ids[order]
        xy = p.position[fluid][order][:, : max(self.dim - 1, 1)]
        if self.prev is not None:
            pid, pxy = self.prev
            both, a, b = np.intersect1d(pid, ids, assume_unique=True, return_indices=True)
            self.gates.update(both, pxy[a], xy[b], np.ones(both.size, bool))
        self.prev = (ids, xy)

    def _forces(self, sim) -> None:
        st = sim.stepper
        if not self.names or st.last_viscosity is None or st.neighbors is None:
            return
        p = sim.particles
        nb = st.neighbors
        if nb.offset.shape[0] != p.n + 1 or st.last_viscosity.shape[0] != p.n:
            return
        is_fluid = (p.kind == Kind.FLUID).astype(np.uint8)
        if st.last_active is None or st.last_active.shape[0] != p.n:
            return
        ref = st.ref
        f = structure_forces(
            p.position,
            p.velocity,
            p.pressure,
            nb.offset,
            nb.index,
            nb.period,
            is_fluid,
            st.last_active.astype(np.uint8),
            p.extra["structure"].astype(np.int64),
            len(self.names),
            st.last_viscosity,
            st.wall_pair_viscosity,
            p.extra["wall_depth"],
            st.last_wall_distance,
            st.settings.mirror_beta_max,
            ref.re_density,
            ref.n0_density,
            ref.re_laplacian,
            ref.n0_laplacian,
            ref.lambda_laplacian,
            st.viscous_stress_moment,
            self.volume,
            self.density,
        )
        self.force = f.sum(axis=1)
        mag = np.linalg.norm(self.force, axis=1)
        up = mag > self.peak_force
        self.peak_force[up] = mag[up]
        self.peak_time[up] = sim.time

    def _rows(self, t: float) -> None:
        self.last_row = t
        if self.gate_table is not None:
            counts, vols = self.gates.counts(), self.gates.volumes()
            row = {"t": t}
            for g in self.terrain.gates:
                row[f"{g.name}_count"] = counts[g.name]
                row[f"{g.name}_volume"] = vols[g.name]
            self.gate_table.write(row)
        if self.force_table is not None:
            row = {"t": t}
            for k, n in enumerate(self.names):
                for a, c in enumerate("xyz"[: self.dim]):
                    row[f"{n}_f{c}"] = self.force[k, a]
                row[f"{n}_force"] = float(np.linalg.norm(self.force[k]))
            self.force_table.write(row)

    # -- checkpoints ------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """What a resumed run needs to continue the peak fields, gates and forces."""
        out = {
            "pft": self.pft,
            "pfv": self.pfv,
            "ppr": self.ppr,
            "peak_force": self.peak_force,
            "peak_time": self.peak_time,
            "front": np.array(self.front),
            "extent_times": np.array(self.extent_times, dtype=float),
        }
        if self.gates is not None:
            for g in self.terrain.gates:
                out[f"gates/{g.name}"] = self.gates.crossed_ids(g.name)
        if self.prev is not None:
            out["prev_ids"], out["prev_xy"] = self.prev
        return out

    def restore(self, state: dict[str, np.ndarray]) -> None:
        if not state:
            return
        self.pft, self.pfv, self.ppr = state["pft"], state["pfv"], state["ppr"]
        self.peak_force, self.peak_time = state["peak_force"], state["peak_time"]
        self.front = tuple(float(v) for v in state["front"])
        self.extent_times = [float(t) for t in state["extent_times"]]
        if self.gates is not None:
            for g in self.terrain.gates:
                ids = state.get(f"gates/{g.name}")
                if ids is not None:
                    self.gates._crossed[g.name] = np.asarray(ids, dtype=np.int64)
        if "prev_ids" in state:
            self.prev = (state["prev_ids"], state["prev_xy"])

    # -- path diagnostics (timeseries.csv) -----------------------------------------------
    def path_row(self, sim) -> dict[str, float]:
        """front_s (m along the path from the release's top), its speed (m/s), the travel
        angle (deg) of the front seen from the release's highest point, and its z."""
        p = sim.particles
        st = sim.stepper
        fluid = (p.kind == Kind.FLUID).astype(np.uint8)
        keep = fluid.astype(bool)
        nb = st.near
        if nb is not None and nb.offset.shape[0] == p.n + 1:
            count = fluid_neighbor_count(
                p.position, nb.offset, nb.index, nb.period, fluid, st.ref.re_density
            )
            keep &= count >= self.s.output.front_min_fluid_neighbors
        nan = {c: float("nan") for c in PATH_COLUMNS}
        if not keep.any():
            return nan
        pos = p.position[keep]
        s = path_coordinate(self.terrain.path, pos[:, : self.dim - 1]) - self.terrain.release_start
        k = int(np.argmax(s))
        front = float(s[k])
        t0, s0 = self.front
        speed = (front - s0) / (sim.time - t0) if np.isfinite(s0) and sim.time > t0 else 0.0
        self.front = (sim.time, front)
        drop = self.terrain.release_top - pos[k, -1]
        angle = float(np.degrees(np.arctan2(drop, front))) if front > 0 else float("nan")
        return {
            "front_s": front,
            "front_speed": speed,
            "travel_angle_deg": angle,
            "front_z": float(pos[k, -1]),
        }

    # -- at the end ---------------------------------------------------------------------
    def finish(self, sim) -> dict:
        """Write rasters, extent GeoJSON and maps; returns the summary for run.json."""
        p = sim.particles
        snow = (p.kind == Kind.FLUID) | (p.kind == Kind.DEPOSITED)
        pos = p.position[snow]
        x = pos[:, 0]
        y = pos[:, 1] if self.dim == 3 else np.zeros_like(x)
        deposit = rasterize_sum(x, y, np.full(x.size, self.volume), self.grid) / self.cell_area
        # erosion depth: cover particles of t = 0 that are no longer cover, where they were
        still = p.id[p.kind == Kind.ERODIBLE]
        gone = ~np.isin(self.cover_ids, still)
        ex = self.cover_xy[gone, 0]
        ey = self.cover_xy[gone, 1] if self.dim == 3 else np.zeros_like(ex)
        erosion = rasterize_sum(ex, ey, np.full(ex.size, self.volume), self.grid) / self.cell_area
        out = {}
        nodata = ~np.isfinite(self.grid.data)
        fields = {
            "pft": (self.pft, "peak flow thickness (m)", self.s.output.thickness_levels_m),
            "pfv": (self.pfv, "peak flow velocity (m/s)", self.s.output.speed_levels_m_s),
            "ppr": (self.ppr, "peak pressure (kPa)", self.s.output.pressure_levels_kpa),
            "deposit": (
                deposit,
                "snow thickness at the end, flowing + deposited (m)",
                self.s.output.thickness_levels_m,
            ),
        }
        if self.cover_ids.size:
            fields["erosion"] = (erosion, "erosion depth (m)", self.s.output.thickness_levels_m)
        folder = self.results.file("rasters")
        folder.mkdir(exist_ok=True)
        for name, (data, label, levels) in fields.items():
            data = np.where(nodata, np.nan, data)
            path = write_raster(folder / f"{name}.tif", data, self.grid)
            out[name] = {
                "file": str(Path(path).relative_to(self.results.path)),
                "max": float(np.nanmax(data, initial=0.0)),
            }
            if self.s.output.figures and self.dim == 3:
                shown = np.where(data > 0, data, np.nan)
                outlines = [(g, "white") for g in self.terrain.release_polygons if g is not None]
                outlines += [(g, "black") for g in self.terrain.structure_outlines]
                try:
                    plot_map(
                        self.results.file(f"figures/map_{name}.png"),
                        self.grid,
                        shown,
                        f"{self.s.name}: {label}",
                        label,
                        levels=list(levels),
                        outlines=outlines,
                    )
                except Exception as exc:  # a map must never lose the run's results
                    log.warning("map %s not drawn: %s", name, exc)
        if self.extents:
            write_geojson(self.results.file("extent.geojson"), self.extents, self.terrain.crs)
            if self.s.output.figures and self.dim == 3:
                outlines = [(g, f"C{i % 10}") for i, (g, _) in enumerate(self.extents)]
                try:
                    plot_map(
                        self.results.file("figures/map_extent.png"),
                        self.grid,
                        None,
                        f"{self.s.name}: flow extent at "
                        + ", ".join(f"{m['t_s']:g}" for _, m in self.extents)
                        + " s",
                        "",
                        outlines=outlines,
                    )
                except Exception as exc:
                    log.warning("extent map not drawn: %s", exc)
        out["gates"] = self.gates.counts() if self.gates is not None else {}
        out["gate_volumes_m3"] = self.gates.volumes() if self.gates is not None else {}
        out["structures"] = {
            n: {"peak_force_N": float(self.peak_force[k]), "peak_time_s": float(self.peak_time[k])}
            for k, n in enumerate(self.names)
        }
        if sim.time > self.last_row + 1e-12:
            self._rows(sim.time)
        return out

    def close(self) -> None:
        for t in (self.gate_table, self.force_table):
            if t is not None:
                t.close()
