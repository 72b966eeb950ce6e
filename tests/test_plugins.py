"""A task and a limit defined here, outside the library, used by both resolvers of the first
stage (the paper's :class:`Supervisor` and the :class:`HQPStage`) through their protocols only:
no library edit, no registration.

- :class:`Posture` implements only :meth:`~hqp_dex.tasks.Task.compute`; the hierarchy reads
  the default :meth:`~hqp_dex.tasks.Task.rows`, the equality ``J q~_dot = K e``.
- :class:`UpperBound` keeps one joint below ``q_max``: its rows are a velocity damper (one
  bound), its cost form ``c = k (q_j - q_max)^2`` beyond ``q_max`` (``psi = q_j``).

On the one-finger gripper (4 joints), task ``reach`` asks joint 0 beyond ``q_max`` and task
``hold`` asks joint 2 for a reachable value."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import one_finger_gripper

from hqp_dex.constraints import CostValue, Limit, VelocityLimits
from hqp_dex.control.hqp_stage import HARD, HQPStage, HQPStageConfig
from hqp_dex.control.resolver import MainTask, ResolverTick
from hqp_dex.control.supervisor import Supervisor, SupervisorConfig
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Bounds, Inequality, LimitRows, TaskRows
from hqp_dex.tasks import Task, TaskContext, TaskValue

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("plugins")

DT = 0.002  # [s]
Q_MAX = 1.0  # [rad] the plug-in bound of joint 0
REACH = Q_MAX + 0.5  # beyond it
HOLD = 0.6  # joint 2's target, reachable
Q0 = np.array([0.5, 0.1, 0.1, 0.1])


class Posture(Task):
    """``sigma = q[joints]``; only ``compute`` is implemented."""

    equation = "posture (a plug-in of the tests)"

    def __init__(self, name: str, joints: list[int], desired: list[float], *, gain: float) -> None:
        super().__init__(name, len(joints), gain=gain, desired=np.asarray(desired, dtype=float))
        self.joints = np.asarray(joints, dtype=np.int64)

    def compute(self, ctx: TaskContext) -> TaskValue:
        J = np.zeros((self.dim, ctx.n))
        J[np.arange(self.dim), self.joints] = 1.0
        return TaskValue(ctx.q[self.joints].copy(), J)


class UpperBound(Limit):
    """``q_j <= q_max``: a damper in the hierarchy, ``k (q_j - q_max)^2`` beyond as a cost."""

    equation = "q_j <= q_max (a plug-in of the tests)"

    def __init__(self, joint: int, q_max: float, *, k: float = 50.0, gain: float = 0.5) -> None:
        super().__init__(f"upper_bound_{joint}")
        self.joint, self.q_max, self.k, self.gain = joint, q_max, k, gain

    def evaluate(self, robot: RobotModel, q: np.ndarray) -> CostValue:
        beyond = max(float(q[self.joint]) - self.q_max, 0.0)
        dpsi = np.zeros((1, q.shape[0]))
        dpsi[0, self.joint] = 1.0
        return CostValue(
            self.k * beyond**2, q[[self.joint]].copy(), dpsi, np.array([2.0 * self.k * beyond])
        )

    def rows(self, ctx: TaskContext, period: float) -> LimitRows:
        upper = self.gain * (self.q_max - float(ctx.q[self.joint])) / period
        bound = Bounds(
            np.array([self.joint], dtype=np.int64), np.array([-np.inf]), np.array([upper])
        )
        return LimitRows([bound], None, self.evaluate(ctx.robot, ctx.q).C)


class HardPosture(Posture):
    """A posture on the hard level of the hierarchy (above every other task)."""

    hard = True


class Floor(Task):
    """``q_j >= q_min`` as a hard inequality (the task's own :meth:`rows`)."""

    hard = True
    equation = "q_j >= q_min (a plug-in of the tests)"

    def __init__(self, name: str, joint: int, q_min: float, *, gain: float = 0.5) -> None:
        super().__init__(name, 1, desired=np.array([q_min]))
        self.joint, self.q_min, self.damper = joint, q_min, gain

    def compute(self, ctx: TaskContext) -> TaskValue:
        J = np.zeros((1, ctx.n))
        J[0, self.joint] = 1.0
        return TaskValue(ctx.q[[self.joint]].copy(), J)

    def rows(self, ctx: TaskContext, period: float) -> TaskRows:
        v = self.compute(ctx)
        lower = self.damper * (self.q_min - v.sigma) / period
        return TaskRows(float(v.sigma[0]), None, Inequality(v.J, lower, np.array([np.inf])))


def _ctx(robot: RobotModel, q: np.ndarray) -> TaskContext:
    robot.update(q)
    return TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))


