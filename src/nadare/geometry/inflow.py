"""An inflow section: flowing snow enters the run through a line, driven by a hydrograph.

Upstream of the line lies a buffer zone, ``buffer`` m long along the bed: a conveyor of
columns one l0 apart along the bed, each with rows at (j + ½) l0 from it, and in 3D
sites one l0 apart along the line. The buffer particles are flowing snow (Kind.FLUID):
they take part in the number density, the pressure equation and the viscous term, so
the fluid just downstream of the line has a full neighbourhood. Their motion is
prescribed: before every step they are put back on the conveyor, which moves along the
bed with the section's velocity u(t), with velocity u(t) t (t the bed's tangent across
the line; a plug profile). A column that reaches the line (s ≥ 0) is released and moves
freely from then on; new columns appear at the upstream end (docs/nesting.md, "Inflow").
Buffer particles have erosion's ``mobile`` flag cleared before every step, so they never
deposit or erode; a released one has it set.

Depth and flux. Each column not yet at the line holds the rows of the depth it will
have when it reaches the line, k = round(h(t + τ)/l0) with τ = −s/u (at least one row
while Q > 0): rows are added or taken away inside the buffer as the forecast changes.
The conveyor moves at u = Q(t) / (k_front M l0^(d−1)), k_front the rows of the column at
the line and M the sites of the segment, so that the volume crossing the line is the
hydrograph's Q(t) at every step, from the first one.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from nadare.geometry.gates import Gate
from nadare.geometry.terrain import Surface, gradient
from nadare.state import Kind, Particles

log = logging.getLogger("nadare")

#: Bit set in the ids of particles that entered through an inflow section.
INFLOW_ID_FLAG = np.int64(1) << np.int64(60)


@dataclass
class InflowDrive:
    """Depth h (m, slope-normal) and volume flux Q (m³/s per segment; m²/s in 2D)
    against time, linear between the given times. Before the first and after the last
    time nothing enters, unless only one time is given (a constant inflow)."""

    time: np.ndarray  # (m,)
    depth: np.ndarray  # (m, segments)
    flux: np.ndarray  # (m, segments)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float)
        self.depth = np.atleast_2d(np.asarray(self.depth, dtype=float))
        self.flux = np.atleast_2d(np.asarray(self.flux, dtype=float))

    @property
    def segments(self) -> int:
        return self.depth.shape[1]

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(h, Q) per segment at time ``t`` (s)."""
        if self.time.size == 1:
            return self.depth[0], self.flux[0]
        if t < self.time[0] or t > self.time[-1]:
            zero = np.zeros(self.segments)
            return zero, zero
        h = np.array([np.interp(t, self.time, c) for c in self.depth.T])
        q = np.array([np.interp(t, self.time, c) for c in self.flux.T])
        return h, np.maximum(q, 0.0)

    def volume(self, t0: float, t1: float) -> float:
        """∫Q dt over [t0, t1] (m³; m² in 2D), all segments (for checks)."""
        if self.time.size == 1:
            return float(self.flux[0].sum() * (t1 - t0))
        ts = np.linspace(t0, t1, 2001)
        q = np.array([self.at(t)[1].sum() for t in ts])
        return float(np.sum(0.5 * (q[1:] + q[:-1]) * np.diff(ts)))  # trapezoid (numpy 1 too)


@dataclass
class _Columns:
    """The buffer's column sites across the section: bed point, tangent and normal."""

    segment: np.ndarray  # (c,) segment of each lateral site
    base: np.ndarray  # (c, dim) bed point under the line
    tangent: np.ndarray  # (c, dim) along the bed, downstream
    normal: np.ndarray  # (c, dim) out of the bed


