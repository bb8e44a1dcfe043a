"""Bad scenario input (issue 15): every case gives one line ``error: ...`` naming the key,
the value and what is allowed, exit status 2, no traceback — before anything is
allocated or written. In-process (CliRunner, load_scenario) for speed."""

from __future__ import annotations

import tomllib
import traceback
from pathlib import Path

import pytest
from terrain_inputs import plane_dem, write_scenario
from typer.testing import CliRunner

from nadare.cli import app
from nadare.scenario import build as build_module
from nadare.scenario import terrain as terrain_module
from nadare.scenario.build import check_scenario, resolve
from nadare.scenario.load import ScenarioError, builtin_text, load_scenario

RUNNER = CliRunner()
#: The piles scenario without its variants (one build instead of three).
PILES = ("piles-42deg", "variants=[]")


def invoke(target, *sets: str):
    args = ["validate", str(target)] + [a for s in sets for a in ("--set", s)]
    return RUNNER.invoke(app, args)


def error(target, *sets: str) -> str:
    """The one error line of ``nadare validate target --set ...`` (exit status 2)."""
    res = invoke(target, *sets)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise AssertionError("".join(traceback.format_exception(res.exception)) + f"\n{sets}")
    assert res.exit_code == 2, res.output
    lines = [line for line in res.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, res.stderr
    return lines[0]


def valid(target, *sets: str) -> str:
    res = invoke(target, *sets)
    assert res.exit_code == 0, res.output
    return res.stdout


def toml_file(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# -- numbers: finite, and not booleans or strings -------------------------------------


@pytest.mark.parametrize(
    "item, key",
    [
        ("numerics.spacing_m=inf", "numerics.spacing_m"),
        ("numerics.spacing_m=nan", "numerics.spacing_m"),
        ("numerics.end_time_s=inf", "numerics.end_time_s"),
        ("material.density_kg_m3=inf", "material.density_kg_m3"),
        ("domain.size_m=[inf, 0.2]", "domain.size_m.0"),
        ("release.0.max_m=[0.05, nan]", "release.0.max_m.1"),
        ("numerics.courant=-inf", "numerics.courant"),
    ],
)
def test_inf_and_nan_are_refused(item, key):
    msg = error("dambreak-2d", item)
    assert f"'{key}': Input should be a finite number" in msg, msg


def test_inf_in_terrain_fields():
    msg = error(*PILES, "domain.surface.runout_length_m=inf")
    assert "'domain.surface.runout_length_m': Input should be a finite number" in msg
    msg = error(*PILES, "release.0.thickness_m=nan")
    assert "'release.0.thickness_m': Input should be a finite number" in msg


@pytest.mark.parametrize(
    "item, key, what",
    [
        ("numerics.end_time_s=true", "numerics.end_time_s", "valid number (got True)"),
        ("numerics.spacing_m='0.01'", "numerics.spacing_m", "valid number (got '0.01')"),
        ("numerics.wall_layers=true", "numerics.wall_layers", "valid integer (got True)"),
        ("limits.max_particles='5'", "limits.max_particles", "valid integer (got '5')"),
        ("output.figures=1", "output.figures", "valid boolean"),
    ],
)
def test_booleans_and_strings_are_not_numbers(item, key, what):
    msg = error("dambreak-2d", item)
    assert f"'{key}': Input should be a {what}" in msg, msg


def test_integers_stay_valid_for_floats_and_whole_floats_for_integers():
    s = load_scenario("dambreak-2d", ["numerics.end_time_s=1", "limits.max_particles=1e6"])
    assert s.numerics.end_time_s == 1.0 and isinstance(s.numerics.end_time_s, float)
    assert s.limits.max_particles == 1_000_000
    msg = error("dambreak-2d", "limits.max_particles=1.5e0")
    assert "'limits.max_particles'" in msg and "fractional part" in msg


def test_end_time_beyond_any_run():
    msg = error("dambreak-2d", "numerics.end_time_s=1e300")
    assert "'numerics.end_time_s'" in msg and "never end" in msg and "max_dt_s" in msg


def test_min_dt_above_max_dt():
    msg = error("dambreak-2d", "numerics.min_dt_s=0.01")
    assert "'numerics.min_dt_s': must not exceed max_dt_s = 0.0005 s (got 0.01)" in msg


# -- gravity and derived defaults -----------------------------------------------------


@pytest.mark.parametrize("g", ["0", "nan", "-9.81"])
def test_gravity_is_a_positive_finite_number(g):
    msg = error("dambreak-2d", f"numerics.gravity_m_s2={g}")
    assert "'numerics.gravity_m_s2'" in msg and "fail_speed" not in msg, msg


def test_derived_defaults_never_fail_on_keys_the_user_did_not_write():
    # g = 1e300 in a 1e9 m deep tank: the blow-up speed overflows; the size check says
    # what is wrong
    msg = error("dambreak-2d", "domain.size_m=[0.4572, 1e9]", "numerics.gravity_m_s2=1e300")
    assert "fail_speed" not in msg and "exceed limits.max_particles" in msg, msg
    s = resolve(load_scenario("dambreak-2d", ["numerics.end_time_s=1e-323"]))
    assert s.output.checkpoint_interval_s > 0


# -- sizes: estimated before anything is allocated ------------------------------------


def _no_lattice(*args, **kwargs):
    raise AssertionError("a lattice was built before the size check")


def test_huge_tank_refused_before_the_lattice(monkeypatch):
    monkeypatch.setattr(build_module, "lattice_points", _no_lattice)
    msg = error("dambreak-2d", "numerics.spacing_m=1e-6")
    assert "estimated from the geometry before building it" in msg
    assert "exceed limits.max_particles = 2000000" in msg
    assert "a spacing of about" in msg and "(numerics.spacing_m)" in msg
    msg = error("dambreak-3d", "domain.size_m=[1e6, 1e6, 1e6]")
    assert "walls (domain.size_m)" in msg and "exceed limits.max_particles" in msg


def test_huge_terrain_refused_before_the_lattice(monkeypatch):
    monkeypatch.setattr(terrain_module, "SurfaceLattice", _no_lattice)
    msg = error(*PILES, "domain.surface.slope_length_m=1e6")
    assert "the erodible cover" in msg and "exceed limits.max_particles" in msg, msg
    msg = error(*PILES, "release.0.thickness_m=1e8")
    assert "release[0] about 2.26e+11" in msg, msg
    msg = error(*PILES, "structures.1.line_m=[[0, 0], [1e8, 0]]")
    assert "structures[1] (right-wall) about 2.56e+10" in msg, msg
    msg = error("dambreak-3d", "numerics.spacing_m=1e-300")
    assert "more than 10^18 particles" in msg and "far too small" in msg, msg


def test_memory_beyond_what_is_available(monkeypatch):
    monkeypatch.setattr(build_module, "available_memory", lambda: 10 * 2**20)
    msg = error("dambreak-3d", "limits.max_particles=1e9", "numerics.spacing_m=0.004")
    assert "needs about" in msg and "GiB of memory" in msg
    assert "(10485760 bytes) are available" in msg
    monkeypatch.setattr(terrain_module, "SurfaceLattice", _no_lattice)
    msg = error(*PILES, "limits.max_particles=1e12", "output.raster_cell_m=1e-6")
    assert "output.raster_cell_m" in msg and "are available" in msg, msg


def test_huge_neighbour_skin_is_a_memory_error_not_a_crash(monkeypatch):
    monkeypatch.setattr(build_module, "available_memory", lambda: 2**30)
    msg = error("dambreak-3d", "numerics.neighbor_skin=100")
    assert "neighbour lists" in msg and "are available" in msg, msg


def test_valid_builtins_keep_their_counts():
    out = valid("dambreak-3d")
    assert "6750 fluid, 15072 wall, 17744 dummy" in out


# -- shapes of coordinate lists -------------------------------------------------------


@pytest.mark.parametrize(
    "item, fragment",
    [
        ("output.path_m=[[0, 1.5, 2], [54, 1.5]]", "'output.path_m': must be a list of [x, y]"),
        ("output.path_m=[[0, 1.5]]", "'output.path_m': must be a list of [x, y] points with at"),
        ("output.path_m=[[1, 1], [1, 1]]", "'output.path_m': must be a list of [x, y] points, not"),
        ("gates.0.line_m=[[1, 1], [1, 1]]", "'gates.0.line_m'"),
        ("gates.0.line_m=[[1, 1], [2, 2], [3, 3]]", "exactly 2 points"),
        ("gates.0.line_m=[[1, 1, 0], [2]]", "'gates.0.line_m': must be a list of [x, y]"),
        ("structures.0.center_m=[1]", "'structures.0.center_m': must be [x, y]"),
        ("structures.1.line_m=[[0, 0]]", "'structures.1.line_m'"),
        ("structures.1.line_m=[[0, 0], [0, 0]]", "coincide in plan"),
        ("release.0.x_m=[2, 1]", "'release.0.x_m': must be [a, b] with b > a"),
        ("release.0.y_m=[0, 1, 2]", "'release.0.y_m': must be [c, d] with d > c"),
        ("release.0.x_m=none", "'release.0.x_m': give exactly one of x_m, coordinates_m or file"),
        ("erodible.x_m=[3]", "'erodible.x_m': must be [a, b]"),
        ("erodible.coordinates_m=[[0, 0], [1, 1]]", "'erodible.coordinates_m'"),
        ("domain.surface.width_m=0", "'domain.surface.width_m': must be > 0 in 3D"),
        ("output.path_m=[[0, 1.5e300], [1, 1]]", "'output.path_m.0': must lie within ±1e+09 m"),
        ("release.0.thickness_m=1e300", "'release.0.thickness_m': must lie within ±1e+09"),
        ("domain.surface.transition_radius_m=100", "'domain.surface.transition_radius_m': is"),
    ],
)
def test_terrain_shapes(item, fragment):
    msg = error(*PILES, item)
    assert fragment in msg, msg


def test_dam_crest_shape(tmp_path):
    data = tomllib.loads(builtin_text("piles-42deg"))
    data.pop("variants")
    data["structures"] = [
        {"kind": "dam", "name": "d", "crest_m": [[10.0, 0.0], [10.0, 3.0, 9.0]], "height_m": 1.0}
    ]
    msg = error(write_scenario(tmp_path / "s.toml", data))
    assert "'structures.0.crest_m'" in msg and "same number of values" in msg, msg


@pytest.mark.parametrize(
    "item, fragment",
    [
        ("domain.size_m=[1, 2, 3]", "'domain.size_m': has 3 values; dimension = 2 needs 2"),
        ("domain.size_m=[1]", "'domain.size_m': must have 2 values (2D) or 3 (3D)"),
        ("release.0.min_m=[0]", "'release.0.min_m': must have 2 values"),
        ("release.0.min_m=[0, 0, 0]", "'release.0.max_m': has 2 values but min_m has 3"),
        ("release.0.max_m=[0.05, -1]", "'release.0.max_m': must be greater than min_m"),
        ("release=[{kind='layer', x_m=[0, 0.1]}]", "'release.0.thickness_m': is needed"),
        (
            "release=[{kind='layer', x_m=[0, 0.1], thickness_m=0.1}]",
            "'release.0.kind': a layer release needs domain.kind = 'terrain'",
        ),
        ("domain.kind='pool'", "'domain.kind': must be one of 'tank', 'channel', 'terrain'"),
        ("domain=3", "'domain': must be a table"),
        ("gates=[{name = 'g', x_m = 0.1}]", "'gates': needs domain.kind = 'terrain'"),
    ],
)
def test_tank_shapes_and_model_checks_name_the_key(item, fragment):
    msg = error("dambreak-2d", item)
    assert fragment in msg, msg


def test_crop_shape(tmp_path):
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)
    data = _dem_scenario(dem)
    data["domain"]["surface"]["crop_m"] = [0.0, 0.0, 5.0]
    msg = error(write_scenario(tmp_path / "s.toml", data))
    assert "'domain.surface.crop_m': must be [xmin, ymin, xmax, ymax]" in msg, msg


def _dem_scenario(dem: Path, **release) -> dict:
    rel = {"kind": "layer", "thickness_m": 1.0}
    rel.update(release or {"x_m": [4.0, 7.0], "y_m": [4.0, 7.0]})
    return {
        "name": "dem",
        "dimension": 3,
        "material": {"rheology": "bingham-dilatant"},
        "domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(dem)}},
        "release": [rel],
        "numerics": {"spacing_m": 0.5, "end_time_s": 1.0},
    }


# -- files ---------------------------------------------------------------------------


def test_non_utf8_file_names_the_byte(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(builtin_text("dambreak-2d").encode() + b"\n# Schn\xe9e\n")
    msg = error(path)
    assert str(path) in msg and "not UTF-8 text: byte 0xe9 at offset" in msg, msg
    assert "(line " in msg and "save the file as UTF-8" in msg


def test_utf8_with_bom_is_read(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + builtin_text("dambreak-2d").encode())
    assert load_scenario(path).name == "dambreak-2d"


@pytest.mark.parametrize(
    "key, value",
    [
        ("output.path_file", "'nope.geojson'"),
        ("release.0", "{kind='layer', file='nope.shp'}"),
        ("erodible.file", "'cover.geojson'"),
    ],
)
def test_missing_input_files_are_named_at_validation(key, value):
    msg = error(*PILES, "output.path_m=none", f"{key}={value}")
    name = value.split("'")[-2]
    key = key if key != "release.0" else "release.0.file"
    assert f"'{key}': no such file: " in msg and name in msg, msg


def test_missing_dem_and_dam_files(tmp_path):
    data = _dem_scenario(tmp_path / "none.tif")
    msg = error(write_scenario(tmp_path / "s.toml", data))
    assert "'domain.surface.path': no such file" in msg and "none.tif" in msg
    dem = plane_dem(tmp_path / "dem.tif", 30.0, 20.0, 12.0, 1.0)
    data = _dem_scenario(dem)
    data["structures"] = [{"kind": "dam", "name": "d", "file": "dam.shp", "height_m": 1.0}]
    msg = error(write_scenario(tmp_path / "s.toml", data))
    assert "'structures.0.file': no such file" in msg and "dam.shp" in msg
    msg = error(
        write_scenario(
            tmp_path / "s.toml",
            data
            | {"domain": {"kind": "terrain", "surface": {"kind": "dem", "path": str(tmp_path)}}},
        )
    )
    assert "'domain.surface.path': is a directory, not a file" in msg


def test_garbage_path_file(tmp_path):
    junk = tmp_path / "path.geojson"
    junk.write_text("this is not json")
    msg = error(*PILES, "output.path_m=none", f"output.path_file='{junk}'")
    assert "output.path_file" in msg and "path.geojson" in msg, msg
    assert "not a readable GeoJSON" in msg


def test_garbage_dem(tmp_path):
    junk = tmp_path / "dem.tif"
    junk.write_bytes(b"\x00garbage" * 100)
    msg = error(write_scenario(tmp_path / "s.toml", _dem_scenario(junk)))
    assert "domain.surface.path" in msg and "dem.tif" in msg, msg


# -- --set ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "item, fragment",
    [
        ("release.x.thickness_m=1", "release is a list of 1 item(s): 'x' is not an index"),
        ("release.5.max_m=[1, 1]", "release has 1 item(s): index 5 is out of range (0–0)"),
        ("release.-1.max_m=[1, 1]", "'-1' is not an index"),
        ("name.sub=1", "name is a string ('dambreak-2d'), not a table or a list"),
        ("numerics.spacing_m.x=1", "numerics.spacing_m is a number (0.0028575)"),
        ("=1", "the key before '=' is empty"),
        ("a..b=1", "the key 'a..b' has an empty part"),
        ("numerics", "expected key=value"),
        ("release.0=none", "list items cannot be removed"),
    ],
)
def test_bad_set_items(item, fragment):
    msg = error("dambreak-2d", item)
    assert f"--set {item!r}" in msg and fragment in msg, msg


def test_removing_a_missing_key_adds_nothing():
    s = load_scenario("dambreak-2d", ["erodible.thickness_m=none"])
    assert s.erodible is None


# -- names ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["", ".", "..", "/tmp/x", "a/b", "a\\\\b", "-x", "a\\u0001b", "a b", "x" * 101]
)
def test_unsafe_scenario_names(name):
    msg = error("dambreak-2d", f'name="{name}"')
    assert "'name':" in msg, msg