def _drive(resolver, robot, seconds: float, q0: np.ndarray = Q0):  # type: ignore[no-untyped-def]
    """Step ``resolver`` (no main task) integrating ``q += T q_dot``; the configuration each
    tick saw ``(K, 4)``, the final one and the ticks."""
    q = q0.copy()
    seen, ticks = [], []
    for k in range(round(seconds / DT)):
        seen.append(q.copy())
        tick: ResolverTick = resolver.step(
            k * DT, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4))
        )
        ticks.append(tick)
        q = q + DT * tick.qdot
    return np.array(seen), q, ticks


def _tasks() -> list[Task]:
    return [Posture("reach", [0], [REACH], gain=2.0), Posture("hold", [2], [HOLD], gain=3.0)]


def _check_names(resolver, seen, ticks) -> dict[str, int]:  # type: ignore[no-untyped-def]
    """Each task's value is in the tick output at its name's index."""
    index = {t.name: k for k, t in enumerate(resolver.tasks)}
    assert list(index) == ["reach", "hold"]
    for tick, q in zip(ticks, seen, strict=True):
        assert tick.rho.shape == tick.in_stack.shape == (2,) and len(tick.sigma) == 2
        assert tick.sigma[index["reach"]][0] == pytest.approx(q[0], abs=1e-15)
        assert tick.sigma[index["hold"]][0] == pytest.approx(q[2], abs=1e-15)
    return index


# ------------------------------------------------------------------ the HQP stage


@pytest.fixture(scope="module")
def hqp_run():  # type: ignore[no-untyped-def]
    robot = one_finger_gripper()
    limits = [VelocityLimits(2.0, 2.0), UpperBound(0, Q_MAX)]
    stage = HQPStage(_tasks(), limits, HQPStageConfig(period=DT), robot, sizes=[robot.nq])
    return (stage, *_drive(stage, robot, 3.0))


def test_the_hqp_stage_holds_the_plugin_bound_exactly_and_meets_the_other_joint(hqp_run):
    stage, seen, q, ticks = hqp_run
    q_all = np.vstack([seen, q])
    assert q_all[:, 0].max() <= Q_MAX + 1e-9  # the damper row is exact on q += T q_dot
    assert q[0] > Q_MAX - 1e-3  # it was driven there
    assert abs(q[2] - HOLD) < 1e-3  # hold met meanwhile
    assert all(t.C == 0.0 for t in ticks)  # the cost is logged; never beyond the bound
    st = stage.statistics()
    assert st["failures"] == 0 and st["least_violation_ticks"] == 0
    assert st["levels"]["reach"]["unsatisfied"] > 0  # reach is traded, hold is not
    assert st["levels"]["hold"]["unsatisfied"] == 0


def test_the_hqp_stage_reports_the_plugin_task_by_name(hqp_run):
    stage, seen, _, ticks = hqp_run
    index = _check_names(stage, seen, ticks)
    last = ticks[-1]
    assert last.in_stack.all()
    assert last.rho[index["reach"]] > 0.999 and last.rho[index["hold"]] > 0.999
    assert [e.task for e in stage.events if e.kind == "inserted"] == ["reach", "hold"]


# ------------------------------------------------------------------ the paper's supervisor


@pytest.fixture(scope="module")
def supervised():  # type: ignore[no-untyped-def]
    robot = one_finger_gripper()
    cfg = SupervisorConfig(C_bar=1e-3, C_under=1e-9, mu=20.0, k_grad=0.5, period=DT)
    sup = Supervisor(_tasks(), [UpperBound(0, Q_MAX)], cfg, robot)
    return (sup, *_drive(sup, robot, 3.0))


