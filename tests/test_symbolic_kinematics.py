"""Symbolic kinematics derived from the Pinocchio model (hqp_dex.robots.symbolic) against
Pinocchio itself, to 1e-12 on random configurations: frame placements, frame Jacobians of
eqs. (2)-(3), kinematic Hessians, gravity torques; for the exchange's planar grippers, the
spatial arm-finger chain and a random tree with every supported joint type; and the joints
it refuses."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hqp_dex.exceptions import InvalidFrameError, ModelError
from hqp_dex.robots import RobotModel, SymbolicKinematics, build_spatial_arm_finger
from hqp_dex.spaces import SPATIAL
from hqp_dex.symbolic import BufferedFunction

TOL = 1e-12


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _random_tree(rng: np.random.Generator) -> RobotModel:
    """A branching tree of 12 joints of every supported type, random placements, bodies and
    frames (two tips on different branches, one frame on an intermediate joint)."""
    model = pin.Model()
    model.name = "random_tree"
    makers = [
        pin.JointModelRX,
        pin.JointModelRY,
        pin.JointModelRZ,
        lambda: pin.JointModelRevoluteUnaligned(_unit(rng)),
        pin.JointModelPX,
        pin.JointModelPY,
        pin.JointModelPZ,
        lambda: pin.JointModelPrismaticUnaligned(_unit(rng)),
    ]
    parents = [0, 1, 2, 3, 4, 5, 3, 7, 8, 9, 10, 11]  # a trunk of 3, two branches
    for k, parent in enumerate(parents):
        placement = pin.SE3(_random_rotation(rng), rng.normal(scale=0.3, size=3))
        jid = model.addJoint(parent, makers[k % len(makers)](), placement, f"j{k + 1}")
        model.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
    for name, joint in (("tip_a", 6), ("tip_b", 12), ("mid", 3)):
        placement = pin.SE3(_random_rotation(rng), rng.normal(scale=0.1, size=3))
        model.addFrame(pin.Frame(name, joint, placement, pin.FrameType.OP_FRAME))
    return RobotModel(model, SPATIAL, ["tip_a", "tip_b"], ["mid"], name="random_tree")


def _check_against_pinocchio(robot: RobotModel, rng: np.random.Generator, n: int = 10) -> None:
    sym = SymbolicKinematics(robot)
    fun = BufferedFunction(sym.function(hessians=True, gravity=True))
    dt = robot.space.dim_twist
    worst = 0.0
    for _ in range(n):
        lower = np.maximum(robot.lower, -2.0)
        upper = np.minimum(robot.upper, 2.0)
        q = rng.uniform(lower, upper)
        fun(q)
        robot.update(q, hessians=True)
        for f in sym.frames:
            p, R = robot.frame_pose(f)
            errs = [
                np.abs(fun.output(f"p_{f}") - p).max(),
                np.abs(fun.output(f"R_{f}") - R).max(),
                np.abs(fun.output(f"J_{f}") - robot.frame_jacobian(f)).max(),
                np.abs(
                    SymbolicKinematics.hessian_tensor(fun.output(f"H_{f}"), dt)
                    - robot.frame_hessian(f)
                ).max(),
            ]
            worst = max(worst, *errs)
        g = robot.gravity(q)
        worst = max(worst, float(np.abs(fun.output("g") - g).max() / max(1.0, np.abs(g).max())))
    assert worst <= TOL, f"largest deviation from Pinocchio {worst:.2e}"


def test_planar_grippers_match_pinocchio(exchange, rng):
    _check_against_pinocchio(exchange.robot, rng)


def test_spatial_arm_finger_matches_pinocchio(rng):
    _check_against_pinocchio(build_spatial_arm_finger(), rng)


def test_dual_arm_hands_match_pinocchio(rng):
    """The 41-joint bimanual system (eq. 1's torso, arm and finger chains) as symbolic
    kinematics, against Pinocchio."""
    from hqp_dex.robots import build_dual_arm_hands

    _check_against_pinocchio(build_dual_arm_hands(), rng)


def test_random_tree_of_every_joint_type_matches_pinocchio(rng):
    _check_against_pinocchio(_random_tree(rng), rng)


@pytest.mark.parametrize("which", ["planar", "spatial", "tree"])
def test_mass_matrix_is_pinocchios_crba(which, exchange, rng):
    robot = {
        "planar": lambda: exchange.robot,
        "spatial": build_spatial_arm_finger,
        "tree": lambda: _random_tree(rng),
    }[which]()
    if which == "tree":  # an armature too: CRBA adds it to the diagonal
        robot.model.armature = rng.uniform(0.0, 0.1, robot.nq)
    fun = BufferedFunction(SymbolicKinematics(robot).function([], mass=True))
    data = robot.model.createData()
    worst = 0.0
    for _ in range(10):
        q = rng.uniform(-2.0, 2.0, robot.nq)
        fun(q)
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # CRBA fills the upper triangle
        worst = max(worst, float(np.abs(fun.output("M") - M).max() / np.abs(M).max()))
    assert worst <= TOL, f"largest relative deviation from CRBA {worst:.2e}"


@pytest.mark.parametrize("which", ["planar", "spatial", "tree"])
def test_dynamics_are_pinocchios_rnea_and_aba(which, exchange, rng):
    """``C(q, v) v + g`` (symbolic RNEA) against ``nonLinearEffects`` and the forward dynamics
    (``L D L^T`` per tree: the exchange has two robots) against ABA, armature included."""
    robot = {
        "planar": lambda: exchange.robot,
        "spatial": build_spatial_arm_finger,
        "tree": lambda: _random_tree(rng),
    }[which]()
    if which == "tree":
        robot.model.armature = rng.uniform(0.01, 0.1, robot.nq)
    sym = SymbolicKinematics(robot)
    v, tau = ca.SX.sym("v", robot.nq), ca.SX.sym("tau", robot.nq)
    fun = ca.Function(
        "dyn", [sym.q, v, tau], [sym.nonlinear_effects(v), sym.forward_dynamics(v, tau)]
    )
    data = robot.model.createData()
    worst_nle = worst_aba = 0.0
    for _ in range(10):
        q = rng.uniform(-2.0, 2.0, robot.nq)
        qd, t = rng.normal(size=robot.nq), rng.normal(scale=5.0, size=robot.nq)
        nle, acc = (np.asarray(x).ravel() for x in fun(q, qd, t))
        want_nle = pin.nonLinearEffects(robot.model, data, q, qd)
        want_acc = pin.aba(robot.model, data, q, qd, t)
        worst_nle = max(worst_nle, float(np.abs(nle - want_nle).max() / np.abs(want_nle).max()))
        worst_aba = max(worst_aba, float(np.abs(acc - want_acc).max() / np.abs(want_acc).max()))
    assert worst_nle <= TOL, f"nonLinearEffects: largest relative deviation {worst_nle:.2e}"
    assert worst_aba <= TOL, f"ABA: largest relative deviation {worst_aba:.2e}"


def test_bare_pinocchio_model_gives_spatial_rows(rng):
    robot = _random_tree(rng)
    sym = SymbolicKinematics(robot.model)
    assert sym.frames == ("tip_a", "tip_b", "mid")
    J = ca.Function("J", [sym.q], [sym.stacked_jacobian()])
    q = rng.normal(size=robot.nq)
    robot.update(q)
    expected = np.vstack([robot.frame_jacobian(f) for f in ("tip_a", "tip_b", "mid")])
    assert np.abs(np.array(J(q)) - expected).max() <= TOL


def test_stacked_jacobian_is_eq3_of_the_finger_frames(exchange, rng):
    robot = exchange.robot
    sym = SymbolicKinematics(robot)
    J = ca.Function("J", [sym.q], [sym.stacked_jacobian()])
    q = robot.random_configuration(rng)
    robot.update(q)
    assert J.size_out(0) == (3 * len(robot.finger_frames), robot.nq)
    assert np.abs(np.array(J(q)) - robot.jacobian()).max() <= TOL


def test_function_inlines_into_a_larger_expression(rng):
    """Called with symbols, the function is inlined (SX): a fused function of a tick can use it."""
    robot = build_spatial_arm_finger()
    sym = SymbolicKinematics(robot)
    f = sym.function(["tip"])
    x = ca.SX.sym("x", robot.nq)
    p, _, J = f(x)
    fused = ca.Function("fused", [x], [ca.mtimes(J.T, ca.vertcat(p, ca.SX.zeros(3)))])
    assert fused.is_a("SXFunction")
    q = rng.normal(size=robot.nq)
    robot.update(q)
    p_ref, _ = robot.frame_pose("tip")
    expected = robot.frame_jacobian("tip")[:3].T @ p_ref
    assert np.abs(np.array(fused(q)).ravel() - expected).max() <= TOL


@pytest.mark.parametrize(
    "joint",
    [pin.JointModelSpherical, pin.JointModelTranslation, lambda: pin.JointModelHX(0.1)],
    ids=["spherical", "translation", "helical"],
)
def test_unsupported_joint_is_refused_by_name(joint):
    model = pin.Model()
    model.addJoint(0, joint(), pin.SE3.Identity(), "odd_joint")
    with pytest.raises(ModelError, match=r"odd_joint.*expected a one-degree-of-freedom"):
        SymbolicKinematics(model)


def test_non_unit_axis_is_refused():
    model = pin.Model()
    model.addJoint(
        0,
        pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, 2.0])),
        pin.SE3.Identity(),
        "long_axis",
    )
    with pytest.raises(ModelError, match=r"long_axis.*unit axis.*norm 2"):
        SymbolicKinematics(model)


def test_unknown_frame_lists_the_valid_ones():
    sym = SymbolicKinematics(build_spatial_arm_finger())
    with pytest.raises(InvalidFrameError, match="palm"):
        sym.placement("no_such_frame")
