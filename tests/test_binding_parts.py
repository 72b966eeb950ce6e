"""The parts the stress variants need when constraints bind: per-joint safe ranges (eq. 33),
the rate bound of a task's inequality rows and a task's level damping in the HQP stage, and
the inertial feedforward of the second stage."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from conftest import one_finger_gripper
from fd import central_diff

from hqp_dex.constraints import JointLimits, Limit, VelocityLimits
from hqp_dex.control import ForcePositionGains
from hqp_dex.control.force_position import ParallelForcePosition
from hqp_dex.control.hqp_stage import HQPStage, HQPStageConfig
from hqp_dex.control.resolver import MainTask
from hqp_dex.exceptions import ModelError
from hqp_dex.rows import Inequality, LimitRows
from hqp_dex.tasks import JointPosition, TaskContext

DT = 0.002

# ----------------------------------------------------------------- per-joint safe ranges


def test_per_joint_ranges_are_each_joints_own_eq_33(rng):
    lo = np.array([-1.0, -0.5, -2.0, -0.1])
    hi = np.array([1.0, 0.2, 0.3, 0.1])
    lim = JointLimits(lo, hi)
    q = np.array([1.2, -0.7, 0.0, 0.15])  # beyond, beyond, inside, beyond
    c, dc = lim.terms(q)
    for j in range(4):  # each joint against the scalar limit of its own range
        cj, dcj = JointLimits(lo[j], hi[j]).terms(q[j : j + 1])
        assert c[j] == cj[0] and dc[j] == dcj[0]
    assert c[2] == 0.0 and np.all(c[[0, 1, 3]] > 0)
    v = lim.evaluate(None, q)  # type: ignore[arg-type]
    grad = central_diff(lambda x: np.array([lim.evaluate(None, x).C]), q)[0]  # type: ignore[arg-type]
    np.testing.assert_allclose(v.gradient(), grad, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(lim.margins(q), np.minimum(q - lo, hi - q))


def test_per_joint_ranges_bound_each_joints_velocity():
    robot = one_finger_gripper(math.radians(150))
    lo, hi = np.full(4, -1.0), np.array([1.0, 1.0, 0.3, 1.0])
    lim = JointLimits(lo, hi, damper_gain=0.5)
    q = np.array([0.1, 0.2, 0.29, 0.0])
    robot.update(q)
    ctx = TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))
    (bd,) = lim.rows(ctx, DT).bounds
    np.testing.assert_allclose(bd.upper, 0.5 * (hi - q) / DT)
    np.testing.assert_allclose(bd.lower, 0.5 * (lo - q) / DT)


@pytest.mark.parametrize(
    ("lower", "upper", "joints", "match"),
    [
        (np.zeros(3), np.ones(2), [0, 1, 2], "one value per joint"),
        (np.zeros((2, 2)), np.ones((2, 2)), None, "one value per joint"),
        (1.0, 0.5, None, "lower < upper"),
        (np.array([0.0, math.nan]), np.ones(2), None, "finite lower < upper"),
    ],
)
def test_bad_per_joint_ranges_are_errors(lower, upper, joints, match):
    with pytest.raises(ModelError, match=match):
        JointLimits(lower, upper, joints=joints)


# ----------------------------------------------------------------- rate-bounded inequalities


def _reference_bounded_lower(max_rate, C, lower, P, y_acc, s):
    """The rate-bounded bounds written from their definition: the least-norm ``du`` in the
    range of ``P`` with ``C du = need`` on the rows that ask more than is done (lstsq)."""
    done = C @ y_acc
    need = lower - done
    ask = need > 0
    out = lower.copy()
    if not ask.any():
        return out
    R = C[ask] @ P
    du = np.linalg.lstsq(R, need[ask], rcond=None)[0]
    alpha = 1.0 / math.sqrt(1.0 + (np.linalg.norm(s * du) / max_rate) ** 2)
    out[ask] = done[ask] + alpha * need[ask]
    return out


@pytest.mark.parametrize("seed", range(5))
def test_inequality_bounds_are_rate_bounded_like_equality_targets(seed):
    rng = np.random.default_rng(seed)
    n = 7
    J = rng.standard_normal((3, n))  # the levels above
    P = np.eye(n) - np.linalg.pinv(J) @ J
    C = rng.standard_normal((3, n))
    y_acc = rng.standard_normal(n)
    s = rng.uniform(0.5, 2.0, n)
    lower = C @ y_acc + np.array([5.0, -1.0, 3.0])  # rows 0 and 2 ask more, row 1 is met
    lower[1] = -np.inf if seed % 2 else lower[1]
    got = HQPStage._bounded_lower(0.3, C, lower, P, y_acc, s)
    np.testing.assert_allclose(got, _reference_bounded_lower(0.3, C, lower, P, y_acc, s))
    assert got[1] == lower[1]  # not asked: unchanged
    assert np.all(got[[0, 2]] < lower[[0, 2]])  # relaxed towards what is done


def test_an_inequality_dependent_on_the_levels_above_keeps_what_they_do():
    n = 4
    J = np.eye(n)[:2]
    P = np.eye(n) - J.T @ J
    C = np.array([[1.0, -2.0, 0.0, 0.0]])  # in the row space of J: no free direction
    y_acc = np.array([0.3, 0.1, 0.0, 0.0])
    got = HQPStage._bounded_lower(1.0, C, np.array([5.0]), P, y_acc, np.ones(n))
    assert got[0] == pytest.approx(float(C[0] @ y_acc))


# ----------------------------------------------------------------- a task's level damping


def test_a_tasks_damping_is_its_levels():
    robot = one_finger_gripper(math.radians(150))
    A = JointPosition([0], [0.5], name="A", gain=2.0)
    B = JointPosition([0, 1], [1.0, 0.2], name="B", gain=2.0)
    B.damping = 0.3
    stage = HQPStage(
        [A, B],
        [VelocityLimits(2.0, 2.0), JointLimits(-2.0, 2.0)],
        HQPStageConfig(period=DT),
        robot,
        sizes=[robot.nq],
    )
    q = np.array([0.1, 0.1, 0.1, 0.1])
    robot.update(q)
    ctx = TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))
    stage.step(1.0, ctx, MainTask(np.zeros((0, 4)), np.zeros(4)))  # transitions done
    tick = stage.step(5.0, ctx, MainTask(np.zeros((0, 4)), np.zeros(4)))
    sol = stage.last_solution
    assert sol is not None
    damping = {lv.name: lv.damping for lv in sol.hierarchy}
    assert damping["B"] == 0.3 and damping["A"] is None
    # joint 1 (free of A): the damped least squares 2 e / (1 + lambda^2) of B's row
    e = 2.0 * (0.2 - 0.1)
    assert tick.qdot[1] == pytest.approx(e / (1.0 + 0.3**2), rel=1e-6)
    assert tick.qdot[0] == pytest.approx(2.0 * (0.5 - 0.1), rel=1e-9)  # A, above, exact


# ----------------------------------------------------------------- inertial feedforward


def test_acceleration_feedforward_adds_the_inertial_torques(exchange, rng):
    robot = exchange.robot
    pfp = ParallelForcePosition(robot, robot.finger_frames, ForcePositionGains())
    q = exchange.initial.q + 0.05 * rng.standard_normal(robot.nq)
    q_dot = 0.1 * rng.standard_normal(robot.nq)
    a = rng.standard_normal(robot.nq)
    args = (q, q_dot, q + 0.01, np.zeros(4), np.zeros(4), np.zeros((4, 2)), np.zeros(4, bool))
    tau0 = pfp.torques(*args, DT)
    tau1 = pfp.torques(*args, DT, q_ddot_d=a)
    # M(q) a by an independent formulation: inverse dynamics at zero velocity minus gravity
    data = robot.model.createData()
    Ma = pin.rnea(robot.model, data, q, np.zeros(robot.nq), a) - pin.rnea(
        robot.model, data, q, np.zeros(robot.nq), np.zeros(robot.nq)
    )
    np.testing.assert_allclose(tau1 - tau0, Ma, rtol=1e-10, atol=1e-10)


# ----------------------------------------------------------------- rows that appear binding


class _Cap(Limit):
    """From when ``on`` is set, the row ``q_dot_0 <= 0.2``: a limit that appears where it
    binds (the command was ~1 rad/s)."""

    def __init__(self, keys: tuple[str, ...] | None) -> None:
        super().__init__("cap")
        self.on = False
        self.keys = keys

    def rows(self, ctx: TaskContext, period: float) -> LimitRows:
        if not self.on:
            return LimitRows()
        C = np.zeros((1, ctx.n))
        C[0, 0] = 1.0
        return LimitRows([], Inequality(C, np.array([-np.inf]), np.array([0.2]), self.keys))


def _cap_run(
    keys: tuple[str, ...] | None, off_again: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    robot = one_finger_gripper(math.radians(150))
    A = JointPosition([0], [1.5], name="A", gain=1.0)
    cap = _Cap(keys)
    stage = HQPStage(
        [A],
        [VelocityLimits(2.0, 2.0), JointLimits(-2.5, 2.5), cap],
        HQPStageConfig(period=DT, row_entry_time=0.05),
        robot,
        sizes=[robot.nq],
    )
    q = np.zeros(4)
    ts, qd = [], []
    for k in range(500):
        t = k * DT
        # on from tick 100; with off_again, off from 200 to 300 and on again
        cap.on = k >= 100 and not (off_again and 200 <= k < 300)
        robot.update(q)
        ctx = TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))
        tick = stage.step(t, ctx, MainTask(np.zeros((0, 4)), np.zeros(4)))
        q = q + DT * tick.qdot
        ts.append(t)
        qd.append(tick.qdot[0])
    return np.array(ts), np.array(qd)


def test_a_row_that_appears_binding_is_eased_in_without_a_step():
    t, raw = _cap_run(None)
    jump_raw = np.abs(np.diff(raw))[99]
    assert raw[99] > 0.8 and jump_raw > 0.6  # without keys: the step the row asks at once
    t, eased = _cap_run(("cap",))
    np.testing.assert_array_equal(eased[:100], raw[:100])  # identical before it appears
    steps = np.abs(np.diff(eased[95:]))
    assert steps.max() <= 0.05  # the same row, eased in over row_entry_time = 50 ms
    # the hard row holds once the entry is over (taken whole after ln(1000) time constants)
    over = t >= 0.2 + 0.05 * math.log(1000.0) + DT
    assert over.sum() > 10 and np.all(eased[over] <= 0.2 + 1e-9)


def test_a_row_that_leaves_and_comes_back_is_eased_in_again():
    _, eased = _cap_run(("cap",), off_again=True)
    # off from tick 200 to 300: the command climbs back, and at 300 the row eases in again
    assert eased[299] > 0.5
    assert np.abs(np.diff(eased[295:400])).max() <= 0.05
    assert np.all(eased[300 + 175 :] <= 0.2 + 1e-9)
