"""The case study in closed loop (plant + two-stage controller), as section 5 shows it: the
object held still by tips 1-2 while tips 3-4 come into contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from problems.exchange import run_exchange
from sim.record import TIMING_CHANNELS


@pytest.fixture(scope="module")
def run(exchange):
    return run_exchange(exchange, progress=False)


def test_the_object_is_held_within_2_mm_and_1_degree(run):
    s = run.summary
    assert s["duration_s"] == pytest.approx(4.0)
    assert s["object_position_error_max_m"] < 2e-3
    assert s["object_orientation_error_max_rad"] < math.radians(1.0)
    assert not s["object_dropped"]


def test_holding_forces_settle_under_5_percent(run, exchange):
    t = run["t"]
    f, fd = run["force_normal"], run["force_desired"]
    late = t >= 0.5
    for i in exchange.holding:
        rel = np.abs(f[late, i] - fd[late, i]) / fd[late, i]
        assert rel.max() < 0.05, i
    # the plan balances the weight: the lower tip pushes harder
    assert fd[-1, 1] - fd[-1, 0] > 5.0


def test_tips_3_and_4_reach_contact_and_keep_it(run):
    s = run.summary
    for tip in ("3", "4"):
        assert s["contacts_established_s"][tip] is not None
        assert s["contacts_established_s"][tip] < 3.0
    grasp, contact = run["in_grasp"], run["in_contact"]
    assert grasp[-1].all()
    # no contact that was established is lost
    assert s["contacts_lost"] == 0
    assert not (grasp & ~contact).any()
    # tips 3-4 keep a small, non-zero force
    np.testing.assert_allclose(run["force_true"][-1, 2:], 0.5, rtol=0.05)


def test_first_stage_closure_errors_vanish(run):
    e = np.nan_to_num(run["e_o"][-1])
    assert np.abs(e).max() < 1e-6


def test_same_seed_gives_identical_runs_and_noise_follows_the_seed(exchange):
    sc = exchange
    sc.data.values["plant"]["sensor_noise"] = 0.05
    try:
        a = run_exchange(sc, duration=0.2, progress=False, seed=11)
        b = run_exchange(sc, duration=0.2, progress=False, seed=11)
        c = run_exchange(sc, duration=0.2, progress=False, seed=12)
    finally:
        sc.data.values["plant"]["sensor_noise"] = 0.0
    for name in a:
        if name in TIMING_CHANNELS:
            continue
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a["force_normal"], c["force_normal"])
