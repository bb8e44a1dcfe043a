"""Every built-in scenario runs to its end, as a user runs it (nadare run NAME): a
built-in that fails is a defect of ours, not the user's (issue 15)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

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
