"""The bimanual system of the paper's Fig. 1 (a torso, two 7-joint arms, two three-fingered
hands: :func:`hqp_dex.robots.build_dual_arm_hands`) grasping the uneven superquadric with the
three contact types of section 2.2: closure of eqs. (14)-(15) at the solved grasps, and the
degrees of freedom of section 2.3 counted by hand for the phases of a handover.

Counting by hand (``t = 6`` twist components per finger, eq. 14 has ``6 N`` rows, of which the
object twist takes 6 when the grasp matrix ``W^T`` has full column rank):

- passive joints per finger: frictionless ``u, v, theta_1, theta_2, theta_3`` (5), hard finger
  with friction ``theta_1..3`` (3), soft finger ``theta_1, theta_2`` (2);
- closed-chain constraints ``6 N - 6``, free joint velocities
  ``41 + n_eta - (6 N - 6)``.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import UNEVEN

from hqp_dex.contact import ExtendedFinger, SoftPad
from hqp_dex.contact.grasp_analysis import analyse_grasp
from hqp_dex.contact.grasp_system import GraspSystem
from hqp_dex.robots import build_dual_arm_hands

P_O = np.array([0.45, 0.0, 0.55])
#: Contacts (chart coordinates of the uneven object): hand 1 (right) on the -y side, hand 2
#: (left) on the +y side; on each, two fingers on the upper half and the thumb on the lower
#: half, in opposition (so that the grip can squeeze and carry the weight).
XI = {
    "r_f1": (-np.pi / 2 + 0.5, 0.9),
    "r_f2": (-np.pi / 2 - 0.5, 0.9),
    "r_f3": (-np.pi / 2, -0.9),
    "l_f1": (np.pi / 2 - 0.5, 0.9),
    "l_f2": (np.pi / 2 + 0.5, 0.9),
    "l_f3": (np.pi / 2, -0.9),
}
PASSIVE = {"hard_frictionless": 5, "hard_friction": 3, "soft_finger": 2}


@pytest.fixture(scope="module")
def robot():
    return build_dual_arm_hands()


def _posture(robot) -> np.ndarray:
    """Arms swung forward with bent elbows, fingers half flexed."""
    names = robot.joint_names
    q = np.zeros(robot.nq)
    for side in ("r", "l"):
        q[names.index(f"{side}_arm_j2")] = 0.9
        q[names.index(f"{side}_arm_j4")] = 1.2
        for f in ("f1", "f2", "f3"):
            for k in (2, 3, 4):
                q[names.index(f"{side}_{f}_j{k}")] = -0.5
    return q


#: The phases of a handover: hand 1 holds with soft fingers; hand 2's frictionless tips join
#: and slide; they become soft fingers (the handover); hand 1 lets go.
PHASES = {
    "hand 1 holds": {"r_f1": "soft_finger", "r_f2": "soft_finger", "r_f3": "soft_finger"},
    "hand 2 joins": {
        **{f"r_f{k}": "soft_finger" for k in (1, 2, 3)},
        **{f"l_f{k}": "hard_frictionless" for k in (1, 2, 3)},
    },
    "handover": {f"{s}_f{k}": "soft_finger" for s in "rl" for k in (1, 2, 3)},
    "hand 2 holds (hard fingers with friction)": {f"l_f{k}": "hard_friction" for k in (1, 2, 3)},
}


@pytest.mark.parametrize("phase", list(PHASES))
def test_grasp_of_each_phase_closes_and_has_the_counted_dofs(robot, phase):
    contacts = PHASES[phase]
    fingers = [ExtendedFinger(f, UNEVEN, c, SoftPad()) for f, c in contacts.items()]
    system = GraspSystem(robot, fingers)
    xi = np.array([XI[f] for f in contacts])
    state = system.solve_grasp(P_O, np.eye(3), xi, np.full(len(fingers), 1e-3), _posture(robot))
    k = system.evaluate(state)
    for i in range(len(fingers)):  # every extended finger implies the object's pose
        assert np.abs(k.p_o[i] - P_O).max() <= 1e-9
        assert np.abs(k.R_o[i] - np.eye(3)).max() <= 1e-9
    a = analyse_grasp(system, state)
    N = len(fingers)
    n_eta = sum(PASSIVE[c] for c in contacts.values())
    assert (a.n_active, a.n_passive, a.n_dof) == (41, n_eta, 41 + n_eta)
    assert a.n_rows == 6 * N and a.object_dof == 6
    assert a.n_constraints == 6 * N - 6
    assert a.n_free == 41 + n_eta - (6 * N - 6)
    assert a.indeterminacy == 0  # determinate: the active joints fix the object's pose
    # each finger's chain (torso 3, arm 7, finger 4 = 14 joints) is redundant for a point
    # (6 rows): 8 joint motions leave its frame still
    assert a.finger_chain_redundancy == (8,) * N
    assert a.passive_null == (0,) * N  # J_eta_i has full column rank (point contacts)


def _quintic(s: float) -> tuple[float, float]:
    """Smooth 0 -> 1 profile on [0, 1] and its derivative."""
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


#: The object of the closed-loop tests [kg] and the gains that keep the 41-joint system
#: stable under RK4 at 2 ms with geared joints (``rotor_inertia=0.05``).
MASS = 0.3
CLOSED_LOOP = {
    "velocity_feedforward": True,
    "acceleration_feedforward": True,
    "weight_passive": 10.0,
}
GAINS_3D = {"k_P": 1e4, "trunk_kp": 4000.0, "trunk_kd": 40.0}


def _hand_1_at_rest(robot, nominal: float):
    """Hand 1's three soft fingers holding the object at ``P_O`` with the pads compressed for
    the planned holding forces (``nominal`` grip [N]), so that the start is at rest: the grasp
    state, the plan and the compressions."""
    from hqp_dex.control.force_planner import plan_holding_forces_spatial

    pad = SoftPad()
    names = robot.finger_frames[:3]
    system = GraspSystem(robot, [ExtendedFinger(f, UNEVEN, "soft_finger", pad) for f in names])
    xi = np.array([XI[f] for f in names])
    weight = np.array([0.0, 0.0, -9.81 * MASS, 0.0, 0.0, 0.0])
    state = system.solve_grasp(P_O, np.eye(3), xi, np.full(3, 2e-4), _posture(robot))
    for _ in range(3):
        k0 = system.evaluate(state)
        plan = plan_holding_forces_spatial(
            k0.contact_points, k0.normals, P_O, np.full(3, nominal), weight,
            soft=np.ones(3, bool), f_min=2.0,
        )  # fmt: skip
        dl = np.array([pad.compression_for_force(f) for f in plan.normal])
        state = system.solve_grasp(P_O, np.eye(3), xi, dl, state.q)
    return state, plan, dl


def test_first_stage_carries_the_object_in_3d(robot):
    """Eq. (15) on the 41-joint system: hand 1's three soft fingers carry the uneven object
    along a translation of 12 cm and a rotation of 35 deg about a tilted axis in 1.5 s (the
    references alone, at 2 ms); every extended finger's implied pose stays on the desired one
    (the closure of eq. 14) within 20 um and 5e-3 deg, and ends on it."""
    from hqp_dex.control.clik import ClosedLoopIK
    from hqp_dex.spaces import rotation_matrix, rotation_vector

    contacts = PHASES["hand 1 holds"]
    fingers = [ExtendedFinger(f, UNEVEN, c, SoftPad()) for f, c in contacts.items()]
    system = GraspSystem(robot, fingers)
    xi = np.array([XI[f] for f in contacts])
    dl = np.full(3, 1e-3)
    state = system.solve_grasp(P_O, np.eye(3), xi, dl, _posture(robot))
    clik = ClosedLoopIK(robot, fingers, gain=50.0, weight_passive=10.0)
    clik.reset(state.q, state.eta, dl, (0, 1, 2))
    dp = np.array([0.05, -0.1, 0.04])
    axis = np.array([0.3, 1.0, 0.5]) / np.linalg.norm([0.3, 1.0, 0.5])
    angle, T, dt = np.radians(35.0), 1.5, 2e-3
    worst_p = worst_r = 0.0
    for k in range(round(T / dt) + 100):
        s, ds = _quintic(k * dt / T)
        p_d, R_d = P_O + s * dp, rotation_matrix(s * angle * axis)
        v_od = np.concatenate([ds / T * dp, ds / T * angle * axis])
        terms = clik.terms(p_d, R_d, v_od)
        assert terms.kinematics is not None
        for a in range(3):
            worst_p = max(worst_p, float(np.linalg.norm(terms.kinematics.p_o[a] - p_d)))
            E = R_d @ terms.kinematics.R_o[a].T
            worst_r = max(worst_r, float(np.linalg.norm(rotation_vector(E))))
        clik.integrate(terms.main, dt)
    assert worst_p <= 2e-5 and np.degrees(worst_r) <= 5e-3  # measured: 6.1 um, 1.8e-3 deg
    assert np.abs(terms.e_o).max() <= 1e-6  # converged at rest on the final pose


def test_spatial_force_plan_balances_the_object():
    """The 3D holding-force plan: a symmetric three-finger grasp of a sphere in equilibrium
    keeps its nominal forces; two opposite soft fingers holding a weight keep their normal
    forces and share the weight tangentially (demand m g / (2 f)); the plan balances the
    uneven object's grasp exactly."""
    from hqp_dex.control.force_planner import plan_holding_forces_spatial

    ang = np.radians([0.0, 120.0, 240.0])
    normals = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(3)])
    plan = plan_holding_forces_spatial(
        0.1 * normals, normals, np.zeros(3), np.full(3, 5.0), np.zeros(6)
    )
    np.testing.assert_allclose(plan.normal, 5.0, atol=1e-12)
    assert plan.residual <= 1e-12 and plan.friction_demand <= 1e-12
    n2 = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    w = np.array([0.0, 0.0, -9.81 * 0.5, 0.0, 0.0, 0.0])
    plan = plan_holding_forces_spatial(
        0.1 * n2, n2, np.zeros(3), np.full(2, 8.0), w, soft=np.ones(2, bool)
    )
    np.testing.assert_allclose(plan.normal, 8.0, atol=1e-12)
    np.testing.assert_allclose(plan.tangential, 9.81 * 0.5 / 2, atol=1e-12)
    # on the object, each finger's tangential force carries half the weight upwards
    np.testing.assert_allclose(plan.tangential_vectors, [[0, 0, 9.81 * 0.25]] * 2, atol=1e-12)
    assert plan.friction_demand == pytest.approx(9.81 * 0.5 / 16.0)
    assert plan.residual <= 1e-12


