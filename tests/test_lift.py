"""The second scenario, ``lift``: one planar gripper with three fingers lifts an ellipse by
10 cm and turns it by 45 deg while its frictionless third tip slides to the point below the
object's centre. Both controllers meet its success criteria; its task (defined in the
scenario, not the library) and its object motion are checked against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fd import central_diff

from hqp_dex.problems.lift import LiftScenario
from hqp_dex.problems.lift.controllers import build_tasks, trajectory
from hqp_dex.scenario import load_scenario, run_scenario
from hqp_dex.tasks import TaskContext

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("lift")


@pytest.fixture(scope="module")
def lift() -> LiftScenario:
    sc = load_scenario("lift")
    assert isinstance(sc, LiftScenario)
    return sc


@pytest.fixture(scope="module")
def lift_runs(lift):  # type: ignore[no-untyped-def]
    return {c: run_scenario(lift, controller=c, progress=False) for c in ("projection", "hqp")}


@pytest.mark.parametrize("controller", ["projection", "hqp"])
def test_both_controllers_lift_turn_and_slide(lift_runs, lift, controller):
    r = lift_runs[controller]
    s = r.summary
    assert s["success"], s["failures"]
    assert s["contacts_lost"] == 0 and not s["object_dropped"]
    # the object followed the lift and the turn, and tip 3 reached its target
    assert s["final_position_error_m"] < 3e-3
    assert math.degrees(s["rotation_final_rad"]) == pytest.approx(45.0, abs=1.0)
    assert abs(s["slide_error_final_rad"]) < math.radians(2.0)
    assert s["slide_reached_s"] is not None and s["slide_reached_s"] < 5.0
    # it started far from it: the contact point slid by about 28.6 deg of chart
    xi = r["eta_d"][:, 2, 0]
    joined = np.flatnonzero(r["in_grasp"][:, 2])[0]
    assert abs(math.degrees(xi[-1] - xi[joined])) > 25.0
    # the desired pose moved (a trajectory, not a held pose) and the plant followed it
    pose_d = r["object_pose_desired"]
    assert pose_d[-1, 1] - pose_d[0, 1] == pytest.approx(0.1, abs=1e-9)
    assert s["object_position_error_max_m"] < 1e-2
    assert s["reference_joint_limit_margin_min_rad"] > 0.0


def test_the_hqp_stage_meets_the_slide_faster_than_the_projection_law(lift_runs):
    """The slide task is met exactly by its level of the hierarchy; the law of eq. (17) as
    printed projects the task's pseudo-inverse step, which the grasp closure partly undoes
    while the object moves."""
    p, h = lift_runs["projection"].summary, lift_runs["hqp"].summary
    assert h["slide_reached_s"] < p["slide_reached_s"]
    assert abs(h["slide_error_final_rad"]) < 1e-3


def test_a_short_run_fails_with_reasons(lift):
    s = run_scenario(lift, controller="hqp", duration=0.5, progress=False).summary
    assert not s["success"]
    assert "tip 3 never joined the grasp" in s["failures"]
    assert any("ended before the motion" in f for f in s["failures"])


def test_the_object_motion_is_smooth_and_its_twist_is_the_pose_derivative(lift):
    traj = trajectory(lift)
    for t in np.linspace(0.0, 6.0, 25):
        _p, _R, v = traj(float(t))

        def pose(tt: np.ndarray) -> np.ndarray:
            pp, RR, _ = traj(float(tt[0]))
            return np.array([pp[0], pp[1], math.atan2(RR[1, 0], RR[0, 0])])

        d = central_diff(pose, np.array([t]), h=1e-6)[:, 0]
        np.testing.assert_allclose(v, d, atol=1e-6)
    assert np.allclose(traj(0.0)[2], 0.0) and np.allclose(traj(1e3)[2], 0.0)
    _x, y, phi = traj.final_pose()
    assert math.degrees(phi) == pytest.approx(45.0) and y == pytest.approx(0.25)


def test_the_slide_task_jacobian_matches_finite_differences(lift):
    sc = lift
    task = build_tasks(sc)[0]
    robot = sc.robot
    active = (0, 1, 2)

    def ctx_at(x: np.ndarray) -> TaskContext:
        q, eta = x[: robot.nq], sc.grasp.eta.copy()
        cols = TaskContext.build(
            robot, q, eta, sc.fingers, active, sc.object_position, sc.object_rotation
        ).eta_columns
        for i in active:
            eta[i, sc.fingers[i].varying] = x[cols[i]]
        robot.update(q)
        return TaskContext.build(
            robot, q, eta, sc.fingers, active, sc.object_position, sc.object_rotation
        )

    base = TaskContext.build(
        robot, sc.grasp.q, sc.grasp.eta, sc.fingers, active, sc.object_position, sc.object_rotation
    )
    x0 = np.zeros(base.n)
    x0[: robot.nq] = sc.grasp.q
    for i in active:
        x0[base.eta_columns[i]] = sc.grasp.eta[i, sc.fingers[i].varying]
    ctx = ctx_at(x0)
    assert task.applicable(ctx)
    v = task.compute(ctx)
    J_fd = central_diff(lambda x: task.compute(ctx_at(x)).sigma, x0)
    np.testing.assert_allclose(v.J, J_fd, atol=1e-7)
    # its error is wrapped: a target one turn away is the same target
    e = task.error(v)
    task.desired[0] += 2.0 * math.pi
    np.testing.assert_allclose(task.error(v), e, atol=1e-12)


def test_the_lift_file_is_validated(lift, repo_tmp):
    from hqp_dex.exceptions import ScenarioError
    from hqp_dex.problems.lift import LIFT_FILE

    bad = repo_tmp / "bad.toml"
    bad.write_text(LIFT_FILE.read_text().replace("finger = 3", "finger = 1"))
    with pytest.raises(ScenarioError, match=r"slide\.finger"):
        LiftScenario.load(bad)
    bad.write_text(LIFT_FILE.read_text().replace('end = "4.5 s"', 'end = "9 s"'))
    with pytest.raises(ScenarioError, match=r"motion\.end"):
        LiftScenario.load(bad)


def test_figures_of_a_run_are_written(lift, lift_runs, repo_tmp):
    """The lift's figures (the generic ones and its own) are drawn from a run's record."""
    paths = lift.figures(lift_runs["projection"], repo_tmp / "lift_figures")
    names = {p.name for p in paths}
    assert {"snapshots.png", "pose_errors.png", "force_errors.png", "lift.png"} <= names
    assert all(p.stat().st_size > 10_000 for p in paths)
