"""Structure geometry: pile rows, dams and guide walls (geometry/structures.py)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point

from nadare.geometry.structures import (
    Dam,
    GuideWall,
    PileRow,
    StructureError,
    StructureWarning,
)
from nadare.state import Kind

L0 = 0.25
SLOPE = math.tan(math.radians(42.0))


def incline(x, y):
    """A 42° plane falling along +x with a small cross-slope (so y matters too)."""
    return SLOPE * (50.0 - np.asarray(x, float)) + 0.1 * np.asarray(y, float)


def flat(x, y):
    return np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape)


def local_coords(row: PileRow, xy: np.ndarray, centre: np.ndarray):
    d = xy - centre
    return d @ row.axis, d @ row.normal


# ----------------------------------------------------------------------------- pile rows


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(width=0.5, gap=0.5),
        dict(width=0.75, porosity=0.5),
        dict(width=0.5, porosity=0.3),
        dict(width=1.0, gap=0.35, shape="round"),
    ],
)
def test_pile_row_spacing_and_porosity_exact(kwargs):
    row = PileRow("row", height=1.5, center=(3.0, 4.0), direction_deg=30.0, count=7, **kwargs)
    w, g = row.width, row.clear_gap
    if "porosity" in kwargs:
        p = kwargs["porosity"]
        assert abs(g / (g + w) - p) < 1e-12
        assert abs(row.open_fraction - p) < 1e-12
    else:
        assert g == kwargs["gap"]
    c = row.centers()
    assert c.shape == (7, 2)
    steps = np.diff(c, axis=0)
    assert np.allclose(np.hypot(*steps.T), w + g, rtol=0, atol=1e-12)
    assert np.allclose(steps / (w + g), np.cos(np.radians([30.0, 60.0])), atol=1e-12)
    assert np.allclose(c.mean(axis=0), (3.0, 4.0), atol=1e-12)

    # measure along the row's centre line with shapely: solid = k·w, each gap = g
    u = row.axis
    line = LineString([c[0] - 2 * w * u, c[-1] + 2 * w * u])
    solid = line.intersection(shapely.union_all(row.footprints()))
    tol = 1e-9 if row.shape == "square" else 1e-3 * w
    assert abs(solid.length - 7 * w) < 7 * tol
    holes = line.difference(shapely.union_all(row.footprints()))
    inner = sorted(p.length for p in holes.geoms)[:6]  # the two end pieces are 2w long
    assert len(holes.geoms) == 8
    assert np.allclose(inner, g, atol=2 * tol)


def test_square_footprint_is_aligned_with_the_row():
    row = PileRow("row", width=0.6, height=1.0, center=(0, 0), direction_deg=25, count=1, gap=1)
    fp = row.footprints()[0]
    assert abs(fp.area - 0.36) < 1e-12
    # rotated back by -25°, the square is axis-aligned with half-side 0.3
    xy = np.asarray(fp.exterior.coords)[:-1]
    t = np.radians(-25.0)
    rot = xy @ np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])
    assert np.allclose(np.abs(rot), 0.3, atol=1e-12)


def test_row_on_a_segment_fits_as_many_piles_as_possible_symmetrically():
    start, end = np.array([10.0, 1.0]), np.array([10.0, 12.3])  # 11.3 m long
    row = PileRow("line", width=0.5, height=1.5, start=tuple(start), end=tuple(end), gap=0.5)
    k = row.n_piles
    assert k == math.floor((11.3 + 0.5) / 1.0) == 11
    c = row.centers()
    assert np.allclose(c.mean(axis=0), (start + end) / 2, atol=1e-12)
    s = (c - start) @ row.axis
    assert s.min() - 0.25 >= -1e-12 and s.max() + 0.25 <= 11.3 + 1e-12
    # one more pile would not fit
    assert (k + 1) * 0.5 + k * 0.5 > 11.3
    short = PileRow("short", width=2.0, height=1, start=(0, 0), end=(1, 0), porosity=0.5)
    assert short.n_piles == 1 and np.allclose(short.centers(), [[0.5, 0.0]])


def test_round_pile_footprint_and_particles():
    row = PileRow("round", width=1.5, height=1.0, shape="round", center=(0, 0), count=2, gap=1)
    for fp, c in zip(row.footprints(), row.centers(), strict=True):
        assert abs(fp.area - math.pi * 0.75**2) < 1e-3 * math.pi * 0.75**2
        assert fp.centroid.distance(Point(c)) < 1e-9
    sp = row.particles(L0, flat, depth_below=0.0, wall_layers=2)
    for m, c in enumerate(row.centers()):
        xy = sp.position[sp.member == m, :2]
        r = np.hypot(*(xy - c).T)
        assert r.max() < 0.75
        n_layer = np.unique(xy.round(9), axis=0).shape[0]
        # lattice points inside a circle: area / l0² within the boundary's share
        assert abs(n_layer * L0**2 - math.pi * 0.75**2) < 2 * math.pi * 0.75 * L0
    assert np.all(sp.depth > 0)
    # the outer ring (within 2 l0 of the circle or the top) is STRUCTURE, the core DUMMY
    assert set(np.unique(sp.kind)) == {Kind.STRUCTURE, Kind.DUMMY}
    assert np.array_equal(sp.kind == Kind.STRUCTURE, sp.depth < 2 * L0)


def test_square_piles_stand_on_an_inclined_plane():
    row = PileRow("p", width=0.5, height=1.5, center=(38.0, 5.0), direction_deg=70, count=5,
                  porosity=0.5)  # fmt: skip
    sp = row.particles(L0, incline, depth_below=1.0, wall_layers=2)
    assert sp.position.shape == (5 * 2 * 2 * (6 + 4), 3)
    assert sp.kind.dtype == np.int8 and sp.member.dtype == np.int32
    h = incline(sp.position[:, 0], sp.position[:, 1])
    dz = sp.position[:, 2] - h
    above = dz > 0
    assert above.sum() == 5 * 4 * 6
    # heights above the local terrain: (k + ½) l0 up to the pile height, down to depth_below
    assert np.allclose(np.sort(np.unique(dz.round(9))),
                       np.r_[-(np.arange(4)[::-1] + 0.5), np.arange(6) + 0.5] * L0)  # fmt: skip
    assert dz.max() < 1.5 and dz.min() > -1.0
    fps = row.footprints()
    for m in range(5):
        sel = sp.member == m
        assert sel.sum() == 40
        pts = shapely.points(sp.position[sel, :2])
        assert np.all(shapely.contains(fps[m], pts))
        others = shapely.union_all([f for j, f in enumerate(fps) if j != m])
        assert not np.any(shapely.intersects(others, pts))


def test_square_pile_depth_and_kinds():
    row = PileRow("d", width=1.5, height=1.0, center=(40.0, 2.0), direction_deg=15, count=1, gap=0)
    sp = row.particles(L0, incline, depth_below=0.5, wall_layers=2)
    au, an = local_coords(row, sp.position[:, :2], row.centers()[0])
    side = 0.75 - np.maximum(np.abs(au), np.abs(an))
    dz = sp.position[:, 2] - incline(sp.position[:, 0], sp.position[:, 1])
    top = 1.0 - dz
    expect = np.where(dz > 0, np.minimum(side, top), np.maximum(side, -dz))
    assert np.allclose(sp.depth, expect, atol=1e-12)
    assert np.allclose(np.sort(np.unique(side.round(12))), [0.125, 0.375, 0.625])
    is_face = sp.depth < 2 * L0
    assert np.array_equal(sp.kind == Kind.STRUCTURE, is_face)
    assert np.all(sp.kind[~is_face] == Kind.DUMMY)
    # the outer ring and the top layer are face particles; the core below the top is not
    assert np.all(sp.kind[(side < 0.2) & (dz > 0)] == Kind.STRUCTURE)
    assert np.all(sp.kind[(top < 0.2) & (dz > 0)] == Kind.STRUCTURE)
    core = (side > 0.6) & (dz > 0) & (dz < 0.5)
    assert core.any() and np.all(sp.kind[core] == Kind.DUMMY)


def test_width_not_a_multiple_of_l0_warns_with_the_represented_width():
    row = PileRow("w", width=0.6, height=1.5, center=(0, 0), count=3, gap=0.6)
    with pytest.warns(StructureWarning, match=r"'w'.*0\.6 m.*= 0\.5 m"):
        sp = row.particles(L0, flat, depth_below=0, wall_layers=2)
    au, _ = local_coords(row, sp.position[sp.member == 1, :2], row.centers()[1])
    assert abs(au.max() - au.min() + L0 - 0.5) < 1e-12
    # whole multiples do not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PileRow("ok", width=0.5, height=1.5, center=(0, 0), count=3, gap=0.5).particles(
            L0, flat, 0.0, 2
        )


def test_represented_piles_that_overlap_are_rejected():
    row = PileRow("tight", width=0.4, height=1.0, center=(0, 0), count=3, gap=0.0)
    with pytest.raises(StructureError, match="'tight'.*overlap"), pytest.warns(StructureWarning):
        row.particles(L0, flat, 0.0, 2)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(width=0, gap=1, center=(0, 0), count=2), "width"),
        (dict(width=1, height=-1, gap=1, center=(0, 0), count=2), "height"),
        (dict(width=1, gap=1, porosity=0.5, center=(0, 0), count=2), "exactly one"),
        (dict(width=1, center=(0, 0), count=2), "exactly one"),
        (dict(width=1, gap=-0.1, center=(0, 0), count=2), "gap"),
        (dict(width=1, porosity=1.0, center=(0, 0), count=2), "porosity"),
        (dict(width=1, porosity=-0.1, center=(0, 0), count=2), "porosity"),
        (dict(width=1, gap=1, center=(0, 0), count=0), "count"),
        (dict(width=1, gap=1, center=(0, 0)), "center and count"),
        (dict(width=1, gap=1, start=(0, 0)), "start and end"),
        (dict(width=1, gap=1, start=(0, 0), end=(0, 0)), "coincide"),
        (dict(width=1, gap=1, start=(0, 0), end=(1, 0), center=(0, 0), count=1), "not both"),
        (dict(width=1, gap=1), "layout"),
        (dict(width=1, gap=1, shape="hex", center=(0, 0), count=1), "shape"),
    ],
)
def test_pile_row_validation_names_the_row(kwargs, message):
    kwargs.setdefault("height", 1.0)
    with pytest.raises(StructureError, match=f"pile row 'bad'.*{message}"):
        PileRow("bad", **kwargs)


# ----------------------------------------------------------------------------- dams


def test_dam_on_an_inclined_plane_crest_height_and_face_slope():
    dam = Dam("d", crest=np.array([[20.0, 0.0], [20.0, 10.0]]), slope_deg=60.0, height=3.0)
    gx, gy = np.meshgrid(np.linspace(10, 30, 81), np.linspace(-5, 15, 81))
    raised = dam.raised(gx, gy, incline)
    assert raised.shape == gx.shape
    assert np.all(raised >= incline(gx, gy))
    assert np.any(raised > incline(gx, gy) + 1.0)
    y = np.linspace(0, 10, 11)
    assert np.allclose(dam.raised(np.full(11, 20.0), y, incline), incline(20.0, y) + 3.0)
    # faces: measured from `raised` across the crest, both sides, at 60°
    for sign in (-1.0, 1.0):
        d = np.array([0.2, 0.8])
        z = dam.raised(20.0 + sign * d, np.full(2, 5.0), incline)
        angle = math.degrees(math.atan(-(z[1] - z[0]) / (d[1] - d[0])))
        assert abs(angle - 60.0) < 1e-9
    # far away the terrain is untouched
    assert np.allclose(dam.raised(np.array([12.0, 28.0]), np.array([5.0, 5.0]), incline),
                       incline(np.array([12.0, 28.0]), 5.0))  # fmt: skip


def test_polylinez_crest_interpolates_z_and_has_rounded_ends():
    crest = np.array([[0.0, 0.0, 105.0], [10.0, 0.0, 103.0], [10.0, 10.0, 104.0]])
    dam = Dam("z", crest=crest, slope_deg=45.0)
    base = lambda x, y: np.full(np.shape(x), 100.0)  # noqa: E731
    assert np.allclose(dam.surface(crest[:, 0], crest[:, 1], base), crest[:, 2])
    assert np.allclose(dam.surface(np.array([5.0, 10.0]), np.array([0.0, 5.0]), base),
                       [104.0, 103.5])  # fmt: skip
    # perpendicular offset from a segment's middle: z − d·tan 45°
    assert np.isclose(dam.surface(np.array([5.0]), np.array([-1.5]), base)[0], 104.0 - 1.5)
    # beyond the first end along the crest: radial (a half-cone)
    assert np.isclose(dam.surface(np.array([-2.0]), np.array([0.0]), base)[0], 105.0 - 2.0)
    assert np.isclose(dam.surface(np.array([-3.0]), np.array([4.0]), base)[0], 105.0 - 5.0)
    assert np.isclose(dam.raised(np.array([-30.0]), np.array([0.0]), base)[0], 100.0)


def test_dam_footprint_matches_the_lattice_and_the_stadium_area():
    dam = Dam("f", crest=np.array([[0.0, 0.0], [10.0, 0.0]]), slope_deg=60.0, height=3.0)
    fp = dam.footprint(flat, L0)
    d = 3.0 / math.tan(math.radians(60.0))
    stadium = 10 * 2 * d + math.pi * d * d
    perimeter = 20 + 2 * math.pi * d
    assert abs(fp.area - stadium) < perimeter * L0 / 2
    assert fp.buffer(1e-9).covers(LineString([(0, 0), (10, 0)]).buffer(d - L0))
    assert LineString([(0, 0), (10, 0)]).buffer(d + L0).covers(fp)
    # a lattice point is in the footprint exactly when the dam covers it
    xs = (np.arange(-30, 70) + 0.5) * L0
    ys = (np.arange(-20, 20) + 0.5) * L0
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    inside = shapely.contains(fp, shapely.points(gx, gy))
    assert inside.any()
    assert np.array_equal(inside, dam.covers(gx, gy, flat))


def test_dam_validation():
    with pytest.raises(StructureError, match="dam 'a'.*height"):
        Dam("a", crest=np.array([[0, 0], [1, 0]]))
    with pytest.raises(StructureError, match="dam 'b'.*do not also give height"):
        Dam("b", crest=np.array([[0, 0, 1], [1, 0, 1]]), height=2.0)
    with pytest.raises(StructureError, match="dam 'c'.*slope_deg"):
        Dam("c", crest=np.array([[0, 0], [1, 0]]), height=1.0, slope_deg=90.0)
    with pytest.raises(StructureError, match="dam 'd'.*k >= 2"):
        Dam("d", crest=np.array([[0, 0]]), height=1.0)
    with pytest.raises(StructureError, match="dam 'e'.*repeated"):
        Dam("e", crest=np.array([[0, 0], [0, 0], [1, 1]]), height=1.0)
    below = Dam("g", crest=np.array([[0, 0, -5.0], [1, 0, -5.0]]))
    with pytest.raises(StructureError, match="dam 'g'.*nowhere above"):
        below.footprint(flat, L0)


# ----------------------------------------------------------------------------- guide walls


def test_guide_wall_spacing_along_the_line_is_exact():
    # collinear segments whose lengths are not multiples of l0
    line = np.array([[0.0, 2.0], [1.3, 2.0], [4.05, 2.0], [7.6, 2.0]])
    wall = GuideWall("g", line=line, height=1.0, side="right")
    sp = wall.particles(L0, incline, depth_below=0.5, layers=4, wall_layers=2)
    xy = np.unique(sp.position[:, :2].round(12), axis=0)
    assert np.allclose(np.unique(xy[:, 1].round(12)), 2.0 - (np.arange(4)[::-1] + 0.5) * L0)
    face = np.sort(xy[np.isclose(xy[:, 1], 2.0 - L0 / 2), 0])
    assert np.allclose(face, (np.arange(30) + 0.5) * L0, atol=1e-12)
    assert np.allclose(np.diff(face), L0, atol=1e-12)
    dz = sp.position[:, 2] - incline(sp.position[:, 0], sp.position[:, 1])
    assert np.allclose(np.sort(np.unique(dz.round(9))), (np.arange(-2, 4) + 0.5) * L0)


@pytest.mark.parametrize("side", ["left", "right"])
def test_guide_wall_with_corners_has_no_duplicates_and_stays_on_its_side(side):
    # right-angle, obtuse and acute turns both ways
    line = np.array([[0, 0], [5, 0], [8, 3], [8, 8], [3, 8.5], [3, 4.0], [1.0, 6.0]])
    wall = GuideWall("corners", line=line, height=0.8, side=side)
    layers = 4
    with pytest.warns(StructureWarning, match=r"height 0\.8 m .* 3 layers = 0\.75 m"):
        sp = wall.particles(L0, flat, depth_below=0.3, layers=layers, wall_layers=2)
    d, _ = cKDTree(sp.position).query(sp.position, k=2)
    assert d[:, 1].min() >= 0.99 * L0
    xy = shapely.points(sp.position[:, :2])
    body = wall.footprint(L0, layers).buffer(1e-9)
    other = GuideWall("o", line, 1.0, "right" if side == "left" else "left")
    assert np.all(shapely.contains(body, xy))
    assert not np.any(shapely.contains(other.footprint(L0, layers).buffer(-1e-6), xy))
    # no holes wider than 2 l0 in the body (coverage), checked on a fine grid
    gx, gy = np.meshgrid(np.arange(-1, 10, 0.1), np.arange(-1, 10, 0.1))
    probe = shapely.points(gx.ravel(), gy.ravel())
    probe = probe[shapely.contains(wall.footprint(L0, layers).buffer(-L0), probe)]
    plan = np.unique(sp.position[:, :2].round(9), axis=0)
    gap, _ = cKDTree(plan).query(shapely.get_coordinates(probe), k=1)
    assert gap.max() < 1.0 * L0


def test_guide_wall_kinds_and_depth():
    wall = GuideWall("k", line=np.array([[0, 0], [10, 0]]), height=1.0, side="left")
    sp = wall.particles(L0, flat, depth_below=0.5, layers=4, wall_layers=2)
    x, y, z = sp.position.T
    assert np.all(y > 0) and np.all(sp.depth > 0)
    expect_plan = np.minimum(y, np.minimum(x, 10 - x))
    expect = np.where(z > 0, np.minimum(expect_plan, 1.0 - z), np.maximum(expect_plan, -z))
    assert np.allclose(sp.depth, expect, atol=1e-12)
    assert np.array_equal(sp.kind == Kind.STRUCTURE, sp.depth < 2 * L0)
    middle = (x > 1) & (x < 9) & (z > 0) & (z < 0.5)
    assert np.all(sp.kind[middle & (y < 0.5)] == Kind.STRUCTURE)
    assert np.all(sp.kind[middle & (y > 0.5)] == Kind.DUMMY)
    assert np.all(sp.member == 0)


def test_guide_wall_validation():
    with pytest.raises(StructureError, match="guide wall 'a'.*side"):
        GuideWall("a", line=np.array([[0, 0], [1, 0]]), height=1, side="up")
    with pytest.raises(StructureError, match="guide wall 'b'.*repeated"):
        GuideWall("b", line=np.array([[0, 0], [1, 0], [1, 0]]), height=1)
    with pytest.raises(StructureError, match="guide wall 'c'.*height"):
        GuideWall("c", line=np.array([[0, 0], [1, 0]]), height=0)
    wall = GuideWall("d", line=np.array([[0, 0], [1, 0]]), height=1)
    with pytest.raises(StructureError, match="guide wall 'd'.*layers"):
        wall.particles(L0, flat, 0.0, layers=0, wall_layers=2)
    nan = lambda x, y: np.full(np.shape(x), np.nan)  # noqa: E731
    with pytest.raises(StructureError, match="guide wall 'd'.*undefined"):
        wall.particles(L0, nan, 0.0, layers=2, wall_layers=2)


def test_a_dam_does_not_make_terrain_of_nodata():
    """A DEM's nodata cells stay no terrain under a dam's raise (whose face formula is
    finite everywhere): before, np.fmax turned the nodata around avaKot into terrain
    at the dam face's height and the release lost 94 % of its particles."""
    from nadare.geometry.terrain import GridSurface, RaisedSurface

    z = np.tile(np.linspace(50.0, 0.0, 51), (21, 1))  # 1 m cells, falling along +x
    z[:, :10] = np.nan  # nodata up the slope
    dem = GridSurface(0.0, 0.0, 1.0, 1.0, z)
    dam = Dam("d", crest=np.array([[30.0, 2.0], [30.0, 18.0]]), slope_deg=60.0, height=3.0)
    bed = RaisedSurface(dem, [dam.surface])
    x = np.array([2.0, 5.0, 30.0, 40.0])
    y = np.full(4, 10.0)
    h = bed.height(x, y)
    assert np.isnan(h[:2]).all()
    assert h[2] == pytest.approx(dem.height(x[2:3], y[2:3])[0] + 3.0)
    assert h[3] == pytest.approx(dem.height(x[3:], y[3:])[0])
