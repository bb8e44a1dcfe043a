"""A run killed mid-way and resumed with --resume ends in the same state (single thread);
SIGTERM and Ctrl-C end a run cleanly ("interrupted", exit 143 / 130) with a final
checkpoint; after kill -9 the report says where the run stopped."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import final_state, run_json, table
from nadare.io.tables import read_table

SETTINGS = [
    "--set",
    "numerics.end_time_s=0.08",
    "--set",
    "output.checkpoint_interval_s=0.02",
    "--set",
    "output.snapshot_interval_s=0.02",
    "--set",
    "output.figures=false",
]


def nadare(*args):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-m", "nadare", *args, "--threads", "1", "-q"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """The same run, not interrupted."""
    out = tmp_path_factory.mktemp("whole")
    assert nadare("run", "dambreak-2d", "--out", str(out), *SETTINGS).wait(300) == 0
    return out


def start_and_wait_for_checkpoint(out):
    proc = nadare("run", "dambreak-2d", "--out", str(out), *SETTINGS)
    deadline = time.time() + 300
    while not (out / "checkpoint.h5").exists():
        assert proc.poll() is None and time.time() < deadline, "run ended before a checkpoint"
        time.sleep(0.02)
    return proc


def assert_same_final_state(a, b):
    ids_a, pos_a, vel_a, p_a, meta_a = final_state(a)
    ids_b, pos_b, vel_b, p_b, meta_b = final_state(b)
    assert meta_a["step"] == meta_b["step"]
    assert np.array_equal(ids_a, ids_b)
    np.testing.assert_allclose(pos_b, pos_a, atol=1e-10, rtol=0)
    np.testing.assert_allclose(vel_b, vel_a, atol=1e-10, rtol=0)
    # the resumed time series has each step exactly once
    steps = table(b)["step"]
    assert np.array_equal(steps, np.arange(steps.size))


def test_killed_run_resumes_to_same_state(tmp_path, whole):
    killed = tmp_path / "killed"
    proc = start_and_wait_for_checkpoint(killed)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert run_json(killed)["status"] == "running"  # killed: no final status was written
    steps_at_kill = table(killed)["step"].max()
    last_t = read_table(killed / "timeseries.csv")["t"][-1]

    # the report says the run ended without its status, and where it stopped
    rep = subprocess.run(
        [sys.executable, "-m", "nadare", "report", str(killed)], capture_output=True, text=True
    )
    assert rep.returncode == 0, rep.stderr
    text = (killed / "report.md").read_text()
    assert "ended unexpectedly" in text
    assert f"t = {last_t:.6g} s, step {int(steps_at_kill)}" in text
    assert "--resume" in text

    assert nadare("run", "--resume", str(killed)).wait(300) == 0
    assert run_json(killed)["status"] == "completed"
    assert final_state(killed)[4]["step"] > steps_at_kill
    assert_same_final_state(whole, killed)


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_ends_the_run_cleanly_and_it_resumes(tmp_path, whole, sig, code):
    out = tmp_path / "signalled"
    proc = start_and_wait_for_checkpoint(out)
    proc.send_signal(sig)
    assert proc.wait(60) == code
    info = run_json(out)
    assert info["status"] == "interrupted"
    assert f"interrupted by {signal.Signals(sig).name} at t = " in info["reason"]
    # the final checkpoint is where the run stopped, and run.json says so
    _, _, _, _, meta = final_state(out)
    assert meta["step"] == info["steps"] and meta["time"] == pytest.approx(info["time_s"])
    assert info["steps"] == table(out)["step"].max()
    if sig == signal.SIGTERM:  # one of the two is enough for the exact resume
        assert nadare("run", "--resume", str(out)).wait(300) == 0
        assert run_json(out)["status"] == "completed"
        assert_same_final_state(whole, out)
