"""The case study in closed loop (plant + two-stage controller with the supervisor), as section
5 shows it and beyond: phase 1 (0-4 s) holds the object with tips 1-2 while tips 3-4 come into
contact and slide to unit frictionless equilibrium; phase 2 hands the object over to tips 3-4."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hqp_dex.problems.exchange import run_exchange
from hqp_dex.sim.record import TIMING_CHANNELS

# the modules that read the exchange's shared runs (conftest.exchange_runs) run on one
# worker, so each run is simulated once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("exchange_runs")


@pytest.fixture(scope="module")
def run(exchange_runs):
    return exchange_runs["projection"]


def _phase1(run, exchange):
    return run["t"] < exchange.data.get("handover.start")


# ----------------------------------------------------------------- phase 1 (the paper's 4 s)


def test_the_object_is_held_within_2_mm_and_1_degree_in_phase_1(run, exchange):
    p1 = _phase1(run, exchange)
    pose, pose_d = run["object_pose"][p1], run["object_pose_desired"][p1]
    assert np.linalg.norm(pose[:, :2] - pose_d[:, :2], axis=1).max() < 2e-3
    assert np.abs(pose[:, 2] - pose_d[:, 2]).max() < math.radians(1.0)
    assert not run.summary["object_dropped"]


def test_holding_forces_settle_under_5_percent(run, exchange):
    """Tips 3-4 touching and sliding disturb the holding forces (the plan compensates with the
    measured forces); by the last second of phase 1 the errors have settled under 5 %."""
    t = run["t"]
    f, fd = run["force_normal"], run["force_desired"]
    window = (t >= 3.0) & _phase1(run, exchange)
    for i in exchange.holding:
        rel = np.abs(f[window, i] - fd[window, i]) / fd[window, i]
        assert rel.max() < 0.05, i
    # the plan balances the weight: the lower tip pushes harder
    k = np.flatnonzero(window)[-1]
    assert fd[k, 1] - fd[k, 0] > 5.0


@pytest.fixture(scope="module")
def main_task_run(exchange_runs):
    return exchange_runs["main-task"]


def test_main_task_alone_holds_still_with_settled_forces(main_task_run, exchange):
    """The two-stage controller with eq. (15) alone: over the 4 s the object stays within 2 mm
    and 1 deg, the holding forces settle under 5 % after 0.5 s except while tips 3-4 touch, tips
    3-4 reach contact and keep it."""
    r = main_task_run
    s = r.summary
    assert s["duration_s"] == pytest.approx(4.0)
    assert s["object_position_error_max_m"] < 2e-3
    assert s["object_orientation_error_max_rad"] < math.radians(1.0)
    assert s["contacts_lost"] == 0
    assert r["in_grasp"][-1].all() and r["in_contact"][-1].all()
    t, f, fd = r["t"], r["force_normal"], r["force_desired"]
    late = t >= 3.0
    for i in exchange.holding:
        assert (np.abs(f[late, i] - fd[late, i]) / fd[late, i]).max() < 0.05


def test_tips_3_and_4_reach_contact_and_keep_it(run):
    s = run.summary
    grasp, contact = run["in_grasp"], run["in_contact"]
    for tip in (3, 4):
        t_c = s["contacts_established_s"][str(tip)]
        assert t_c is not None and t_c < 2.0
        after = run["t"] >= t_c
        assert contact[after, tip - 1].all()  # in contact from then to the end of the run
    # no contact that was established is lost while its tip should press
    assert s["contacts_lost"] == 0
    assert not (grasp & ~contact & (run["force_desired"] > 1.0)).any()


def test_unit_frictionless_equilibrium_is_reached_by_the_end_of_phase_1(run, exchange):
    s = run.summary
    assert s["eps_f_final"] <= 1e-3 * s["eps_f_initial"]
    assert s["eps_m_final"] <= 1e-3 * s["eps_m_initial"]
    # with tips 1-2 still holding at the end of phase 1
    k = np.flatnonzero(_phase1(run, exchange))[-1]
    assert run["in_grasp"][k, :2].all() and run["in_contact"][k, :2].all()
    np.testing.assert_allclose(run["force_normal"][k, :2], run["force_desired"][k, :2], rtol=0.05)
    # tips 3-4 ended at the antipodal pair of the right lobe (normals on one line)
    u = run["eta_d"][k, 2:, 0]
    n3, n4 = (exchange.surface.normal([x]) for x in u)
    assert float(n3 @ n4) < -0.999


def test_constraints_and_manipulability_hold(run, exchange):
    s = run.summary
    w_bar = exchange.data.get("tasks.manipulability_threshold")
    assert min(s["manipulability_min"]) > w_bar
    assert s["joint_limit_margin_min_rad"] > -math.radians(2.0)
    assert s["finger_distance_min_m"] > exchange.data.get("tasks.collision_distance")


def test_first_stage_closure_errors_vanish(run):
    e = np.nan_to_num(run["e_o"][-1])
    assert np.abs(e).max() < 1e-6


# ----------------------------------------------------------------- phase 2 (beyond the paper)


def test_phase_2_ends_with_tips_3_and_4_alone_holding(run):
    assert run["in_grasp"][-1].tolist() == [False, False, True, True]
    assert run["in_contact"][-1].tolist() == [False, False, True, True]
    pose, pose_d = run["object_pose"][-1], run["object_pose_desired"][-1]
    assert np.linalg.norm(pose[:2] - pose_d[:2]) < 5e-3
    assert abs(pose[2] - pose_d[2]) < math.radians(3.0)
    assert run["phase"][-1] == "released"
    assert run.summary["duration_s"] == pytest.approx(6.5)


def test_outputs_of_the_tasks_and_the_supervisor(run):
    s = run.summary
    for key in (
        "eps_f_initial",
        "eps_f_final",
        "eps_m_initial",
        "eps_m_final",
        "manipulability_min",
        "joint_limit_margin_min_rad",
        "finger_distance_min_m",
        "task_events",
    ):
        assert key in s, key
    names = list(run["task_names"])
    assert names[:2] == ["eps_f", "eps_m"] and len(names) == 8
    n = run["t"].size
    assert run["task_rho"].shape == (n, 8) and run["task_in_stack"].shape == (n, 8)
    assert run["manipulability"].shape == (n, 4) and run["C_Sigma"].shape == (n,)
    np.testing.assert_array_equal(run["eps_f"], run["task_sigma"][:, 0])
    np.testing.assert_array_equal(run["eps_m"], run["task_sigma"][:, 1])
    assert run["sigma_P"].shape == (n, 2)
    assert run["event_t"].size == len(s["task_events"])
    assert list(run["event_kind"]) == [e["kind"] for e in s["task_events"]]
    kinds = {(e["task"], e["kind"]) for e in s["task_events"]}
    assert ("eps_f", "inserted") in kinds and ("released", "release") in kinds
    assert all("t" in e and "reason" in e for e in s["task_events"])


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
