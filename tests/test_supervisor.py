"""The three-layer supervisor of section 4 (eqs. 20-24) on a scenario that drives a joint
towards its limit: the task selected by eq. (22) is removed, the constraint holds, the task
returns when eq. (24) allows it, and the commanded velocities stay continuous."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import one_finger_gripper

from hqp_dex.constraints import JointLimits, WeightedCostSum
from hqp_dex.control.resolver import MainTask
from hqp_dex.control.supervisor import Supervisor, SupervisorConfig
from hqp_dex.robots import FingerSpec, GripperSpec, build_planar_grippers
from hqp_dex.tasks import JointPosition, TaskContext

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("supervisor")

LIMIT = math.radians(110)
JUMP_BOUND = 0.05  # [rad/s] largest commanded-velocity change between ticks at any event


def _run(mu: float = 20.0, T: float = 6.0):
    robot = one_finger_gripper(math.radians(150))
    # A drives joint 0 along a target that leaves the safe range and comes back; B holds joint 2
    A = JointPosition([0], [math.radians(90)], name="A", gain=2.0)
    B = JointPosition([2], [0.3], name="B", gain=2.0)
    cost = WeightedCostSum([JointLimits(-LIMIT, LIMIT, k_j=5.0, delta=2.0)], [1.0])
    cfg = SupervisorConfig(C_bar=3.9, C_under=1e-9, mu=mu, k_grad=0.5, period=0.002, min_dwell=0.05)
    sup = Supervisor([A, B], cost, cfg, robot)
    q = np.array([1.5, 0.1, 0.1, 0.1])
    dt = 0.002
    qs, qdots, ticks = [], [], []
    for k in range(round(T / dt)):
        t = k * dt
        A.desired[0] = math.radians(100 + 25 * math.sin(2 * math.pi * t / 4))
        robot.update(q)
        ctx = TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))
        tick = sup.step(t, ctx, MainTask(np.zeros((0, 4)), np.zeros(4)))
        ticks.append(tick)
        qdots.append(tick.qdot.copy())
        q = q + dt * tick.qdot
        qs.append(q.copy())
    return sup, np.array(qs), np.array(qdots), ticks


@pytest.fixture(scope="module")
def supervised():
    return _run()


def test_eq22_removes_the_task_in_conflict_with_the_constraint(supervised):
    sup, *_ = supervised
    removals = [e for e in sup.events if e.kind == "removed"]
    assert removals and all(e.task == "A" for e in removals)
    first = removals[0]
    assert "eq. (21)" in first.reason and first.C_predicted >= 3.9
    assert first.P["A"] < first.P["B"]  # eq. (22): A's null space leaves no room to grad C
    assert not any(e.task == "B" and e.kind == "removed" for e in sup.events)


def test_the_constraint_holds(supervised):
    _, qs, _, _ = supervised
    # the joint may overshoot the safe bound while A's term fades (time constant 1/mu)
    assert qs[:, 0].max() < LIMIT + math.radians(2.0)
    assert qs[:, 0].max() > LIMIT - math.radians(1.0)  # it was driven to the bound


def test_the_task_returns_when_eq24_allows_it(supervised):
    sup, _, _, ticks = supervised
    ins = [
        e for e in sup.events if e.task == "A" and e.kind == "inserted" and "eq. (24)" in e.reason
    ]
    rem = [e for e in sup.events if e.task == "A" and e.kind == "removed"]
    assert len(ins) >= 1 and ins[0].t > rem[0].t
    assert ins[0].C_predicted <= 1e-9
    # when it returns, its own goal is inside the safe range again
    k = round(ins[0].t / 0.002)
    assert math.radians(100 + 25 * math.sin(2 * math.pi * ins[0].t / 4)) <= LIMIT
    assert ticks[k + 1].in_stack[0]


def test_commanded_velocity_has_no_jump_at_the_events(supervised):
    sup, _, qdots, _ = supervised
    jumps = np.linalg.norm(np.diff(qdots, axis=0), axis=1)
    for e in sup.events:
        k = round(e.t / 0.002)
        window = jumps[max(k - 2, 0) : k + 3]
        assert window.max() < JUMP_BOUND, (e.task, e.kind, e.t, window.max())
    assert jumps.max() < JUMP_BOUND


def test_transition_gains_are_continuous(supervised):
    _, _, _, ticks = supervised
    rho = np.array([t.rho for t in ticks])
    assert np.abs(np.diff(rho, axis=0)).max() < 20.0 * 0.002 * 1.01  # |d rho/dt| <= mu
    assert rho.min() >= 0.0 and rho.max() <= 1.0


def test_supervisor_configuration_errors():
    with pytest.raises(ValueError, match="below C_bar"):
        SupervisorConfig(C_bar=1.0, C_under=2.0, mu=1.0, k_grad=0.0, period=0.01)
    with pytest.raises(ValueError, match="positive"):
        SupervisorConfig(C_bar=2.0, C_under=1.0, mu=0.0, k_grad=0.0, period=0.01)
    g = GripperSpec("g", (0.0, 0.0), 0.0, (0.8,), (1.0,), (FingerSpec("f1", (0.8,), (1.0,)),))
    robot = build_planar_grippers([g])
    cost = WeightedCostSum([JointLimits(-1.0, 1.0)], [1.0])
    cfg = SupervisorConfig(C_bar=2.0, C_under=1.0, mu=1.0, k_grad=0.0, period=0.01)
    twice = [JointPosition([0], [0.0], name="x"), JointPosition([1], [0.0], name="x")]
    with pytest.raises(ValueError, match="unique"):
        Supervisor(twice, cost, cfg, robot)