def test_two_stage_controller_carries_the_object_in_3d():
    """The two-stage controller (eq. 15 with the 3D holding-force plan, then eq. 16) and the
    spatial plant: hand 1's three soft fingers (mu = 0.8, torsion mu_r = 5 mm) hold the uneven
    object (0.3 kg) against gravity and carry it 12 cm and 35 deg in 1.5 s after 0.25 s at
    rest: no contact is lost, the plan stays inside the friction cones, and the object stays
    within 2 mm and 1 deg of its trajectory (the issue's bound for the carried object;
    measured 0.61 mm and 0.66 deg, with the plan's tangential forces fed forward)."""
    from hqp_dex.control.force_position import ForcePositionGains
    from hqp_dex.control.two_stage import ControllerConfig, TwoStageController
    from hqp_dex.sim.plant3d import SpatialObject, SpatialPlant, SpatialTip
    from hqp_dex.spaces import rotation_matrix, rotation_vector

    robot = build_dual_arm_hands(rotor_inertia=0.05)  # geared joints: stable at 2 ms
    names = ["r_f1", "r_f2", "r_f3"]
    pad, m, nominal = SoftPad(), MASS, np.full(3, 10.0)
    fingers = [ExtendedFinger(f, UNEVEN, "soft_finger", pad) for f in names]
    xi = np.array([XI[f] for f in names])
    state, plan, _ = _hand_1_at_rest(robot, 10.0)
    obj = SpatialObject(UNEVEN, m, m * 4e-3 * np.eye(3))
    tips = [SpatialTip(f, pad, friction=0.8, torsion_friction=5e-3) for f in names]
    plant = SpatialPlant(robot, obj, tips)
    plant.reset(state.q, P_O, np.eye(3))
    dp = np.array([0.05, -0.1, 0.04])
    axis = np.array([0.3, 1.0, 0.5]) / np.linalg.norm([0.3, 1.0, 0.5])
    angle, T, rest, dt = np.radians(35.0), 1.5, 0.25, 2e-3

    def trajectory(t: float):
        s, ds = _quintic(max(t - rest, 0.0) / T)
        v = np.concatenate([ds / T * dp, ds / T * angle * axis])
        return P_O + s * dp, rotation_matrix(s * angle * axis), v

    config = ControllerConfig(**CLOSED_LOOP, gains=ForcePositionGains(**GAINS_3D))
    ctrl = TwoStageController(
        robot, fingers, holding=(0, 1, 2), object_mass=m, gravity=[0.0, 0.0, -9.81],
        nominal_forces=nominal, approach_xi=xi, config=config, trajectory=trajectory,
    )  # fmt: skip
    ctrl.reset(state, P_O, np.eye(3), plan.normal)
    worst_p = worst_r = demand = 0.0
    for k in range(round((rest + T + 0.25) / dt)):
        tau, info = ctrl.tick(plant.q.copy(), plant.v.copy(), plant.measure_normal_forces(), dt)
        plant.step(tau, dt)
        assert plant.contacts().in_contact.all(), f"a contact was lost at t = {k * dt:.3f} s"
        demand = max(demand, info.friction_demand)
        p_d, R_d, _ = trajectory((k + 1) * dt)
        p, R = plant.object_pose
        worst_p = max(worst_p, float(np.linalg.norm(p - p_d)))
        worst_r = max(worst_r, float(np.linalg.norm(rotation_vector(R_d @ R.T))))
    assert demand < 0.8
    assert worst_p <= 2e-3 and np.degrees(worst_r) <= 1.0


