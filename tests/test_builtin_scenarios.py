"""Every built-in scenario runs to its end, as a user runs it (nadare run NAME): a
built-in that fails is a defect of ours, not the user's (issue 15)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from helpers import cheap_zoom_parent
from nadare.scenario.load import builtin_names

#: How each built-in is run to its end in the suite: None = elsewhere at its own end
#: time (the test named), or the shorter end time (s) used here for the expensive ones.
RUN_IN_SUITE: dict[str, tuple[float | None, str]] = {
    "dambreak-2d": (None, "test_dambreak.py: to its own end_time_s, against Martin & Moyce"),
    "dambreak-3d": (None, "test_dambreak.py::test_dambreak_3d_runs_to_its_end: own l0 and end"),
    "hydrostatic-2d": (None, "test_hydrostatic.py: to its own end_time_s"),
    "piles-42deg": (0.05, "here, the default job through the command line, three designs for "
                    "0.05 s; and test_regression.py: each design to 0.3 s, outputs compared"),
    "gully-terrain": (None, "test_regression.py: both variants at full resolution to 0.4 s, "
                      "status and outputs compared with the stored run"),
    "piles-42deg-zoom": (None, "here, test_the_zoom_runs_its_parent_then_its_designs: its "
                         "parent at l0 = 0.5 m to 2.2 s, then the three designs at 0.25 m "
                         "to 2.0 s, fed (the full study takes hours: docs/piles.md)"),
    "avakot-dam": (None, "not in the suite: it reads AvaFrame's avaKot directory (../shared, "
                   "not in a clone) and runs the real com1DFA (numpy < 2); "
                   "test_com1dfa_parent.py runs the same coupling end to end on a small "
                   "directory with a stand-in com1DFA, docs/avakot.md the real run"),
}  # fmt: skip


def test_every_builtin_is_run_to_its_end_somewhere():
    assert sorted(RUN_IN_SUITE) == builtin_names()


@pytest.mark.parametrize("name", [n for n, (t, _) in RUN_IN_SUITE.items() if t is not None])
def test_builtin_comparison_runs_to_its_end(tmp_path, name):
    end, _ = RUN_IN_SUITE[name]
    out = tmp_path / name
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    res = subprocess.run(
        [sys.executable, "-m", "nadare", "run", name, "--out", str(out), "-q"]
        + ["--set", f"numerics.end_time_s={end}", "--set", "output.figures=false"],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    listed = json.loads((out / "variants.json").read_text())["variants"]
    assert listed
    for variant in listed:
        info = json.loads((out / variant / "run.json").read_text())
        assert info["status"] == "completed", (variant, info["reason"])
        assert info["time_s"] == pytest.approx(end)
        assert info["warnings"] == []
    assert (out / "report.html").stat().st_size > 0


def test_the_zoom_runs_its_parent_then_its_designs(tmp_path):
    """piles-42deg-zoom as a user runs it, made cheap: the parent (its own parent_set, plus
    l0 = 0.5 m and 2.2 s) runs first beside the comparison, then the three designs on
    their window at 0.25 m to 2.0 s, each fed by the parent's flow (the front reaches the
    feed line at about 1.7 s)."""
    out = tmp_path / "zoom"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    res = subprocess.run(
        [sys.executable, "-m", "nadare", "run", "piles-42deg-zoom", "--out", str(out), "-q"]
        + ["--set", "numerics.end_time_s=2.0", "--set", "numerics.spacing_m=0.25"]
        + ["--set", "output.figures=false", "--set", cheap_zoom_parent()],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    (parent,) = tmp_path.glob("piles-42deg-parent-*")
    assert json.loads((parent / "run.json").read_text())["status"] == "completed"
    for variant in ("w0.50", "w0.75", "none"):
        info = json.loads((out / variant / "run.json").read_text())
        assert info["status"] == "completed", (variant, info["reason"])
        assert info["terrain"]["inflows"]["feed"]["entered_volume_m3"] > 0
        assert info["particles"]["lost"] == 0


def test_a_builtin_without_its_avalanche_directory_says_how_to_give_it(tmp_path, monkeypatch):
    from nadare.scenario.load import ScenarioError, load_scenario

    monkeypatch.chdir(tmp_path)  # no ../shared/terrain/avaKot from here
    with pytest.raises(ScenarioError, match=r"--set nest.parent_avaframe=PATH"):
        load_scenario("avakot-dam")