@pytest.mark.parametrize("name", ["..", ".", "a/b", "-f", ""])
def test_unsafe_variant_names(name):
    msg = error("piles-42deg", f'variants.1.name="{name}"')
    assert "'variants.1.name':" in msg, msg


def test_duplicate_variant_names():
    msg = error("piles-42deg", "variants.2.name='w0.50'")
    assert "'variants.2.name': variants 0 and 2 are both named 'w0.50'" in msg, msg


def test_safe_names_stay_valid():
    assert load_scenario("dambreak-2d", ["name='雪崩_v1.2-a'"]).name == "雪崩_v1.2-a"


# -- periodic widths are checked on the validation path ------------------------------


def test_periodic_terrain_width_in_validate():
    msg = error(*PILES, "domain.periodic=['y']", "numerics.spacing_m=0.7")
    assert "domain.surface.width_m = 3.0 m is periodic but not a whole multiple" in msg, msg


def test_check_scenario_runs_every_check():
    s = resolve(
        load_scenario(
            "piles-42deg", ["variants=[]", "domain.periodic=['y']", "numerics.spacing_m=0.7"]
        )
    )
    with pytest.raises(ScenarioError, match="not a whole multiple"):
        check_scenario(s)
    s = resolve(load_scenario("dambreak-2d"))
    geo = check_scenario(s)
    assert geo.fluid.shape == (800, 2)


def test_periodic_channel_width_in_validate(tmp_path):
    text = builtin_text("dambreak-2d").replace('kind = "tank"', 'kind = "channel"')
    msg = error(toml_file(tmp_path, text), "numerics.spacing_m=0.007")
    assert "domain.size_m[0] = 0.4572 m is periodic but not a whole multiple" in msg, msg