@pytest.mark.parametrize("kind", ["force", "moment"])
def test_equilibrium_residuals_of_one_hand_in_3d(robot, kind):
    """eps_f, eps_m of eqs. (25)-(28) over hand 2's three frictionless contacts (fingers 3-5)
    while hand 1's soft fingers hold: the Jacobian over q~ equals central differences of the
    residual in the chart coordinates, and the soft fingers' columns are zero."""
    from hqp_dex.tasks import FrictionlessForceResidual, FrictionlessMomentResidual
    from hqp_dex.tasks.task import TaskContext

    contacts = PHASES["hand 2 joins"]
    fingers = [ExtendedFinger(f, UNEVEN, c, SoftPad()) for f, c in contacts.items()]
    system = GraspSystem(robot, fingers)
    xi = np.array([XI[f] for f in contacts])
    state = system.solve_grasp(P_O, np.eye(3), xi, np.full(6, 1e-3), _posture(robot))
    cls = FrictionlessForceResidual if kind == "force" else FrictionlessMomentResidual
    task = cls(UNEVEN, 3, fingers=(3, 4, 5))
    active = tuple(range(6))
    robot.update(state.q)

    def ctx_at(eta):
        return TaskContext.build(robot, state.q, eta, tuple(fingers), active, P_O, np.eye(3))

    ctx = ctx_at(state.eta)
    assert task.applicable(ctx)
    v = task.compute(ctx)
    assert v.sigma[0] > 0  # the contacts chosen for the grasp are not an equilibrium
    h = 1e-6
    for i in active:
        cols = ctx.xi_columns(i)
        for k, col in enumerate(cols):
            if col < 0:
                continue
            e = np.zeros_like(state.eta)
            e[i, k] = h
            fd = (
                task.compute(ctx_at(state.eta + e)).sigma[0]
                - task.compute(ctx_at(state.eta - e)).sigma[0]
            ) / (2 * h)
            assert v.J[0, col] == pytest.approx(fd, rel=1e-6, abs=1e-9)
    for i in (0, 1, 2):  # soft fingers: no chart columns (their contact points are fixed)
        assert (ctx.xi_columns(i) < 0).all()
    from hqp_dex.exceptions import ModelError

    with pytest.raises(ModelError, match="distinct"):
        cls(UNEVEN, 3, fingers=(3, 3, 4))


