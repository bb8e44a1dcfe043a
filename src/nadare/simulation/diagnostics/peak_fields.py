"""Peak fields of a terrain run on the output grid (AvaFrame / RAMMS convention).

Updated after every step: ``pft`` peak flow thickness (m), normal to the slope = max
over time of the fluid volume in a cell divided by the cell's surface area (plan area /
cosθ). Where the cells are smaller than the kernel (radius 2 l0 by default), the
volume is a kernel density estimate (``rasterize_spread``), so that a cell of about l0
holds a thickness, not a count of the one or two particles that happen to sit in it.
``pfv`` peak flow velocity (m/s) = max |u| of the particles in the cell; ``ppr`` peak
pressure (kPa) = max ρ|u|²/1000. At the end, ``deposit`` is the thickness of the snow
(flowing + deposited) and ``erosion`` the depth of snow cover eroded, at the cover's
original place (both with the same kernel).
"""

from __future__ import annotations

import numpy as np

from nadare.geometry.grid import Raster, rasterize_max, rasterize_spread, rasterize_sum
from nadare.geometry.terrain_walls import SurfaceLattice
from nadare.simulation.diagnostics.base import Diagnostic
from nadare.state import Kind


def cell_surface_area(grid: Raster, lattice: SurfaceLattice, dim: int) -> np.ndarray:
    """Surface area (m², m in 2D) of each cell: plan area / cosθ, θ the slope of the bed
    in the cell (thickness normal to the slope, AvaFrame's convention)."""
    dx, dy = grid.cell_size
    xc, yc = np.meshgrid(grid.x_centers, grid.y_centers)
    nz = lattice.normal(xc.ravel(), yc.ravel() if dim == 3 else None)[:, -1]
    cos = np.nan_to_num(nz.reshape(xc.shape), nan=1.0)
    return (dx * dy if dim == 3 else dx) / cos


class PeakFields(Diagnostic):
    """pft, pfv, ppr on ``grid`` (row 0 = north); ``cover_ids`` / ``cover_xy``: the
    snow cover's particles at t = 0, for the erosion depth at the end."""

    name = "peak_fields"

    def __init__(
        self,
        grid: Raster,
        cell_area: np.ndarray,
        volume: float,
        density: float,
        dim: int,
        cover_ids: np.ndarray,
        cover_xy: np.ndarray,
        kernel_m: float = 0.0,
    ) -> None:
        """``kernel_m``: radius R of the tent kernel that spreads each particle's volume
        over the cells for the thicknesses (m; 0: the cell the particle is in)."""
        super().__init__()
        dx, dy = grid.cell_size
        #: spread only where the kernel is wider than a cell (else: binning)
        self.kernel_m = kernel_m if kernel_m > max(dx, dy if grid.shape[0] > 1 else 0) else 0.0
        self.grid, self.cell_area = grid, cell_area
        self.volume, self.density, self.dim = volume, density, dim
        self.cover_ids, self.cover_xy = cover_ids, cover_xy
        self.pft = np.zeros(grid.shape)
        self.pfv = np.zeros(grid.shape)
        self.ppr = np.zeros(grid.shape)

    def _plan(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = pos[:, 0]
        return x, (pos[:, 1] if self.dim == 3 else np.zeros_like(x))

    def measure(self, sim) -> None:
        p = sim.particles
        fluid = p.kind == Kind.FLUID
        x, y = self._plan(p.position[fluid])
        speed = np.sqrt((p.velocity[fluid] ** 2).sum(axis=1))
        thick = self._thickness(x, y)
        np.fmax(self.pft, thick, out=self.pft)
        np.fmax(
            self.pfv, np.nan_to_num(rasterize_max(x, y, speed, self.grid), nan=0.0), out=self.pfv
        )
        pr = self.density * speed**2 / 1000.0
        np.fmax(self.ppr, np.nan_to_num(rasterize_max(x, y, pr, self.grid), nan=0.0), out=self.ppr)

    def _thickness(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Thickness (m, normal to the slope) of particles at plan (x, y): their volume
        per cell, spread by the kernel, over the cell's surface area."""
        v = np.full(x.size, self.volume)
        if self.kernel_m > 0:
            return rasterize_spread(x, y, v, self.grid, self.kernel_m) / self.cell_area
        return rasterize_sum(x, y, v, self.grid) / self.cell_area

    def final_fields(self, sim) -> dict[str, tuple[np.ndarray, str]]:
        """name -> (field on the grid, NaN over nodata; label with unit): the peak
        fields, the deposit now, and the erosion depth where there was a cover."""
        p = sim.particles
        snow = (p.kind == Kind.FLUID) | (p.kind == Kind.DEPOSITED)
        x, y = self._plan(p.position[snow])
        deposit = self._thickness(x, y)
        still = p.id[p.kind == Kind.ERODIBLE]
        gone = ~np.isin(self.cover_ids, still)
        ex, ey = self._plan(self.cover_xy[gone])
        erosion = self._thickness(ex, ey)
        fields = {
            "pft": (self.pft, "peak flow thickness (m)"),
            "pfv": (self.pfv, "peak flow velocity (m/s)"),
            "ppr": (self.ppr, "peak pressure (kPa)"),
            "deposit": (deposit, "snow thickness at the end, flowing + deposited (m)"),
        }
        if self.cover_ids.size:
            fields["erosion"] = (erosion, "erosion depth (m)")
        nodata = ~np.isfinite(self.grid.data)
        return {k: (np.where(nodata, np.nan, v), label) for k, (v, label) in fields.items()}

    def state(self) -> dict[str, np.ndarray]:
        return {"pft": self.pft, "pfv": self.pfv, "ppr": self.ppr}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        if "pft" in state:
            self.pft, self.pfv, self.ppr = state["pft"], state["pfv"], state["ppr"]
