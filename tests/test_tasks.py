"""Secondary tasks (section 5.1) and constraint costs (eqs. 18-19, 33-35): every Jacobian and
gradient against finite differences of its function; the complete law of section 4.2 against
the independent eq. (17) of hqp_dex.hqp.laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fd import REL_TOL, central_diff, rel_err

from hqp_dex.constraints import FingerCollision, JointLimits, WeightedCostSum, finger_distances
from hqp_dex.control.redundancy import StackTerm, complete_law
from hqp_dex.exceptions import ModelError
from hqp_dex.hqp.laws import augmented_projection_law
from hqp_dex.tasks import (
    FrictionlessForceResidual,
    FrictionlessMomentResidual,
    JointPosition,
    Manipulability,
    PalmDistance,
    TaskContext,
    TaskValue,
)


def _grasp_ctx(exchange, qtilde=None):
    """A context of the case study with all four tips in the grasp, at ``q~`` (default: the
    scenario's all-contact configuration)."""
    sys_ = exchange.system
    st = exchange.grasp.copy()
    if qtilde is not None:
        st.q = np.asarray(qtilde[: sys_.nq], dtype=float).copy()
        sys_.set_passive(st, qtilde[sys_.nq :])
    robot = exchange.robot
    robot.update(st.q, hessians=True)
    return TaskContext.build(
        robot,
        st.q,
        st.eta,
        exchange.fingers,
        (0, 1, 2, 3),
        exchange.object_position,
        exchange.object_rotation,
    )


def _qtilde(exchange):
    st = exchange.grasp
    return np.concatenate([st.q, exchange.system.passive(st)])


def _check_task(exchange, task, qt):
    ctx = _grasp_ctx(exchange, qt)
    value = task.compute(ctx)
    assert value.J.shape == (task.dim, ctx.n)

    def sigma(x):
        return task.compute(_grasp_ctx(exchange, x)).sigma

    J_fd = central_diff(sigma, qt)
    assert rel_err(value.J, J_fd) <= REL_TOL
    return value


@pytest.mark.parametrize("cls", [FrictionlessForceResidual, FrictionlessMomentResidual])
def test_equilibrium_residual_jacobians(exchange, cls, rng):
    task = cls(exchange.surface, 4)
    qt = _qtilde(exchange)
    v = _check_task(exchange, task, qt)
    assert v.sigma[0] > 1e-4  # tips 3-4 are not antipodal yet
    # only the chart coordinates of the sliding tips (3-4) move the residuals
    ctx = _grasp_ctx(exchange)
    cols = np.flatnonzero(v.J[0])
    assert set(cols) <= {int(ctx.xi_columns(2)[0]), int(ctx.xi_columns(3)[0])}
    qt2 = qt + rng.normal(scale=0.02, size=qt.size)
    _check_task(exchange, task, qt2)


def test_equilibrium_residuals_apply_only_with_every_tip_settled(exchange):
    task = FrictionlessForceResidual(exchange.surface, 4)
    ctx = _grasp_ctx(exchange)
    assert task.applicable(ctx)
    robot = exchange.robot
    partial = TaskContext.build(
        robot, ctx.q, ctx.eta, exchange.fingers, (0, 1, 3), ctx.p_o, ctx.R_o
    )
    assert not task.applicable(partial)
    unsettled = TaskContext.build(
        robot, ctx.q, ctx.eta, exchange.fingers, (0, 1, 2, 3), ctx.p_o, ctx.R_o, settled=(0, 1, 2)
    )
    assert not task.applicable(unsettled)


def test_manipulability_jacobian_below_the_threshold(exchange, rng):
    qt = _qtilde(exchange)
    task = Manipulability("f1", threshold=5.0)  # above w at this posture: the task is active
    v = _check_task(exchange, task, qt)
    assert v.sigma[0] > 0
    # and zero above the threshold
    quiet = Manipulability("f1", threshold=1.0)
    assert quiet.compute(_grasp_ctx(exchange, qt)).sigma[0] == 0.0
    qt2 = qt.copy()
    qt2[:14] += rng.normal(scale=0.1, size=14)
    _check_task(exchange, task, qt2)


def test_palm_distance_jacobian_inside_the_surface(exchange):
    qt = _qtilde(exchange)
    task = PalmDistance("palm_right", (2.0, 1.5))
    v = _check_task(exchange, task, qt)
    assert v.sigma[0] > 0  # the palm is inside this larger S
    assert PalmDistance("palm_right", (0.3, 0.3)).compute(_grasp_ctx(exchange, qt)).sigma[0] == 0.0
    with pytest.raises(ValueError, match="positive"):
        PalmDistance("palm_right", (0.0, 1.0))


def test_joint_position_task(exchange):
    qt = _qtilde(exchange)
    task = JointPosition([0, 3], [0.1, 0.2])
    v = _check_task(exchange, task, qt)
    np.testing.assert_allclose(task.error(v), [0.1 - qt[0], 0.2 - qt[3]])


def test_joint_limit_cost_and_gradient(exchange, rng):
    robot = exchange.robot
    lim = math.radians(110)
    cost = JointLimits(-lim, lim, k_j=5.0, delta=2.0)
    q = rng.uniform(-2.2, 2.2, 14)
    robot.update(q)
    v = cost.evaluate(robot, q)
    c = lambda x: np.array([cost.evaluate(robot, x).C])  # noqa: E731
    np.testing.assert_allclose(v.gradient(), central_diff(c, q)[0], rtol=1e-6, atol=1e-8)
    # eq. (33): zero inside, k exp(delta d^2) - 1 beyond
    inside = np.zeros(14)
    assert cost.evaluate(robot, inside).C == 0.0
    q1 = inside.copy()
    q1[2] = lim + 0.1
    assert pytest.approx(5.0 * math.exp(2.0 * 0.01) - 1.0) == cost.evaluate(robot, q1).C
    np.testing.assert_allclose(cost.margins(q1)[2], -0.1)


def test_finger_collision_cost_and_parametrisation(exchange, rng):
    robot = exchange.robot
    frames = robot.finger_frames
    q = exchange.grasp.q
    robot.update(q)
    d = finger_distances(robot, frames)
    d_s = float(np.sort(d)[1]) + 0.01  # two couples closer than d_s
    cost = FingerCollision(frames, d_s=d_s, k=1.0)
    v = cost.evaluate(robot, q)
    close = d[d <= d_s]
    assert v.psi.size == close.size == 2
    assert pytest.approx(float(np.sum((d_s - close) / close**2))) == v.C

    def psi(x):
        robot.update(x)
        dd = finger_distances(robot, frames)
        return dd[d <= d_s]

    assert rel_err(v.dpsi_dq, central_diff(psi, q)) <= REL_TOL
    # eq. (18): the fictitious motion realises grad_psi C in the space of the distances
    np.testing.assert_allclose(v.dpsi_dq @ v.gradient(), v.grad_psi, rtol=1e-9)
    dC = (close - 2 * d_s) / close**3
    np.testing.assert_allclose(v.grad_psi, dC)
    robot.update(q)
    assert FingerCollision(frames, d_s=0.01).evaluate(robot, q).C == 0.0


def test_weighted_cost_sum_is_eq_19(exchange):
    robot = exchange.robot
    q = exchange.grasp.q.copy()
    q[0] = math.radians(115)
    jl = JointLimits(-math.radians(110), math.radians(110))
    ca = FingerCollision(robot.finger_frames, d_s=1.0)
    total = WeightedCostSum([jl, ca], [2.0, 0.5])
    robot.update(q)
    C, g = total.value_and_gradient(robot, q)
    robot.update(q)
    assert pytest.approx(2.0 * jl.evaluate(robot, q).C + 0.5 * ca.evaluate(robot, q).C) == C
    np.testing.assert_allclose(
        g, 2.0 * jl.evaluate(robot, q).gradient() + 0.5 * ca.evaluate(robot, q).gradient()
    )
    with pytest.raises(ModelError, match=r"one weight per limit \(1\) but got 2"):
        WeightedCostSum([jl], [1.0, 2.0])
    # default weights: each limit's own; limits without a cost form are left out
    from hqp_dex.constraints import VelocityLimits

    jl2 = JointLimits(-math.radians(110), math.radians(110), weight=2.0)
    own = WeightedCostSum([VelocityLimits(), jl2, ca])
    assert own.costs == (jl2, ca) and list(own.weights) == [2.0, 1.0]
    with pytest.raises(ModelError, match="weight should be finite and > 0"):
        JointLimits(-1.0, 1.0, weight=0.0)


class _Fixed(JointPosition):
    """A task with given (J, v) for the law comparison."""

    def __init__(self, J, v, name):
        super().__init__([0], [0.0], name=name)
        self._J, self._v = J, v
        self.dim = J.shape[0]
        self.desired = v.copy()

    def compute(self, ctx):
        return TaskValue(np.zeros(self.dim), self._J)


def test_complete_law_is_eq_17_with_unit_gains_and_no_constraint(rng):
    """With rho = 1, k_grad = 0 and no weighting, the complete law equals eq. (17) as written
    independently in hqp_dex.hqp.laws."""
    for _ in range(20):
        n = 12
        J0 = rng.normal(size=(4, n))
        v0 = rng.normal(size=4)
        tasks = [(rng.normal(size=(rng.integers(1, 4), n)), None) for _ in range(3)]
        tasks = [(J, rng.normal(size=J.shape[0])) for J, _ in tasks]
        main = np.linalg.pinv(J0) @ v0
        terms = [
            StackTerm(_Fixed(J, v, f"t{k}"), TaskValue(np.zeros(J.shape[0]), J), 1.0, True)
            for k, (J, v) in enumerate(tasks)
        ]
        qdot, contrib, N_last = complete_law(J0, main, terms, np.zeros(n), 0.0)
        ref = augmented_projection_law([(J0, v0), *tasks], n)
        np.testing.assert_allclose(qdot, ref, atol=1e-10)
        JA = np.vstack([J0] + [J for J, _ in tasks])
        np.testing.assert_allclose(JA @ N_last, 0.0, atol=1e-9)
        # the constraint term lives in the last null space: it disturbs no task
        g = rng.normal(size=n)
        qdot_g, _, _ = complete_law(J0, main, terms, g, 0.7)
        np.testing.assert_allclose(JA @ (qdot_g - qdot), 0.0, atol=1e-9)
        # a fading task (rho < 1) scales its own term only
        half = [
            StackTerm(t.task, t.value, 0.5 if k == 1 else 1.0, True) for k, t in enumerate(terms)
        ]
        _, contrib_h, _ = complete_law(J0, main, half, np.zeros(n), 0.0)
        np.testing.assert_allclose(contrib_h[1], 0.5 * contrib[1], atol=1e-12)


def test_projections_on_vectors_are_the_projector_matrices(rng):
    """``project`` and ``weighted_pinv_apply`` equal ``null_projector(J) @ v`` and
    ``weighted_pinv(J) @ x`` in each branch: one row, full row rank (Cholesky), rank
    deficient (SVD), a zero row, an empty ``J``; weighted and unweighted."""
    from hqp_dex.control.redundancy import (
        null_projector,
        project,
        weighted_pinv,
        weighted_pinv_apply,
    )

    n = 9
    w = rng.uniform(0.1, 10.0, n)
    full = rng.normal(size=(4, n))
    deficient = np.vstack([full[:2], full[0] + 2.0 * full[1]])
    cases = [rng.normal(size=(1, n)), full, deficient, np.zeros((1, n)), np.zeros((0, n))]
    for J in cases:
        for w_inv in (None, w):
            v, x = rng.normal(size=n), rng.normal(size=J.shape[0])
            np.testing.assert_allclose(
                project(J, v, w_inv), null_projector(J, n, w_inv) @ v, rtol=0, atol=1e-12
            )
            np.testing.assert_allclose(
                weighted_pinv_apply(J, x, w_inv), weighted_pinv(J, w_inv) @ x, rtol=0, atol=1e-12
            )
