"""A run killed mid-way and resumed with --resume ends in the same state (single thread)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np

from helpers import final_state, run_json, table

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


def test_killed_run_resumes_to_same_state(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert nadare("run", "dambreak-2d", "--out", str(whole), *SETTINGS).wait(300) == 0

    proc = nadare("run", "dambreak-2d", "--out", str(killed), *SETTINGS)
    deadline = time.time() + 300
    while not (killed / "checkpoint.h5").exists():
        assert proc.poll() is None and time.time() < deadline, "run ended before a checkpoint"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert run_json(killed)["status"] == "running"  # killed: no final status was written
    steps_at_kill = table(killed)["step"].max()

    assert nadare("run", "--resume", str(killed)).wait(300) == 0
    assert run_json(killed)["status"] == "completed"

    ids_a, pos_a, vel_a, p_a, meta_a = final_state(whole)
    ids_b, pos_b, vel_b, p_b, meta_b = final_state(killed)
    assert meta_a["step"] == meta_b["step"] > steps_at_kill
    assert np.array_equal(ids_a, ids_b)
    np.testing.assert_allclose(pos_b, pos_a, atol=1e-10, rtol=0)
    np.testing.assert_allclose(vel_b, vel_a, atol=1e-10, rtol=0)
    # the resumed time series has each step exactly once
    steps = table(killed)["step"]
    assert np.array_equal(steps, np.arange(steps.size))
