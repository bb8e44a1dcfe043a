"""Gate counting with prescribed particle motions (geometry/gates.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nadare.geometry.gates import Gate, GateCounter, GateError

# gate along +y from (5, 0) to (5, 10): its right side (downstream) is +x
GATE = Gate("g", np.array([[5.0, 0.0], [5.0, 10.0]]))


def run(counter: GateCounter, ids, path, active=None):
    """Feed a trajectory path[t, i, :] step by step; returns counts after each step."""
    history = []
    active = np.ones(len(ids), bool) if active is None else active
    for k in range(1, path.shape[0]):
        counter.update(np.asarray(ids), path[k - 1], path[k], active)
        history.append(counter.counts())
    return history


def straight(start, end, steps):
    s = np.linspace(0.0, 1.0, steps + 1)[:, None, None]
    return np.asarray(start)[None] + s * (np.asarray(end) - np.asarray(start))[None]


def test_straight_crossings_count_once_each():
    ids = np.array([7, 10**15, 3, 2**40 + 5], dtype=np.int64)  # large, sparse ids
    start = np.array([[0.0, 1.0], [1.0, 5.0], [4.9, 9.9], [2.0, 0.1]])
    end = start + np.array([10.0, 0.0])
    c = GateCounter([GATE], particle_volume=0.25**3, dim=3)
    hist = run(c, ids, straight(start, end, 40))
    assert c.counts() == {"g": 4}
    assert c.volumes()["g"] == pytest.approx(4 * 0.25**3)
    assert np.array_equal(c.crossed_ids("g"), np.sort(ids))
    n = [h["g"] for h in hist]
    assert n[0] == 1 and np.all(np.diff(n) >= 0) and max(n) <= len(ids)


def test_back_and_forth_counts_once():
    x = 5.0 + 0.3 * np.sin(np.linspace(0, 12 * np.pi, 200))  # crosses many times each way
    path = np.stack([np.column_stack([x, np.full_like(x, 4.0)])], axis=1)
    c = GateCounter([GATE], 1.0, dim=3)
    hist = run(c, [1], path)
    assert c.counts()["g"] == 1
    assert max(h["g"] for h in hist) == 1


def test_passing_beside_the_ends_and_the_wrong_way_do_not_count():
    start = np.array([[0.0, -0.01], [0.0, 10.5], [9.0, 5.0], [0.0, 3.0]])
    end = np.array([[10.0, -0.01], [10.0, 10.5], [1.0, 5.0], [4.99, 3.0]])
    c = GateCounter([GATE], 1.0, dim=3)
    run(c, [0, 1, 2, 3], straight(start, end, 7))
    assert c.counts() == {"g": 0}
    # diagonal step whose segment passes just beyond the end: no; just inside: yes
    c2 = GateCounter([GATE], 1.0, dim=3)
    prev = np.array([[4.0, 10.2], [4.0, 9.8]])
    new = np.array([[6.0, 9.9], [6.0, 10.1]])
    c2.update(np.array([0, 1]), prev, new, np.ones(2, bool))
    assert np.array_equal(c2.crossed_ids("g"), [1])


def test_oblique_gate_orientation_and_inactive_particles():
    # gate from (0, 0) to (10, -10): its right (downstream) side is where x + y < 0
    gate = Gate("diag", np.array([[0.0, 0.0], [10.0, -10.0]]))
    c = GateCounter([gate, GATE], 1.0, dim=3)
    prev = np.array([[5.0, -4.0], [4.0, -5.0], [6.0, -4.0]])
    new = np.array([[4.0, -6.0], [5.0, -4.0], [5.0, -7.0]])
    active = np.array([True, True, False])
    c.update(np.array([10, 11, 12]), prev, new, active)
    assert c.counts() == {"diag": 1, "g": 0}
    assert np.array_equal(c.crossed_ids("diag"), [10])
    # the inactive particle does not count later when going back and forth again inactive
    c.update(np.array([12]), new[2:], prev[2:], np.array([False]))
    c.update(np.array([12]), prev[2:], new[2:], np.array([True]))
    assert c.counts()["diag"] == 2


def test_landing_on_the_line_counts_once():
    c = GateCounter([GATE], 1.0, dim=3)
    path = np.array([[[4.0, 2.0]], [[5.0, 2.0]], [[5.0, 2.0]], [[6.0, 2.0]]])
    hist = run(c, [4], path)
    assert [h["g"] for h in hist] == [1, 1, 1]


def test_positions_with_a_vertical_column_are_accepted():
    c = GateCounter([GATE], 1.0, dim=3)
    prev = np.array([[4.0, 1.0, 100.0]])
    new = np.array([[6.0, 1.0, 90.0]])
    c.update(np.array([0]), prev, new, np.array([True]))
    assert c.counts()["g"] == 1


def test_2d_gate_counts_on_increasing_x():
    gate = Gate.at_x("x3", 3.0)
    c = GateCounter([gate, Gate.at_x("x8", 8.0)], particle_volume=0.01, dim=2)
    rng = np.random.default_rng(1)
    n = 50
    x0 = rng.uniform(0.0, 2.9, n)
    vx = rng.uniform(-0.05, 0.3, n)
    ids = rng.choice(10**12, size=n, replace=False)
    counts = []
    x = x0.copy()
    for _ in range(60):
        new = x + vx + 0.2 * np.sin(x)  # wobbling, some go backwards
        c.update(ids, np.column_stack([x, np.zeros(n)]), np.column_stack([new, np.ones(n)]),
                 np.ones(n, bool))  # fmt: skip
        x = new
        counts.append(c.counts()["x3"])
    assert np.all(np.diff(counts) >= 0) and counts[-1] <= n
    # the ids counted are exactly those that were ever beyond x = 3 (they all started before)
    ever = np.zeros(n, bool)
    x = x0.copy()
    for _ in range(60):
        x = x + vx + 0.2 * np.sin(x)
        ever |= x >= 3.0
    assert 0 < ever.sum() < n
    assert np.array_equal(c.crossed_ids("x3"), np.sort(ids[ever]))
    assert c.volumes()["x3"] == pytest.approx(0.01 * ever.sum())
    # 1D inputs work too
    c1 = GateCounter([gate], 1.0, dim=2)
    c1.update(np.array([1, 2]), np.array([2.0, 2.0]), np.array([3.5, 2.5]), np.ones(2, bool))
    assert c1.counts() == {"x3": 1}


def test_state_round_trip_resumes_without_double_counting():
    c = GateCounter([GATE, Gate("h", np.array([[0.0, 3.0], [10.0, 3.0]]))], 0.5, dim=3)
    ids = np.array([2**50, 17, 99], dtype=np.int64)
    path = straight([[0.0, 1.0], [0.0, 2.0], [0.0, 9.0]], [[9.0, 1.0], [9.0, 2.0], [1.0, 9.0]], 9)
    run(c, ids, path[:7])
    text = json.dumps(c.state())
    back = GateCounter.from_state(json.loads(text))
    assert back.counts() == c.counts() == {"g": 2, "h": 0}
    assert np.array_equal(back.crossed_ids("g"), c.crossed_ids("g"))
    # resume: moving back and across again does not double count
    run(back, ids, path[::-1])
    run(back, ids, path)
    assert back.counts() == {"g": 2, "h": 0}
    assert back.volumes() == {"g": 1.0, "h": 0.0}
    assert back.dim == 3 and back.particle_volume == 0.5


def test_validation():
    with pytest.raises(GateError, match="gate 'z'.*coincide"):
        GateCounter([Gate("z", np.array([[1.0, 1.0], [1.0, 1.0]]))], 1.0, dim=3)
    with pytest.raises(GateError, match="gate 'v'.*vertical"):
        GateCounter([Gate("v", np.array([[1.0, 0.0], [2.0, 1.0]]))], 1.0, dim=2)
    with pytest.raises(GateError, match="unique"):
        GateCounter([GATE, GATE], 1.0, dim=3)
    with pytest.raises(GateError, match="gate 'bad'"):
        Gate("bad", np.zeros((3, 2)))
    with pytest.raises(GateError, match="particle_volume"):
        GateCounter([GATE], 0.0, dim=3)
    c = GateCounter([GATE], 1.0, dim=3)
    with pytest.raises(GateError, match="same length"):
        c.update(np.arange(3), np.zeros((2, 2)), np.zeros((2, 2)), np.ones(3, bool))