@dataclass
class InflowSection:
    """The time loop's view of an inflow section (a Boundary, simulation.py).

    ``gate``: the line (its downstream side is where the snow goes); ``surface``: the
    bed; ``buffer``: the buffer zone's length (m) along the bed upstream of the line."""

    name: str
    gate: Gate
    surface: Surface
    spacing: float
    dim: int
    drive: InflowDrive
    buffer: float
    #: deposition speed (m/s; 0: no deposition in the run): below the line, within the
    #: reach of the conveyor, slower particles are kept from depositing (_keep_moving)
    deposit_speed: float = 0.0
    inflow: int = 0  # particles added so far, less those taken back in the buffer
    entered: int = 0  # particles released through the line so far
    time: float = 0.0
    #: the buffer's particles (sorted by id): site, row, position s (m) along the bed
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    site: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    row: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    along: np.ndarray = field(default_factory=lambda: np.zeros(0))
    next_id: int = 0
    started: bool = False
    #: snow-cover particles under the buffer made bed (scenario/terrain.py, docs/nesting.md)
    cover_as_bed: int = 0

    def __post_init__(self) -> None:
        self.columns = self._sites()
        #: how far above the bed each site's rows start (m): the snow cover (lay_on)
        self.lift = np.zeros(self.columns.base.shape[0])
        k = self.drive.segments
        #: s (m, < 0) of each segment's first column below the buffer's upstream end
        self.back = np.full(k, -self.buffer + 0.5 * self.spacing)
        self.velocity = np.zeros(k)  # u (m/s) the buffer was last given, per segment

    # -- geometry ----------------------------------------------------------------------
    def _sites(self) -> _Columns:
        l0, d = self.spacing, self.dim
        k = self.drive.segments
        if d == 2:
            plan = np.array([[self.gate.x]])
            segment = np.zeros(1, np.int64)
        else:
            a, b = self.gate.line
            count = max(int(np.floor(self.gate.length / l0 + 1e-9)), 1)
            w = (np.arange(count) + 0.5) * self.gate.length / count
            plan = a + np.outer(w / self.gate.length, b - a)
            segment = np.minimum((w / self.gate.length * k).astype(np.int64), k - 1)
        y = plan[:, 1] if d == 3 else None
        z = self.surface.height(plan[:, 0], y)
        gx, gy = gradient(self.surface, plan[:, 0], y, l0)
        n_plan = self.gate.normal(d)
        grad = np.stack([gx, gy], axis=1)[:, : d - 1]
        g_n = grad @ n_plan
        tangent = np.concatenate([np.tile(n_plan, (plan.shape[0], 1)), g_n[:, None]], axis=1)
        tangent /= np.linalg.norm(tangent, axis=1)[:, None]
        normal = np.concatenate([-grad, np.ones((plan.shape[0], 1))], axis=1)
        normal /= np.linalg.norm(normal, axis=1)[:, None]
        base = np.concatenate([plan, z[:, None]], axis=1)
        return _Columns(segment, base, tangent, normal)

    def sites_per_segment(self) -> np.ndarray:
        return np.bincount(self.columns.segment, minlength=self.drive.segments)

    def positions(self, site, row, along) -> np.ndarray:
        """Positions (m) of buffer particles: row j of the column at s = ``along`` over
        lateral site ``site``, at (j + ½) l0 above the bed or the snow cover on it."""
        c = self.columns
        n = self.lift[site] + (row + 0.5) * self.spacing
        return c.base[site] + along[:, None] * c.tangent[site] + n[:, None] * c.normal[site]

    def lay_on(self, cover: np.ndarray) -> None:
        """Lay the buffer on the snow cover ``cover`` (positions of its particles, m):
        each site's rows start half an l0 above the highest cover particle under the
        site's whole buffer (in plan within ¾ l0 of it), measured along the bed's normal.
        The cover stays where it is, under the buffer."""
        from scipy.spatial import cKDTree

        self.lift = np.zeros(self.columns.base.shape[0])
        if cover.shape[0] == 0:
            return
        tree = cKDTree(cover[:, :-1])
        c = self.columns
        along = -(np.arange(max(int(np.ceil(self.buffer / self.spacing)), 1) + 1) * self.spacing)
        for k in range(c.base.shape[0]):
            pts = c.base[k] + along[:, None] * c.tangent[k]
            near = sorted(
                {j for js in tree.query_ball_point(pts[:, :-1], 0.75 * self.spacing) for j in js}
            )
            if near:
                height = (cover[near] - c.base[k]) @ c.normal[k]
                self.lift[k] = max(float(height.max()) + 0.5 * self.spacing, 0.0)

    def footprint(self) -> np.ndarray:
        """Positions (m) of a full buffer at the hydrograph's largest depth (for the
        geometry that is built around the flow before it starts: walls, path, gates)."""
        k = max(int(np.rint(self.drive.depth.max() / self.spacing)), 1)
        along = -(np.arange(max(int(self.buffer / self.spacing), 1)) + 0.5) * self.spacing
        site, row, s = np.meshgrid(np.arange(self.columns.base.shape[0]), np.arange(k), along)
        return self.positions(site.ravel(), row.ravel(), s.ravel())

    # -- depth and speed ---------------------------------------------------------------
    def _rows(self, h: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Rows k = round(h / l0), at least 1 where Q > 0, 0 where Q = 0."""
        return np.where(q > 0, np.maximum(np.rint(h / self.spacing), 1), 0).astype(np.int64)

    def _column_slots(self) -> list[np.ndarray]:
        """Per segment, the s (m) of every column of the conveyor (upstream end first)."""
        l0 = self.spacing
        return [np.arange(b, -1e-9 * l0, l0) for b in self.back]

    def _wanted_rows(self, t: float, u: np.ndarray) -> list[np.ndarray]:
        """Per segment and column: the rows of the depth it will have at the line."""
        out = []
        for k, slots in enumerate(self._column_slots()):
            if u[k] > 0:
                ahead = t - slots / u[k]
            else:
                ahead = np.full(slots.size, t)
            hq = [self.drive.at(float(a)) for a in ahead]
            h = np.array([v[0][k] for v in hq])
            q = np.array([v[1][k] for v in hq])
            out.append(self._rows(h, q))
        return out

    def _speed(self, t: float) -> np.ndarray:
        """u = Q(t) / (k_front M l0^(d−1)) per segment (m/s); 0 with no column at the
        line."""
        _, q = self.drive.at(t)
        front = np.zeros(self.drive.segments, np.int64)
        seg = self.columns.segment[self.site]
        for k in range(self.drive.segments):
            mine = seg == k
            if mine.any():
                first = self.along[mine].max()
                rows = self.row[mine & (self.along > first - 0.5 * self.spacing)]
                front[k] = np.unique(rows).size
        area = front * self.sites_per_segment() * self.spacing ** (self.dim - 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(area > 0, q / area, 0.0)

    # -- the boundary ------------------------------------------------------------------
    def initial_particles(self, t: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The buffer at time ``t`` (s), laid and tracked: (positions, velocities, ids) of
        the particles the run starts with (scenario/build.py puts them in)."""
        self.started, self.time = True, t
        position, ids = self._fill(t)
        self.velocity = self._speed(t)
        return position, self._velocities(self.site), ids

    def update(self, particles: Particles, t: float = 0.0) -> bool:
        """Move the conveyor to time ``t`` (s), release what reached the line, fill the
        columns for their depth at the line, set the speed; True if particles were added
        or taken away."""
        if not self.started:
            self.started, self.time = True, t
        self.along += (self.velocity * (t - self.time))[self.columns.segment[self.site]]
        self.back += self.velocity * (t - self.time)
        self.time = t
        idx = self._indices(particles)
        particles.position[idx] = self.positions(self.site, self.row, self.along)
        out = self.along >= 0.0
        self.entered += int(out.sum())
        if particles.mobile is not None:
            particles.mobile[idx[out]] = 1  # released: flowing snow that has moved
        self._keep(~out)
        gone = self._trim(t)
        changed = gone.size > 0
        if changed:
            keep = np.ones(particles.n, dtype=bool)
            keep[idx[~out][gone]] = False
            particles.reorder(keep)
        position, ids = self._fill(t)
        if ids.size:
            particles.append(position, np.zeros_like(position), np.full(ids.size, Kind.FLUID), ids)
            changed = True
        self.velocity = self._speed(t)
        idx = self._indices(particles)
        particles.velocity[idx] = self._velocities(self.site)
        if particles.mobile is not None:
            # not "moved since it started flowing" (physics/erosion.py): a buffer
            # particle neither deposits nor erodes, whatever its prescribed speed
            particles.mobile[idx] = 0
            self._keep_moving(particles)
        return changed

    def reach(self) -> float:
        """How far below the line (m, in plan) the conveyor's particles act: the upper
        rows lean over the line along the bed's normal (at most the largest depth), plus
        the kernel's reach (5 l0)."""
        return float(self.drive.depth.max()) + 5.0 * self.spacing

    def _keep_moving(self, particles: Particles) -> None:
        """No deposit where the conveyor pushes: every released particle from the
        buffer's upstream end to reach() below the line has erosion's mobile flag cleared
        before the step. Erosion sets it again for a particle faster than the deposition
        speed (physics/erosion.py), so fast ones erode as anywhere, but one slow enough
        to deposit cannot. Otherwise the slow tail of a hydrograph deposits at the line,
        and the conveyor, which cannot move back, crushes the next columns onto that
        deposit (measured: particles 1 mm apart at the line, one of which was thrown off
        at 4,600 m/s when it was entrained again; docs/nesting.md)."""
        if self.deposit_speed <= 0.0:
            return
        fluid = np.flatnonzero(particles.kind == Kind.FLUID)
        side, along = self.gate.frame(particles.position[fluid, : self.dim - 1], self.dim)
        near = (side > -self.buffer - self.spacing) & (side < self.reach())
        if self.dim == 3:
            near &= (along >= 0.0) & (along <= 1.0)
        particles.mobile[fluid[near]] = 0

    def _velocities(self, site: np.ndarray) -> np.ndarray:
        return self.velocity[self.columns.segment[site]][:, None] * self.columns.tangent[site]

    def _indices(self, particles: Particles) -> np.ndarray:
        """Where the buffer's particles are in ``particles`` (by id)."""
        if self.ids.size == 0:
            return np.zeros(0, np.int64)
        order = np.argsort(particles.id)
        return order[np.searchsorted(particles.id, self.ids, sorter=order)]

    def _keep(self, mask: np.ndarray) -> None:
        self.ids, self.site = self.ids[mask], self.site[mask]
        self.row, self.along = self.row[mask], self.along[mask]

    def _slot_of(self) -> np.ndarray:
        """The column (index in _column_slots) of each buffer particle."""
        back = self.back[self.columns.segment[self.site]]
        return np.rint((self.along - back) / self.spacing).astype(np.int64)

    def _trim(self, t: float) -> np.ndarray:
        """Take away the rows a column no longer wants; returns their positions in the
        buffer's arrays (before the removal, which is done here)."""
        self.back -= self.spacing * np.floor((self.back + self.buffer) / self.spacing + 1e-9)
        if self.ids.size == 0:
            return np.zeros(0, np.int64)
        wanted = self._wanted_rows(t, self._forecast_speed(t))
        seg, slot = self.columns.segment[self.site], self._slot_of()
        limit = np.array(
            [wanted[k][i] if i < wanted[k].size else 0 for k, i in zip(seg, slot, strict=True)]
        )
        extra = (self.row >= limit) & (self.along < -self.spacing)  # the line's column stays
        gone = np.flatnonzero(extra)
        self.inflow -= gone.size
        self._keep(~extra)
        return gone

    def _forecast_speed(self, t: float) -> np.ndarray:
        """The speed that the forecast of the columns' depth assumes: the last one, or
        Q / (k M l0^(d−1)) of the depth now when the buffer is at rest."""
        h, q = self.drive.at(t)
        area = self._rows(h, q) * self.sites_per_segment() * self.spacing ** (self.dim - 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            now = np.where(area > 0, q / area, 0.0)
        return np.where(self.velocity > 0, self.velocity, now)

    def _fill(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Add the rows each column wants and does not have: (positions, ids)."""
        self.back -= self.spacing * np.floor((self.back + self.buffer) / self.spacing + 1e-9)
        wanted = self._wanted_rows(t, self._forecast_speed(t))
        have: set[tuple[int, int, int]] = set()
        if self.ids.size:
            keys = zip(self.site.tolist(), self._slot_of().tolist(), self.row.tolist(), strict=True)
            have = set(keys)
        sites = [np.flatnonzero(self.columns.segment == k) for k in range(self.drive.segments)]
        new = [
            (c, i, j, s_i)
            for k, slots in enumerate(self._column_slots())
            for i, s_i in enumerate(slots)
            for c in sites[k]
            for j in range(wanted[k][i])
            if (int(c), i, j) not in have
        ]
        if not new:
            return np.zeros((0, self.dim)), np.zeros(0, np.int64)
        site = np.array([n[0] for n in new], np.int64)
        row = np.array([n[2] for n in new], np.int64)
        along = np.array([n[3] for n in new])
        ids = INFLOW_ID_FLAG | (self.next_id + np.arange(site.size, dtype=np.int64))
        self.next_id += site.size
        self.inflow += site.size
        self.ids = np.concatenate([self.ids, ids])  # ids grow: the arrays stay sorted by id
        self.site, self.row = np.concatenate([self.site, site]), np.concatenate([self.row, row])
        self.along = np.concatenate([self.along, along])
        return self.positions(site, row, along), ids

    def check(self, particles: Particles) -> str | None:
        return None

    # -- resume ------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        key = f"inflows/{self.name}"
        return {
            f"{key}/ids": self.ids,
            f"{key}/site": self.site,
            f"{key}/row": self.row,
            f"{key}/along": self.along,
            f"{key}/back": self.back,
            f"{key}/velocity": self.velocity,
            f"{key}/counts": np.array([self.inflow, self.entered, self.next_id], np.int64),
            f"{key}/time": np.array([self.time]),
        }

    def restore(self, state: dict[str, np.ndarray]) -> None:
        key = f"inflows/{self.name}"
        if f"{key}/ids" not in state:
            return
        self.ids = np.asarray(state[f"{key}/ids"], np.int64)
        self.site = np.asarray(state[f"{key}/site"], np.int64)
        self.row = np.asarray(state[f"{key}/row"], np.int64)
        self.along = np.asarray(state[f"{key}/along"], float).copy()
        self.back = np.asarray(state[f"{key}/back"], float).copy()
        self.velocity = np.asarray(state[f"{key}/velocity"], float).copy()
        self.inflow, self.entered, self.next_id = (int(v) for v in state[f"{key}/counts"])
        self.time = float(state[f"{key}/time"][0])
        self.started = True

    def summary(self) -> dict[str, float]:
        volume = self.spacing**self.dim
        return {
            "entered_volume_m3": self.entered * volume,
            "in_buffer": int(self.ids.size),
            "added": self.inflow,
            "cover_as_bed": self.cover_as_bed,
        }
