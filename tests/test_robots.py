"""Robot models (section 2.1): placements against an independent planar forward kinematics,
Jacobians (eqs. 2-3) and kinematic Hessians against finite differences, gravity torques
against the gradient of an independently computed potential energy, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from fd import REL_TOL, central_diff, rel_err

from hqp_dex.exceptions import InvalidFrameError, ModelError, ShapeError
from hqp_dex.robots import RobotModel, build_spatial_arm_finger
from hqp_dex.spaces import PLANAR, SPATIAL


@pytest.fixture(scope="module")
def spatial_robot() -> RobotModel:
    return build_spatial_arm_finger()


def _planar_fk(sc, q: np.ndarray, tip: int) -> tuple[np.ndarray, float]:
    """Independent planar forward kinematics of tip ``tip`` (1-based) of the exchange
    grippers, from the scenario parameters only: cumulative angles along the chain."""
    data = sc.data
    L = data.get("robot.link_length")
    for k, g in enumerate(data.get("robot.grippers")):
        tips = [int(t) for t in g["fingers"]]
        if tip not in tips:
            continue
        # q index of this gripper's first joint
        start = sum(
            int(h["trunk_joints"]) + len(h["fingers"]) * int(h["finger_joints"])
            for h in data.get("robot.grippers")[:k]
        )
        nt, nf = int(g["trunk_joints"]), int(g["finger_joints"])
        fi = tips.index(tip)
        joints = list(range(start, start + nt)) + list(
            range(start + nt + fi * nf, start + nt + (fi + 1) * nf)
        )
        p = np.array(g["base_position"], dtype=float)
        a = float(g["base_angle"])
        for n, j in enumerate(joints):
            if n == nt:
                a += float(g["finger_base_angles"][fi])
            a += q[j]
            p = p + L * np.array([math.cos(a), math.sin(a)])
        return p, a
    raise AssertionError("tip not found")


def test_planar_model_matches_independent_forward_kinematics(exchange, rng):
    robot = exchange.robot
    for _ in range(20):
        q = robot.random_configuration(rng)
        robot.update(q)
        for i, frame in enumerate(robot.finger_frames, start=1):
            p, R = robot.frame_pose(frame)
            p_ref, a_ref = _planar_fk(exchange, q, i)
            np.testing.assert_allclose(p, p_ref, atol=1e-12)
            np.testing.assert_allclose(
                R,
                [[math.cos(a_ref), -math.sin(a_ref)], [math.sin(a_ref), math.cos(a_ref)]],
                atol=1e-12,
            )


def _pose_vector(robot: RobotModel, frame: str, q: np.ndarray, R0: np.ndarray) -> np.ndarray:
    """Position and the rotation vector of R R0^T (small near q0): its derivative at q0 is
    the twist Jacobian."""
    robot.update(q)
    p, R = robot.frame_pose(frame)
    return np.concatenate([p, robot.space.orientation_error(R, R0)])


@pytest.mark.parametrize("which", ["planar", "spatial"])
def test_frame_jacobians_and_hessians_match_finite_differences(exchange, spatial_robot, rng, which):
    robot = exchange.robot if which == "planar" else spatial_robot
    for _ in range(5):
        q = robot.random_configuration(rng, margin=0.2)
        for frame in (*robot.finger_frames, *robot.palm_frames):
            robot.update(q, hessians=True)
            J = robot.frame_jacobian(frame)
            H = robot.frame_hessian(frame)
            R0 = robot.frame_pose(frame)[1].copy()
            J_fd = central_diff(lambda x, f=frame, R=R0: _pose_vector(robot, f, x, R), q)
            assert rel_err(J, J_fd) <= REL_TOL

            def jac(x: np.ndarray, frame: str = frame) -> np.ndarray:
                robot.update(x)
                return robot.frame_jacobian(frame)

            assert rel_err(H, central_diff(jac, q)) <= REL_TOL


def test_stacked_jacobian_is_eq_3(exchange, rng):
    robot = exchange.robot
    q = robot.random_configuration(rng)
    robot.update(q)
    J = robot.jacobian()
    assert J.shape == (4 * 3, 14)
    np.testing.assert_array_equal(J[3:6], robot.frame_jacobian("f2"))
    # each finger's rows only involve its own chain (trunk + finger joints)
    for i, f in enumerate(robot.finger_frames):
        others = np.setdiff1d(np.arange(14), robot.chain(f))
        assert np.all(J[3 * i : 3 * i + 3, others] == 0.0)
        assert robot.chain(f).size == 5


def _potential(model: pin.Model, q: np.ndarray) -> float:
    """Potential energy from body masses and centres of mass (independent of Pinocchio's
    gravity algorithms)."""
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    g = model.gravity.linear
    V = 0.0
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        com = data.oMi[j].act(inertia.lever)
        V -= inertia.mass * float(g @ com)
    return V


@pytest.mark.parametrize("which", ["planar", "spatial"])
def test_gravity_torques_are_the_gradient_of_the_potential(exchange, spatial_robot, rng, which):
    robot = exchange.robot if which == "planar" else spatial_robot
    for _ in range(5):
        q = robot.random_configuration(rng)
        grad = central_diff(lambda x: np.array([_potential(robot.model, x)]), q)[0]
        assert rel_err(robot.gravity(q), grad) <= REL_TOL


def test_planar_gravity_lies_in_the_plane(exchange):
    g = exchange.robot.model.gravity.linear
    assert g[2] == 0.0 and np.linalg.norm(g[:2]) == pytest.approx(9.81)


def test_twist_rows_follow_the_space(exchange, spatial_robot):
    assert exchange.robot.space is PLANAR and spatial_robot.space is SPATIAL
    exchange.robot.update(np.zeros(14))
    spatial_robot.update(np.zeros(11))
    assert exchange.robot.frame_jacobian("f1").shape == (3, 14)
    assert spatial_robot.frame_jacobian("tip").shape == (6, 11)
    assert spatial_robot.frame_pose("tip")[1].shape == (3, 3)


def test_unknown_frame_lists_the_valid_ones(exchange):
    with pytest.raises(InvalidFrameError, match="unknown frame 'f9'") as ei:
        exchange.robot.frame_id("f9")
    assert "f1" in ei.value.valid and "palm_right" in ei.value.valid


def test_wrong_configuration_shape(exchange):
    with pytest.raises(ShapeError, match=r"q should have shape \(14,\) but got \(13,\)"):
        exchange.robot.update(np.zeros(13))


def test_hessian_is_computed_on_demand_and_needs_a_configuration(spatial_robot):
    fresh = RobotModel(spatial_robot.model, SPATIAL, ["tip"])
    with pytest.raises(ModelError, match=r"update\(q\) first"):
        fresh.frame_hessian("tip")
    q = np.full(11, 0.1)
    fresh.update(q)
    H_lazy = fresh.frame_hessian("tip")
    spatial_robot.update(q, hessians=True)
    np.testing.assert_array_equal(H_lazy, spatial_robot.frame_hessian("tip"))


def test_planar_model_rejects_an_out_of_plane_joint():
    m = pin.Model()
    j = m.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j")
    m.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    m.addFrame(pin.Frame("tip", j, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ModelError, match="revolute joint about z"):
        RobotModel(m, PLANAR, ["tip"])


def test_dual_arm_hands_is_the_system_of_fig1():
    """Torso 3 + two arms of 7 + two hands of three 4-joint fingers: 41 active joints, six
    fingers whose chains (eq. 1) are torso, arm and finger (14 joints), two palms; the arms
    point away from the torso and the fingers curl towards the palm's +z."""
    from hqp_dex.robots import build_dual_arm_hands

    robot = build_dual_arm_hands()
    assert robot.nq == 41 and robot.space is SPATIAL
    assert robot.finger_frames == ("r_f1", "r_f2", "r_f3", "l_f1", "l_f2", "l_f3")
    assert robot.palm_frames == ("r_palm", "l_palm")
    names = robot.joint_names
    assert names[:3] == ("torso_j1", "torso_j2", "torso_j3")
    for f in robot.finger_frames:
        chain = [names[j] for j in robot.chain(f)]
        side = f[0]
        assert len(chain) == 14
        assert chain[:3] == ["torso_j1", "torso_j2", "torso_j3"]
        assert chain[3:10] == [f"{side}_arm_j{k}" for k in range(1, 8)]
        assert chain[10:] == [f"{f}_j{k}" for k in range(1, 5)]
    q = np.zeros(robot.nq)
    robot.update(q)
    (pr, Rr), (pl, _) = robot.frame_pose("r_palm"), robot.frame_pose("l_palm")
    reach = 0.31 + 0.4 + 0.39 + 0.078
    np.testing.assert_allclose(pr, [0.0, -0.25 - reach, 0.6], atol=1e-12)
    np.testing.assert_allclose(pl, [0.0, 0.25 + reach, 0.6], atol=1e-12)
    # a flexion of -90 deg of every phalanx of r_f1 curls it towards the palm's +z
    z_palm = Rr[:, 2]
    tip0 = robot.frame_pose("r_f1")[0]
    for k in (2, 3, 4):
        q[names.index(f"r_f1_j{k}")] = -0.5
    robot.update(q)
    tip1 = robot.frame_pose("r_f1")[0]
    assert (tip1 - tip0) @ z_palm > 0.03
    lo, hi = robot.lower[names.index("r_f1_j2")], robot.upper[names.index("r_f1_j2")]
    assert lo == pytest.approx(-np.radians(110)) and hi == pytest.approx(np.radians(20))


def test_dual_arm_hands_refuses_bad_dimensions():
    from hqp_dex.robots import build_dual_arm_hands

    with pytest.raises(ModelError, match="7 arm offsets"):
        build_dual_arm_hands(arm_offsets=(0.3, 0.4))
    with pytest.raises(ModelError, match="flexion_range"):
        build_dual_arm_hands(flexion_range=(1.0, 0.5))
    with pytest.raises(ModelError, match="phalanges"):
        build_dual_arm_hands(phalanx_lengths=(0.01, -0.04, 0.03, 0.02))
