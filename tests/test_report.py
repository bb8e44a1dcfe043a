"""Run and comparison reports (nadare.analysis.report) on results directories made here."""

from __future__ import annotations

import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from nadare.analysis.report import (  # noqa: E402
    deposit_upstream,
    report_warnings,
    write_comparison,
    write_report,
)
from nadare.io.checkpoint import write_checkpoint  # noqa: E402
from nadare.state import Kind, Particles  # noqa: E402

SCENARIO = """\
name = "fake-piles"
description = "A fake terrain run with one pile row."
dimension = 3

[material]
rheology = "bingham"
density_kg_m3 = 300.0
cohesion_pa = 100.0
friction_angle_deg = 24.0

[domain]
kind = "terrain"

[domain.surface]
kind = "plane-runout"
slope_deg = 35.0
slope_length_m = 10.0
runout_length_m = 5.0

[[release]]
kind = "layer"
x_m = [1.0, 3.0]
thickness_m = 1.0

[[structures]]
kind = "piles"
name = "piles"
width_m = 0.5
height_m = 1.5
porosity = 0.5

[[gates]]
name = "pile-line"
line_m = [[8.0, 3.0], [8.0, 0.0]]

[erosion]
erosion = true
deposition = false

[numerics]
spacing_m = 0.5
end_time_s = 2.0
"""

TS_COLUMNS = [
    "t",
    "step",
    "fluid",
    "max_speed",
    "kinetic_energy",
    "front",
    "max_pressure",
    "deposited",
    "erodible",
    "entrained_volume",
    "lost",
    "front_s",
    "travel_angle_deg",
]


