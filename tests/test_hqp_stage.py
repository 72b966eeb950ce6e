"""The HQP first stage (hqp_dex.control.hqp_stage): hard rows against finite differences, a
joint driven to its limit held exactly without a supervisor, continuous transitions against
the rho baseline, the least-violation tick and the solver failure handled, and the whole
exchange against the projection controller on the same plant and seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import one_finger_gripper
from fd import central_diff

from hqp_dex.constraints import ChartDomains, JointLimits, VelocityLimits
from hqp_dex.control.hqp_stage import HQPStage, HQPStageConfig
from hqp_dex.control.resolver import MainTask
from hqp_dex.exceptions import ModelError, ScenarioError, SolverError
from hqp_dex.hqp import HierarchicalSolver, Level
from hqp_dex.problems.exchange import build_controller, build_cost, build_plant
from hqp_dex.tasks import JointPosition, TaskContext

# the modules that read the exchange's shared runs (conftest.exchange_runs) run on one
# worker, so each run is simulated once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("exchange_runs")

LIMIT = math.radians(110)
DT = 0.002


def _gripper():  # type: ignore[no-untyped-def]
    return one_finger_gripper(math.radians(150))


class _Switched(JointPosition):
    """A posture task that applies only while ``on`` is set (enters and leaves the stack)."""

    on = False

    def applicable(self, ctx: TaskContext) -> bool:
        return self.on


def _ctx(robot, q):
    robot.update(q)
    return TaskContext.build(robot, q, np.zeros((1, 2)), (), (), np.zeros(2), np.eye(2))


def _stage(
    tasks,
    robot,
    *,
    limit_gain=0.5,
    joint_velocity_limit=2.0,
    passive_velocity_limit=2.0,
    domain_margin=1e-3,
    **kw,
):
    """The stage over the tasks with the limits of the exchange's kinds: velocity bounds, the
    +-110 deg range, chart domains."""
    limits = [
        VelocityLimits(joint_velocity_limit, passive_velocity_limit),
        JointLimits(-LIMIT, LIMIT, k_j=5.0, delta=2.0, damper_gain=limit_gain),
        ChartDomains(damper_gain=limit_gain, margin=domain_margin),
    ]
    cfg = HQPStageConfig(period=DT, **kw)
    return HQPStage(tasks, limits, cfg, robot, sizes=[robot.nq])


# ----------------------------------------------------------------- a joint driven to its limit


def test_a_joint_driven_beyond_its_limit_stops_exactly_there_and_the_other_task_holds():
    robot = _gripper()
    A = JointPosition([0], [math.radians(90)], name="A", gain=2.0)
    B = JointPosition([2], [0.3], name="B", gain=2.0)
    stage = _stage([A, B], robot, limit_gain=0.5)
    q = np.array([1.5, 0.1, 0.1, 0.1])
    qs = []
    for k in range(round(4.0 / DT)):
        t = k * DT
        A.desired[0] = math.radians(100 + 25 * math.sin(2 * math.pi * t / 4))
        tick = stage.step(t, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
        q = q + DT * tick.qdot
        qs.append(q.copy())
    qs = np.array(qs)
    # the hard row is exact on the integrated references (no supervisor, no overshoot)
    assert qs[:, 0].max() <= LIMIT + 1e-9
    assert qs[:, 0].max() > LIMIT - 1e-3  # it was driven there
    assert abs(qs[-1, 2] - 0.3) < 1e-3  # B (independent joint) is met meanwhile
    assert not [e for e in stage.events if e.kind == "removed"]
    st = stage.statistics()
    assert st["levels"]["A"]["unsatisfied"] > 0 and st["levels"]["B"]["unsatisfied"] < 1200
    assert st["failures"] == 0 and st["least_violation_ticks"] == 0


# ----------------------------------------------------------------- transitions


def _switch_run(transition: str) -> tuple[float, float, HQPStage]:
    """A moves joint 0; C (higher priority, holds joint 0 where it is) enters at 0.5 s.
    Returns the largest velocity jump at the entry, the largest elsewhere, and the stage."""
    robot = _gripper()
    A = JointPosition([0], [1.2], name="A", gain=2.0)
    C = _Switched([0], [0.0], name="C", gain=5.0)
    stage = _stage([C, A], robot, transition=transition, mu=20.0)
    q = np.array([0.2, 0.1, 0.1, 0.1])
    prev = None
    at_switch, elsewhere = 0.0, 0.0
    for k in range(round(1.0 / DT)):
        t = k * DT
        if k == 250:
            C.on = True
            C.desired[0] = q[0]
        tick = stage.step(t, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
        if prev is not None:
            jump = float(np.linalg.norm(tick.qdot - prev))
            if k in (250, 251):
                at_switch = max(at_switch, jump)
            else:
                elsewhere = max(elsewhere, jump)
        prev = tick.qdot.copy()
        q = q + DT * tick.qdot
    return at_switch, elsewhere, stage


def test_intermediate_values_keep_qdot_continuous_where_rho_blending_jumps():
    jump_iv, other_iv, stage = _switch_run("intermediate")
    jump_rho, _, _ = _switch_run("rho")
    # before the entry joint 0 moves at about K_A (1.2 - q0) ~ 2 rad/s
    assert jump_rho > 0.5  # rho(tau) = 0: C's row asks joint 0 to stop at once
    assert jump_iv < 0.05 * jump_rho
    assert jump_iv <= other_iv + 1e-3  # no larger than the ordinary tick-to-tick change
    ev = [e for e in stage.events if e.task == "C"]
    assert ev and ev[0].kind == "inserted" and math.isclose(ev[0].t, 0.5)
    assert stage.statistics()["transition_ticks"] > 0


def test_strict_priority_holds_during_a_transition():
    """While C fades in, the level above it (the hard joint limit) is never traded."""
    robot = _gripper()
    A = JointPosition([0], [3.0], name="A", gain=5.0)  # beyond the limit
    C = _Switched([1], [0.0], name="C", gain=5.0)
    stage = _stage([C, A], robot, mu=5.0)
    q = np.array([1.8, 0.5, 0.1, 0.1])
    for k in range(300):
        if k == 50:
            C.on = True
        tick = stage.step(k * DT, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
        q = q + DT * tick.qdot
        assert q[0] <= LIMIT + 1e-9


# ----------------------------------------------------------------- failures


def test_an_unsatisfiable_hard_level_gives_the_least_violation_command_and_is_logged():
    robot = _gripper()
    A = JointPosition([2], [0.3], name="A", gain=2.0)
    # joint 0 is 0.3 rad beyond the limit and may move at 0.01 rad/s only: the limit row
    # (back within one tick) and the velocity row conflict
    stage = _stage([A], robot, joint_velocity_limit=0.01, limit_gain=1.0)
    q = np.array([LIMIT + 0.3, 0.1, 0.1, 0.1])
    ticks = []
    for k in range(5):
        tick = stage.step(k * DT, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
        ticks.append(tick)
        q = q + DT * tick.qdot
    assert all(np.all(np.isfinite(tk.qdot)) for tk in ticks)
    assert all(tk.extras["hard_violation"] > 0.1 for tk in ticks)
    # least violation: joint 0 goes back as fast as allowed
    assert ticks[0].qdot[0] == pytest.approx(-0.01, abs=1e-9)
    ev = [e for e in stage.events if e.task == "hard"]
    assert len(ev) == 1 and ev[0].kind == "infeasible" and "least violation" in ev[0].reason
    assert stage.statistics()["least_violation_ticks"] == 5


def test_a_solver_failure_falls_back_to_the_main_task_command(monkeypatch):
    robot = _gripper()
    A = JointPosition([2], [0.3], name="A", gain=2.0)
    stage = _stage([A], robot)

    def boom(self, levels):
        raise SolverError("hard", "every backend failed (test)")

    monkeypatch.setattr(HierarchicalSolver, "solve", boom)
    main = np.array([0.1, 0.0, 0.0, 0.0])
    tick = stage.step(0.0, _ctx(robot, np.zeros(4)), MainTask(np.zeros((0, 4)), main))
    np.testing.assert_array_equal(tick.qdot, main)
    assert math.isnan(tick.extras["hard_violation"])
    # the task enters at t = 0: the transition's x^ fails first (that tick would blend as
    # rho does), then the tick's own solve
    assert stage.statistics()["failures"] == 2
    reasons = [e.reason for e in stage.events if e.kind == "failure"]
    assert reasons[0].startswith("x^ of the transition") and "eq. (15)" in reasons[1]


def test_configuration_errors_are_clear():
    with pytest.raises(ValueError, match="transition should be one of"):
        HQPStageConfig(period=DT, transition="blend")
    with pytest.raises(ModelError, match="period should be finite and > 0"):
        HQPStageConfig(period=0.0)
    with pytest.raises(ModelError, match=r"damper_gain should be in \(0, 1\] but got 1.5"):
        JointLimits(-1.0, 1.0, damper_gain=1.5)
    with pytest.raises(ModelError, match="margin should be finite and >= 0"):
        ChartDomains(margin=-1.0)
    with pytest.raises(ModelError, match="joint should be finite and > 0"):
        VelocityLimits(0.0)


def test_the_scenario_validates_the_hqp_table():
    import tomllib

    from hqp_dex.problems.exchange import EXCHANGE_FILE, SCHEMA
    from hqp_dex.scenario import validate

    def check(changes):
        doc = tomllib.loads(EXCHANGE_FILE.read_text())
        doc["hqp"].update(changes)
        return validate(doc, SCHEMA, source="test")

    assert check({}).values["hqp"]["transition"] == "intermediate"
    with pytest.raises(ScenarioError, match=r"hqp\.transition"):
        check({"transition": "blend"})
    with pytest.raises(ScenarioError, match=r"hqp\.joint_velocity_limit"):
        check({"joint_velocity_limit": "2 m"})
    with pytest.raises(ScenarioError, match=r"hqp\.limit_gain"):
        check({"limit_gain": 2.0})
    with pytest.raises(ScenarioError, match=r"hqp\.speed"):
        check({"speed": 1.0})


def test_unchecked_levels_solve_as_checked_ones(rng):
    n = 6
    A, b = rng.normal(size=(3, n)), rng.normal(size=3)
    C, lo = rng.normal(size=(2, n)), -0.1 * np.ones(2)
    up = np.full(2, np.inf)
    s1 = HierarchicalSolver(n).solve([Level(C=C, lower=lo, upper=up), Level(A=A, b=b)])
    s2 = HierarchicalSolver(n).solve(
        [Level.unchecked(n, C=C, lower=lo, upper=up), Level.unchecked(n, A=A, b=b)]
    )
    np.testing.assert_allclose(s1.x, s2.x, atol=1e-12)


# ----------------------------------------------------------------- hard rows vs finite differences


def test_hard_rows_match_finite_differences(exchange, rng):
    sc = exchange
    robot = sc.robot
    cost = build_cost(sc)
    col = cost.costs[1]
    from hqp_dex.tasks import Manipulability, PalmDistance

    palm = PalmDistance(robot.palm_frames[0], (0.7, 0.55))
    man = Manipulability(robot.finger_frames[0], 2.55)
    for _ in range(3):
        q = sc.grasp.q + 0.2 * rng.normal(size=robot.nq)

        def ctx_at(qq):
            robot.update(qq)
            return TaskContext.build(
                robot, qq, sc.grasp.eta, sc.fingers, (), sc.object_position, sc.object_rotation
            )

        ctx_at(q)
        d, G = col.distance_rows(robot, 10.0)
        assert d.size == 6
        Gfd = central_diff(lambda qq: (ctx_at(qq), col.distance_rows(robot, 10.0)[0])[1], q)
        np.testing.assert_allclose(G, Gfd, atol=1e-6)
        _, row = palm.implicit_row(ctx_at(q))
        rfd = central_diff(lambda qq: np.array([palm.implicit_row(ctx_at(qq))[0]]), q)[0]
        np.testing.assert_allclose(row, rfd, atol=1e-6)
        w, dw = man.inequality_row(ctx_at(q), margin=100.0)
        assert dw is not None
        wfd = central_diff(lambda qq: np.array([man.inequality_row(ctx_at(qq), 100.0)[0]]), q)[0]
        np.testing.assert_allclose(dw, wfd, atol=1e-5 * max(1.0, abs(w)))
        assert man.inequality_row(ctx_at(q), margin=-100.0)[1] is None


# ----------------------------------------------------------------- the whole exchange


@pytest.fixture(scope="module")
def runs(exchange_runs):
    return exchange_runs


def test_hqp_completes_the_exchange_with_no_hard_level_violation(runs, exchange):
    s = runs["hqp"].summary
    lo, hi = exchange.data.values["tasks"]["safe_joint_range"]
    d_s = float(exchange.data.values["tasks"]["collision_distance"])
    assert s["hard_violation_max"] <= 1e-6
    assert s["reference_joint_limit_margin_min_rad"] >= -1e-6
    assert s["reference_finger_distance_min_m"] >= d_s - 1e-6
    assert s["reference_palm_surface_F_max"] <= 1e-6
    assert s["hqp"]["failures"] == 0 and s["hqp"]["least_violation_ticks"] == 0
    # both phases: the takers alone hold the object at the end, near its desired pose
    r = runs["hqp"]
    assert r["phase"][-1] == "released"
    assert not r["in_grasp"][-1, 0] and not r["in_grasp"][-1, 1]
    assert r["in_contact"][-1, 2] and r["in_contact"][-1, 3]
    assert not s["object_dropped"] and s["contacts_lost"] == 0
    assert s["object_position_error_final_m"] < 5e-3
    # the references themselves, tick by tick, against the safe range (not the summary)
    assert r["q_d"].min() >= lo - 1e-6 and r["q_d"].max() <= hi + 1e-6


def test_hqp_reduces_the_residuals_at_least_as_much_as_the_projection_law(runs):
    p, h = runs["projection"].summary, runs["hqp"].summary
    for key in ("eps_f", "eps_m"):
        assert h[f"{key}_final"] / h[f"{key}_initial"] <= p[f"{key}_final"] / p[f"{key}_initial"]
        assert h[f"{key}_final"] / h[f"{key}_initial"] <= 1e-3


def test_hqp_velocity_jumps_at_switches_are_no_larger_than_with_rho_blending(runs):
    p, h = runs["projection"].summary, runs["hqp"].summary
    assert h["qdot_jump_max"] <= p["qdot_jump_max"]
    kinds = {e for j in h["qdot_jumps"] for e in j["events"]}
    assert {"eps_f inserted", "released release"} <= kinds


def test_hqp_summary_has_the_projection_keys_and_its_statistics(runs):
    p, h = runs["projection"].summary, runs["hqp"].summary
    assert set(p) - {"supervisor"} <= set(h)
    assert "qdot_jump_max" in h and h["controller"] == "hqp"
    levels = h["hqp"]["levels"]
    assert {"hard", "closure", "eps_f", "eps_m"} <= set(levels)
    for st in levels.values():
        assert set(st) == {"solves", "iterations", "fallbacks", "unsatisfied"}
        assert st["solves"] > 0 and st["iterations"] >= st["solves"] - 1
    assert np.all(np.isfinite(runs["hqp"]["qdot_command"]))


def test_a_forced_infeasible_tick_in_the_exchange_is_logged_and_the_run_goes_on(exchange):
    sc = exchange
    ctrl = build_controller(sc, resolver="hqp")
    plant = build_plant(sc)
    stage = ctrl.resolver
    assert isinstance(stage, HQPStage)
    # push one reference joint beyond the safe range, so far that its damper (gain 0.02 of
    # the exchange: 10 1/s times the excess) asks for more than the 2 rad/s velocity bound
    ctrl.clik.state.q[0] = LIMIT + 0.5
    for _ in range(20):
        tau, info = ctrl.tick(plant.q.copy(), plant.v.copy(), plant.measure_normal_forces(), DT)
        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(info.qtilde_dot))
        plant.step(tau, DT)
    kinds = [(e.task, e.kind) for e in ctrl.events]
    assert ("hard", "infeasible") in kinds
    assert stage.statistics()["least_violation_ticks"] >= 1


def test_chart_domain_rows_keep_a_passive_joint_inside_its_chart():
    """A finger on a chart with finite bounds (a latitude in (-pi/2, pi/2), as on a sphere):
    a task pushing its chart coordinate out stops it at the bound minus the margin."""
    from types import SimpleNamespace

    from hqp_dex.spaces import PLANAR
    from hqp_dex.tasks.task import Task, TaskValue

    robot = _gripper()
    surface = SimpleNamespace(lower=np.array([-math.pi / 2]), upper=np.array([math.pi / 2]))
    finger = SimpleNamespace(surface=surface, space=PLANAR, varying=np.array([0, 1]), n_eta=2)

    class PushXi(Task):
        def compute(self, ctx):
            J = np.zeros((1, ctx.n))
            J[0, ctx.xi_columns(0)[0]] = 1.0
            return TaskValue(np.array([ctx.eta[0, 0]]), J)

    task = PushXi("push", 1, gain=5.0, desired=np.array([3.0]))
    stage = _stage([task], robot, passive_velocity_limit=5.0, domain_margin=1e-3)
    q, eta = np.zeros(4), np.array([[1.4, 0.0]])
    for k in range(400):
        robot.update(q)
        ctx = TaskContext.build(robot, q, eta, (finger,), (0,), np.zeros(2), np.eye(2))
        tick = stage.step(k * DT, ctx, MainTask(np.zeros((0, 6)), np.zeros(6)))
        q = q + DT * tick.qdot[:4]
        eta[0, 0] += DT * tick.qdot[4]
        assert eta[0, 0] <= math.pi / 2 - 1e-3 + 1e-9
    assert eta[0, 0] > math.pi / 2 - 2e-3  # it was pushed there


def test_the_palm_row_keeps_the_palm_outside_the_surface_S():
    """A posture task drives the palm into the surface S of eq. (32) around an object: the
    hard row stops it on S (F <= 0 at every tick, to the second-order error of the one-tick
    linearisation) while the redundant joints let the posture task go on."""
    from hqp_dex.tasks import PalmDistance

    robot = _gripper()
    q = np.array([0.3, 0.2, 0.1, 0.0])
    robot.update(q)
    p_palm, _ = robot.frame_pose("palm_g")
    # S: a circle of radius 0.3 m whose centre is 0.4 m ahead of the palm as joint 0 turns
    J0 = robot.frame_jacobian("palm_g")[:2, 0]
    centre = p_palm + 0.4 * J0 / np.linalg.norm(J0)
    palm = PalmDistance("palm_g", (0.3, 0.3), name="palm", damper_gain=0.5)
    push = JointPosition([0], [1.2], name="push", gain=0.5)  # swings the palm towards it
    stage = _stage([push, palm], robot)
    F_max = -np.inf
    for k in range(1500):
        robot.update(q)
        ctx = TaskContext.build(robot, q, np.zeros((1, 2)), (), (), centre, np.eye(2))
        F_max = max(F_max, palm.value(ctx))
        tick = stage.step(k * DT, ctx, MainTask(np.zeros((0, 4)), np.zeros(4)))
        q = q + DT * tick.qdot
    assert F_max <= 1e-6
    assert F_max > -1e-2  # it was driven onto S
    # the posture task goes on with the other joints keeping the palm on S
    assert stage.statistics()["levels"]["push"]["unsatisfied"] == 0
    assert q[0] > 0.9


def test_the_rate_bound_is_a_smooth_saturation_of_the_velocity_the_level_adds(rng):
    """The velocity a bounded level adds, measured by solving the hierarchy with and without
    it, is the smooth saturation of its unbounded step, also near an algorithmic singularity
    (a task row almost dependent on the rows above)."""
    from hqp_dex.hqp.laws import pinv

    n, max_rate = 8, 0.8
    s = rng.uniform(0.1, 1.0, n)
    A0, b0 = rng.normal(size=(3, n)), rng.normal(size=3)
    above = Level(A=A0, b=b0)
    y_above = HierarchicalSolver(n).solve([above]).x
    P = np.eye(n) - pinv(A0, 1e-12) @ A0
    task = JointPosition([0], [0.0], name="t", max_rate=max_rate)
    rows = {
        "generic": rng.normal(size=(1, n)),
        "near-singular": A0[:1] + 1e-6 * rng.normal(size=(1, n)),
    }
    for name, A_y in rows.items():
        for target in (1e-3, 1.0, 1e3):
            b = np.array([target])
            b2, P2, y2 = HQPStage._bounded_target(task.max_rate, A_y, b, P, y_above, s)
            x = HierarchicalSolver(n).solve([above, Level(A=A_y, b=b2)]).x
            added = float(np.linalg.norm(s * (x - y_above)))
            full = float(np.linalg.norm(s * (pinv(A_y @ P, 1e-14) @ (b - A_y @ y_above))))
            assert added <= max_rate * (1 + 1e-6), name
            assert added == pytest.approx(full / math.sqrt(1 + (full / max_rate) ** 2), rel=1e-6)
            np.testing.assert_allclose(y2, x, atol=1e-9 * max(1.0, float(np.abs(x).max())))
            np.testing.assert_allclose(A_y @ P @ P2, 0.0, atol=1e-9)
    # a task dependent on the rows above keeps what they do and asks nothing more
    b3, P3, y3 = HQPStage._bounded_target(task.max_rate, A0[:1], np.array([5.0]), P, y_above, s)
    np.testing.assert_allclose(b3, A0[:1] @ y_above)
    assert P3 is P and y3 is y_above


def test_reset_starts_a_new_run():
    robot = _gripper()
    A = JointPosition([2], [0.3], name="A", gain=2.0)
    stage = _stage([A], robot)
    q = np.zeros(4)
    for k in range(100):
        stage.step(5.0 + k * DT, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
    assert stage.events and stage.statistics()["levels"]["A"]["solves"] == 100
    stage.reset()
    assert not stage.events and stage.statistics()["levels"] == {}
    tick = stage.step(0.0, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
    assert tick.rho[0] == 0.0  # A enters again, from the start of its transition
    assert [e.kind for e in stage.events] == ["inserted"]


def test_an_unknown_resolver_is_a_clear_error(exchange):
    from hqp_dex.exceptions import UnknownNameError

    with pytest.raises(UnknownNameError, match="hqp-rho"):
        build_controller(exchange, resolver="qp-stack")


# ----------------------------------------------------------------- groups, names, clashes


def test_a_rate_bound_does_not_move_the_compromise_of_a_group():
    """Two posture tasks of one group ask joint 0 for 1.0 and 0.5: their level's least-squares
    compromise is 0.75, whatever the rate bound (the group is bounded as one level)."""
    ends = []
    for rate in (0.5, 5.0):
        robot = _gripper()
        a = JointPosition([0], [1.0], name="a", gain=2.0, max_rate=rate)
        b = JointPosition([0], [0.5], name="b", gain=2.0, max_rate=rate)
        a.group = b.group = "g"
        stage = _stage([a, b], robot)
        q = np.zeros(4)
        for k in range(3000):
            tick = stage.step(k * DT, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
            q = q + DT * tick.qdot
        assert set(stage.statistics()["levels"]) >= {"g"}
        ends.append(q[0])
    assert ends == pytest.approx([0.75, 0.75], abs=1e-3)


def test_task_names_of_the_stage_own_levels_are_refused():
    robot = _gripper()
    with pytest.raises(ModelError, match="may not be called 'hard'"):
        _stage([JointPosition([0], [0.0], name="hard")], robot)
    task = JointPosition([0], [0.0], name="ok")
    task.group = "closure"
    with pytest.raises(ModelError, match="may not be called 'closure'"):
        _stage([task], robot)


def test_contradicting_position_limits_give_their_middle_not_a_solver_error():
    """Two joint ranges with no common point on joint 0 and no velocity bound: the limits'
    own level asks for the middle of the two (their least-violation compromise)."""
    robot = _gripper()
    limits = [
        JointLimits(-1.0, -0.5, joints=[0], damper_gain=1.0),
        JointLimits(0.5, 1.0, joints=[0], damper_gain=1.0),
    ]
    stage = HQPStage([], limits, HQPStageConfig(period=DT), robot, sizes=[robot.nq])
    q = np.zeros(4)
    tick = stage.step(0.0, _ctx(robot, q), MainTask(np.zeros((0, 4)), np.zeros(4)))
    assert np.all(np.isfinite(tick.qdot)) and abs(tick.qdot[0]) < 1e-9
    assert stage.statistics()["failures"] == 0


def test_the_stage_takes_a_weighted_cost_sum_as_its_limits():
    from hqp_dex.constraints import WeightedCostSum

    robot = _gripper()
    limits = [VelocityLimits(), JointLimits(-LIMIT, LIMIT)]
    a = HQPStage([], limits, HQPStageConfig(period=DT), robot, sizes=[robot.nq])
    b = HQPStage([], WeightedCostSum(limits), HQPStageConfig(period=DT), robot, sizes=[robot.nq])
    assert a.limits == b.limits