def test_the_supervisor_uses_the_plugin_cost_form(supervised):
    sup, seen, q, ticks = supervised
    C = np.array([t.C for t in ticks])
    beyond = seen[:, 0] > Q_MAX
    assert beyond.any()  # the bound was passed (while reach faded out)
    assert np.all(C[beyond] > 0.0) and np.all(C[~beyond] == 0.0)
    np.testing.assert_allclose(C[beyond], 50.0 * (seen[beyond, 0] - Q_MAX) ** 2, rtol=1e-12)
    # eq. (21)-(22): the task in conflict with the cost's gradient is removed, not hold
    removed = [e for e in sup.events if e.kind == "removed"]
    assert [e.task for e in removed] == ["reach"] and "eq. (21)" in removed[0].reason
    assert removed[0].P["reach"] < removed[0].P["hold"]
    # the gradient brings joint 0 back to the bound, not to reach's target
    assert abs(q[0] - Q_MAX) < 5e-3 and abs(q[0] - REACH) > 0.4
    assert seen[:, 0].max() < Q_MAX + 0.05  # overshoot while reach fades (1/mu)
    assert abs(q[2] - HOLD) < 1e-3


def test_the_supervisor_reports_the_plugin_task_by_name(supervised):
    sup, seen, _, ticks = supervised
    index = _check_names(sup, seen, ticks)
    last = ticks[-1]
    assert not last.in_stack[index["reach"]] and last.in_stack[index["hold"]]
    assert last.rho[index["reach"]] < 1e-3 and last.rho[index["hold"]] > 0.999


# ------------------------------------------------------------------ the task's rows


def test_the_default_rows_are_the_equality_of_compute():
    robot = one_finger_gripper()
    rng = np.random.default_rng(20110301)
    q = rng.uniform(-1.0, 1.0, 4)
    task = Posture("p", [0, 2], [0.3, -0.2], gain=2.5)
    ctx = _ctx(robot, q)
    v = task.compute(ctx)
    r = task.rows(ctx, DT)
    assert r.inequality is None and r.equality is not None
    assert r.sigma == v.sigma[0] == q[0]
    np.testing.assert_array_equal(r.equality.A, v.J)
    np.testing.assert_allclose(r.equality.b, 2.5 * (np.array([0.3, -0.2]) - q[[0, 2]]))
    np.testing.assert_allclose(r.equality.b, task.gain * task.error(v))


def test_hard_plugin_tasks_join_the_hard_level():
    """A hard equality (pin joint 1) and a hard inequality (floor of joint 3) win over soft
    tasks that pull the other way; their rows are on the stage's hard level."""
    robot = one_finger_gripper()
    pin = HardPosture("pin", [1], [0.4], gain=5.0)
    floor = Floor("floor", 3, -0.2)
    pull = Posture("pull", [1], [-0.5], gain=5.0)
    sink = Posture("sink", [3], [-0.8], gain=5.0)
    stage = HQPStage(
        [pull, pin, sink, floor],
        [VelocityLimits(2.0, 2.0)],
        HQPStageConfig(period=DT),
        robot,
        sizes=[robot.nq],
    )
    seen, q, ticks = _drive(stage, robot, 1.5)
    q_all = np.vstack([seen, q])
    assert abs(q[1] - 0.4) < 1e-3
    assert q_all[:, 3].min() >= -0.2 - 1e-9 and q[3] < -0.2 + 1e-3
    # the hard tasks are in the stack at full activation from the first tick
    for tick in ticks:
        assert tick.in_stack.all() and tick.rho[1] == tick.rho[3] == 1.0
    hard = stage.last_solution.hierarchy[0]
    assert hard.name == HARD
    x = seen[-1]
    np.testing.assert_allclose(hard.A, [[0.0, 1.0, 0.0, 0.0]])
    np.testing.assert_allclose(hard.b, [5.0 * (0.4 - x[1])])
    rows = [k for k in range(hard.p) if np.array_equal(hard.C[k], [0.0, 0.0, 0.0, 1.0])]
    floor_rows = [k for k in rows if math.isinf(hard.upper[k]) and hard.lower[k] > -2.0]
    assert floor_rows, (hard.C, hard.lower, hard.upper)
    assert hard.lower[floor_rows[-1]] == pytest.approx(0.5 * (-0.2 - x[3]) / DT)
    # the soft ones keep their own levels, below
    assert [lv.name for lv in stage.last_solution.hierarchy[1:]] == ["pull", "sink"]