def test_second_stage_in_3d_fused_equals_pinocchio(rng):
    """Eq. (16) on the 41-joint system with spatial tangential feedforward (world vectors):
    the fused function (CasADi VM) equals the Pinocchio evaluation."""
    from hqp_dex.control.force_position import ForcePositionGains, ParallelForcePosition

    robot = build_dual_arm_hands()
    tips = list(robot.finger_frames)
    ref = ParallelForcePosition(robot, tips, ForcePositionGains())
    fused = ParallelForcePosition(robot, tips, ForcePositionGains())
    fused.use_backend("vm")
    n, N = robot.nq, len(tips)
    for _ in range(3):
        q = _posture(robot) + rng.normal(scale=0.1, size=n)
        normals = rng.normal(size=(N, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        tangential = rng.normal(size=(N, 3))
        tangential -= np.sum(tangential * normals, axis=1, keepdims=True) * normals
        args = (
            q, rng.normal(size=n), q + rng.normal(scale=0.01, size=n), rng.uniform(0, 5, N),
            rng.uniform(0, 5, N), normals, rng.random(N) > 0.3, 2e-3,
        )  # fmt: skip
        kw = {"tangential_desired": tangential, "q_dot_d": rng.normal(size=n)}
        a, b = fused.torques(*args, **kw), ref.torques(*args, **kw)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * max(1.0, np.abs(b).max()))
        np.testing.assert_allclose(fused.integral, ref.integral, rtol=0, atol=1e-12)


def test_hand_2_approaches_and_touches_while_hand_1_holds():
    """The approach of the handover's second phase: hand 1 holds the uneven object with three
    soft fingers (nominal grip 25 N), hand 2's three frictionless tips start 7-8 cm away and
    approach their contact points (the approach task with a 1 cm guard at 1 cm/s); each joins
    the grasp on touch with under 1.5 N, hand 1 loses no contact, and the object stays within
    0.5 mm of its pose (measured: the plant's forces 0.83-0.93 N when each joined, all by
    2.19 s; 0.36 mm)."""
    from hqp_dex.contact import GraspState
    from hqp_dex.control.force_position import ForcePositionGains
    from hqp_dex.control.two_stage import ControllerConfig, TwoStageController
    from hqp_dex.sim.plant3d import SpatialObject, SpatialPlant, SpatialTip

    robot = build_dual_arm_hands(rotor_inertia=0.05)
    names = list(robot.finger_frames)
    pad, m = SoftPad(), MASS
    nominal = np.array([25.0] * 3 + [0.5] * 3)
    contacts = PHASES["hand 2 joins"]
    fingers = [ExtendedFinger(f, UNEVEN, contacts[f], pad) for f in names]
    xi = np.array([XI[f] for f in names])
    st1, plan, dl = _hand_1_at_rest(robot, 25.0)
    # hand 2 placed with its pads 3 cm short of the surface
    hand2 = GraspSystem(robot, fingers[3:])
    st2 = hand2.solve_grasp(P_O, np.eye(3), xi[3:], np.full(3, -0.03), st1.q, q_ref=st1.q)
    q0 = st1.q.copy()
    left = [j for j, n in enumerate(robot.joint_names) if n.startswith("l_")]
    q0[left] = st2.q[left]
    eta = np.zeros((6, 5))
    eta[:3] = st1.eta
    reference = GraspState(q0, eta, np.concatenate([dl, np.zeros(3)]))
    obj = SpatialObject(UNEVEN, m, m * 4e-3 * np.eye(3))
    tips = [
        SpatialTip(f, pad, friction=0.8, torsion_friction=5e-3)
        if f[0] == "r"
        else SpatialTip(f, pad)
        for f in names
    ]
    plant = SpatialPlant(robot, obj, tips)
    plant.reset(q0, P_O, np.eye(3))
    config = ControllerConfig(
        guard_distance=0.01,
        contact_speed=1e-2,
        **CLOSED_LOOP,
        gains=ForcePositionGains(**GAINS_3D),
    )
    ctrl = TwoStageController(
        robot, fingers, holding=(0, 1, 2), object_mass=m, gravity=[0.0, 0.0, -9.81],
        nominal_forces=nominal, approach_xi=xi, config=config,
    )  # fmt: skip
    ctrl.reset(reference, P_O, np.eye(3), np.concatenate([plan.normal, np.zeros(3)]))
    dt, worst, joined = 2e-3, 0.0, {}
    for k in range(round(2.3 / dt)):
        tau, info = ctrl.tick(plant.q.copy(), plant.v.copy(), plant.measure_normal_forces(), dt)
        plant.step(tau, dt)
        for e in info.events:
            if e.kind == "contact":
                joined[e.task] = float(plant.contacts().force_normal[int(e.task[1:]) - 1])
        assert plant.contacts().in_contact[:3].all(), f"hand 1 lost a contact at {k * dt:.3f} s"
        worst = max(worst, float(np.linalg.norm(plant.object_pose[0] - P_O)))
    assert info.in_grasp.all() and set(joined) == {"f4", "f5", "f6"}
    assert max(joined.values()) <= 1.5
    assert worst <= 5e-4