def _csv(path: Path, columns: list[str], rows: list[list[float]]) -> None:
    lines = [",".join(columns)] + [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def _png(path: Path) -> None:
    plt.imsave(path, np.arange(16.0).reshape(4, 4))


def _run_json(**over) -> dict:
    data = {
        "nadare_version": "0.1.0",
        "scenario": "fake-piles",
        "status": "stopped",
        "reason": "kinetic energy fell below 0.01 of its peak",
        "time_s": 1.5,
        "steps": 100,
        "wall_time_s": 3.0,
        "threads": 2,
        "particles": {"total": 1000, "fluid": 90, "lost": 0, "deposited": 10, "erodible": 20},
        "pressure_solver": {"unconverged_steps": 0},
        "collisions": 10,
        "viscosity_capped_particle_steps": 0,
        "interior_density_ratio": {"first": 1.0, "last": 1.01, "drift": 0.01},
        "erosion": {"entrained_volume": 1.25},
        "stop": {"stopped": True, "time_s": 1.5, "reason": "kinetic energy"},
    }
    data.update(over)
    return data


def fake_run(
    path: Path,
    passed: list[int] | None = None,
    force_kn: float = 12.0,
    deposited_x: list[float] | None = None,
    **run_over,
) -> Path:
    """A terrain results directory with every file a report reads."""
    path.mkdir(parents=True)
    (path / "scenario.toml").write_text(SCENARIO)
    passed = passed or [0, 0, 5, 12]
    t = [0.0, 0.5, 1.0, 1.5]
    # fluid + deposited + erodible + lost = 120 on every row (erosion turns erodible into
    # flowing, deposition flowing into deposited)
    rows = [
        [0.0, 0, 100, 0.0, 0.0, 3.0, 0.0, 0, 20, 0.0, 0, 2.0, 35.0],
        [0.5, 30, 110, 4.0, 500.0, 6.0, 2500.0, 0, 10, 0.625, 0, 5.0, 33.0],
        [1.0, 60, 100, 7.5, 900.0, 9.0, 8000.0, 10, 10, 0.625, 0, 8.5, 30.0],
        [1.5, 100, 100, 1.0, 50.0, 11.0, 3000.0, 10, 10, 1.25, 0, 10.5, 28.5],
    ]
    _csv(path / "timeseries.csv", TS_COLUMNS, rows)
    _csv(
        path / "gates.csv",
        ["t", "pile-line_count", "pile-line_volume"],
        [[a, c, c * 0.125] for a, c in zip(t, passed, strict=True)],
    )
    force = [0.0, force_kn * 500.0, force_kn * 1000.0, force_kn * 200.0]
    _csv(
        path / "structures.csv",
        ["t", "piles_fx", "piles_fy", "piles_fz", "piles_force"],
        [[a, f, 0.0, 0.0, f] for a, f in zip(t, force, strict=True)],
    )
    terrain = {
        "ppr": {"file": "rasters/ppr.tif", "max": 42.5},
        "gates": {"pile-line": passed[-1]},
        "gate_volumes_m3": {"pile-line": passed[-1] * 0.125},
        "structures": {"piles": {"peak_force_N": force_kn * 1000.0, "peak_time_s": 1.0}},
    }
    (path / "run.json").write_text(json.dumps(_run_json(terrain=terrain, **run_over)))
    figures = path / "figures"
    figures.mkdir()
    for name in ("map_pft.png", "map_ppr.png", "timeseries.png"):
        _png(figures / name)
    entries = []
    for i in range(10):
        _png(figures / f"snapshot_{i:05d}.png")
        entries.append(f'<DataSet timestep="{0.15 * i:.6g}" file="snapshots/p_{i:05d}.vtu"/>')
    (path / "particles.pvd").write_text(
        "<VTKFile><Collection>" + "".join(entries) + "</Collection></VTKFile>"
    )
    if deposited_x is not None:
        pos = [[x, 1.0, 0.0] for x in deposited_x] + [[2.0, 1.0, 0.0], [3.0, 1.0, 0.0]]
        kind = [Kind.DEPOSITED] * len(deposited_x) + [Kind.FLUID, Kind.WALL]
        particles = Particles.from_arrays(np.array(pos, dtype=float), np.array(kind))
        write_checkpoint(path / "checkpoint.h5", particles, {"time": 1.5, "step": 100})
    return path


def _self_contained(page: str) -> None:
    """Every src/href of the HTML is embedded data: no files, no network, no scripts."""
    refs = re.findall(r'(?:src|href)\s*=\s*["\']([^"\']*)', page)
    assert refs, "expected embedded images"
    assert all(r.startswith("data:image/png;base64,") for r in refs), refs
    assert "<script" not in page.lower()
    assert "<link" not in page.lower()


def test_run_report_has_key_numbers_and_embedded_figures(tmp_path):
    run = fake_run(tmp_path / "run")
    md, page = write_report(run)
    assert (md, page) == (run / "report.md", run / "report.html")
    text, html = md.read_text(), page.read_text()
    assert "fake-piles" in text and "A fake terrain run with one pile row." in text
    assert "stopped" in text and "kinetic energy fell below" in text
    assert "bingham" in text and "cohesion_pa = 100.0" in text
    assert "10.5 m" in text  # runout = max front_s, not max front (11)
    assert "28.5 °" in text  # travel angle at the end
    assert "7.5 m/s" in text
    assert "42.5 kPa" in text  # run.json terrain.ppr.max
    assert "| pile-line | 12 | 1.5 |" in text
    assert "| piles | 12 | 1 |" in text  # kN, at t
    assert "erosion on, deposition off" in text
    assert "| initial | 100 | 0 | 20 | 0 |" in text
    assert "| final | 100 | 10 | 10 | 0 |" in text
    assert "held" in text and "NOT held" not in text
    # figures: linked by relative path in Markdown, embedded in HTML; 6 of 10 snapshots
    assert "](figures/map_pft.png)" in text and "](figures/timeseries.png)" in text
    snaps = re.findall(r"\]\(figures/(snapshot_\d+)\.png\)", text)
    assert snaps == [f"snapshot_{i:05d}" for i in (0, 2, 4, 5, 7, 9)]
    _self_contained(html)
    assert html.count("data:image/png;base64,") == 3 + 6
    assert "## Warnings\n\nNone." in text


def test_warnings_for_lost_particles_caps_and_more():
    clean = _run_json()
    assert report_warnings(clean, {}) == []
    bad = _run_json(
        status="failed",
        reason="speed blow-up",
        failure={"step": 42, "time_s": 0.25, "reason": "speed 500 m/s"},
        particles={"total": 1000, "lost": 7},
        viscosity_capped_particle_steps=33,
        pressure_solver={"unconverged_steps": 2},
        collisions=6000,  # 0.06 per particle-step (1000 particles × 100 steps)
        interior_density_ratio={"drift": -0.08},
    )
    text = "\n".join(report_warnings(bad, {}))
    for needle in (
        "7 particles lost",
        "33 particle-steps",
        "2 steps",
        "speed 500 m/s",
        "'failed'",
        "collisions",
        "-8.0%",
    ):
        assert needle in text, needle
    assert len(report_warnings(bad, {})) == 7
    # collisions just under the limit and small drift are not flagged
    ok = _run_json(collisions=4999, interior_density_ratio={"drift": 0.049})
    assert report_warnings(ok, {}) == []
    # a broken mass balance in the time series is flagged
    ts = {"fluid": [10.0, 9.0], "deposited": [0.0, 0.0], "erodible": [0.0, 0.0], "lost": [0, 0]}
    assert any("not constant" in w for w in report_warnings(clean, ts))


def test_run_report_lists_warnings(tmp_path):
    run = fake_run(
        tmp_path / "run",
        particles={"total": 1000, "lost": 3},
        viscosity_capped_particle_steps=12,
    )
    text = write_report(run)[0].read_text()
    warnings = text.split("## Warnings")[1].split("##")[0]
    assert "3 particles lost" in warnings
    assert "viscosity cap" in warnings and "12 particle-steps" in warnings
    assert 'class="warn"' in (run / "report.html").read_text()


def test_failed_run_without_timeseries(tmp_path):
    run = tmp_path / "failed"
    run.mkdir()
    (run / "scenario.toml").write_text(SCENARIO)
    (run / "run.json").write_text(
        json.dumps(
            {
                "scenario": "fake-piles",
                "status": "failed",
                "reason": "particles left through the floor",
                "time_s": 0.1,
                "steps": 3,
                "failure": {"step": 3, "time_s": 0.1, "reason": "particles left through the floor"},
            }
        )
    )
    md, page = write_report(run)
    text = md.read_text()
    assert "Status: failed" in text
    assert "particles left through the floor" in text.split("## Warnings")[1]
    assert "timeseries.csv is missing" in text
    assert "particles left through the floor" in page.read_text()
    assert "<img" not in page.read_text()


def test_empty_directory_still_reports(tmp_path):
    md, page = write_report(tmp_path)
    assert "run.json is missing" in md.read_text()
    assert page.exists()


def test_comparison_of_two_variants(tmp_path):
    a = fake_run(tmp_path / "porous", passed=[0, 2, 20, 40], force_kn=8.0, deposited_x=[5.0])
    b = fake_run(
        tmp_path / "dense", passed=[0, 0, 3, 9], force_kn=20.0, deposited_x=[4.0, 6.0, 7.9, 9.0]
    )
    out = tmp_path / "cmp"
    md, page = write_comparison(out, {"porous": a, "dense": b}, title="fake-piles")
    assert (md, page) == (out / "report.md", out / "report.html")
    for name in ("gate_pile-line", "force_piles", "runout", "kinetic_energy"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000, name
    text = md.read_text()
    assert "fake-piles" in text
    rows = {r.split("|")[1].strip(): r for r in text.splitlines() if r.startswith("| ")}
    assert "porous" in rows and "dense" in rows
    # status | stop | runout | speed | passed | force kN | deposit count | deposit m³ (0.5³)
    cells = lambda r: [c.strip() for c in r.strip("|").split("|")]  # noqa: E731
    assert cells(rows["porous"]) == [
        "porous",
        "stopped",
        "1.5",
        "10.5",
        "7.5",
        "40",
        "8",
        "1",
        "0.125",
    ]
    assert cells(rows["dense"])[5:] == ["9", "20", "3", "0.375"]
    assert "](figures/gate_pile-line.png)" in text
    # flow pictures: both variants at three common snapshot times after t = 0
    pictures = text[text.index("## Flow pictures") :]
    for name in ("porous", "dense"):
        for t, i in (("0.15", 1), ("0.75", 5), ("1.35", 9)):
            assert f"![{name} at t = {t} s](../{name}/figures/snapshot_{i:05d}.png)" in pictures
    _self_contained(page.read_text())
    assert deposit_upstream(b) == (3, 0.375)


def test_comparison_with_missing_and_gateless_runs(tmp_path):
    a = fake_run(tmp_path / "a")  # no checkpoint: no deposit number
    out = tmp_path / "cmp"
    md, _ = write_comparison(out, {"a": a, "gone": tmp_path / "gone"})
    text = md.read_text()
    assert "gone: results directory" in text
    assert "deposit upstream" not in text
    assert (out / "figures" / "gate_pile-line.png").exists()


def test_report_of_a_real_run(tmp_path):
    from nadare.runner import run

    out = tmp_path / "db"
    run("dambreak-2d", out=out, quiet=True, progress=False, max_steps=5)
    md, page = write_report(out)
    text = md.read_text()
    assert "dambreak-2d" in text and "interrupted" in text
    assert "runout (max front position)" in text  # no front_s outside terrain runs
    assert "| initial | 800 | 0 | 0 | 0 |" in text
    assert "held" in text and "NOT held" not in text
    assert "](figures/timeseries.png)" in text
    _self_contained(page.read_text())
