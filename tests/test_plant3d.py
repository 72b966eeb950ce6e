"""The spatial plant (``hqp_dex.sim.plant3d``): the free object's Newton-Euler motion against
its conservation laws and the exact free fall, the pad force of eq. (4), Coulomb stick and
slip in the tangent plane and the soft finger's torsional friction, and the errors.

The test robot is a Cartesian fingertip (three prismatic joints and a rotation about ``x``)
beside a heavy sphere, at its equator (the chart's poles are on ``z``), so that the contact's
normal is ``+x`` and the expected forces follow by hand."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from hqp_dex.contact import SoftPad
from hqp_dex.exceptions import ModelError, NonFiniteError
from hqp_dex.robots import RobotModel
from hqp_dex.sim.plant3d import SpatialObject, SpatialPlant, SpatialTip, quaternion_matrix
from hqp_dex.spaces import SPATIAL, rotation_matrix
from hqp_dex.surfaces import Ellipse, Sphere

R_SPHERE = 0.1
PAD = SoftPad()  # l = 5 mm, k = 5e4 N/m, d = 5 N s/m
DT = 2e-3


def cartesian_tip(mass: float = 1.0) -> RobotModel:
    model = pin.Model()
    model.name = "cartesian_tip"
    model.gravity = pin.Motion.Zero()
    parent = 0
    for k, joint in enumerate((pin.JointModelPX(), pin.JointModelPY(), pin.JointModelPZ())):
        parent = model.addJoint(parent, joint, pin.SE3.Identity(), f"p{k}")
        model.appendBodyToJoint(
            parent, pin.Inertia(mass, np.zeros(3), 1e-3 * np.eye(3)), pin.SE3.Identity()
        )
    parent = model.addJoint(parent, pin.JointModelRX(), pin.SE3.Identity(), "rx")
    model.appendBodyToJoint(
        parent, pin.Inertia(0.1, np.zeros(3), 1e-3 * np.eye(3)), pin.SE3.Identity()
    )
    model.addFrame(pin.Frame("tip", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return RobotModel(model, SPATIAL, ["tip"])


def _plant(tip: SpatialTip, *, mass: float = 1e6, gravity=(0.0, 0.0, 0.0)) -> SpatialPlant:
    obj = SpatialObject(Sphere(R_SPHERE), mass, mass * 4e-3 * np.eye(3))
    return SpatialPlant(cartesian_tip(), obj, [tip], gravity=gravity)


def _touching(delta: float) -> np.ndarray:
    """The tip beside the sphere on ``+x``, its pad compressed by ``delta``."""
    return np.array([R_SPHERE + PAD.rest_length - delta, 0.0, 0.0, 0.0])


def test_free_body_conserves_momentum_and_falls_exactly():
    """No contact: torque-free rotation of an asymmetric body keeps its world angular
    momentum and kinetic energy (RK4 at 2 ms, 1 s) and a unit quaternion; the centre falls
    as p0 + v0 t + g t^2 / 2 (exact for RK4)."""
    R0 = rotation_matrix(np.array([0.3, -0.5, 0.2]))
    inertia = R0 @ np.diag([0.01, 0.02, 0.035]) @ R0.T
    obj = SpatialObject(Sphere(R_SPHERE), 2.0, inertia)
    g = np.array([0.0, 0.0, -9.81])
    plant = SpatialPlant(cartesian_tip(), obj, [], gravity=g)
    w0, v0, p0 = np.array([3.0, 0.4, -1.5]), np.array([0.2, 0.0, 1.0]), np.array([1.0, 2.0, 3.0])
    plant.reset(np.zeros(4), p0, np.eye(3), twist=np.concatenate([v0, w0]))
    L0 = inertia @ w0
    E0 = 0.5 * w0 @ inertia @ w0
    for _ in range(500):
        plant.step(np.zeros(4), DT)
    p, R = plant.object_pose
    w = plant.object_twist[3:]
    I_w = R @ inertia @ R.T
    assert np.linalg.norm(I_w @ w - L0) <= 1e-6 * np.linalg.norm(L0)
    assert abs(0.5 * w @ I_w @ w - E0) <= 1e-6 * E0
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.norm(plant.x[7:11]) - 1.0) <= 1e-15
    t = 1.0
    np.testing.assert_allclose(p, p0 + v0 * t + 0.5 * g * t * t, rtol=0, atol=1e-11)
    # the orientation's drift is RK4's: against a fine-step run, 1e-8
    fine = SpatialPlant(cartesian_tip(), obj, [], gravity=g)
    fine.reset(np.zeros(4), p0, np.eye(3), twist=np.concatenate([v0, w0]))
    for _ in range(5000):
        fine.step(np.zeros(4), DT / 10)
    assert np.abs(fine.object_pose[1] - R).max() <= 1e-7


def test_pad_force_is_eq4_along_the_normal():
    plant = _plant(SpatialTip("tip", PAD))
    plant.reset(_touching(1e-3), np.zeros(3), np.eye(3))
    cs = plant.contacts()
    assert cs.in_contact[0]
    assert cs.force_normal[0] == pytest.approx(PAD.stiffness * 1e-3, rel=1e-9)
    np.testing.assert_allclose(cs.normals[0], [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(cs.points[0], [R_SPHERE, 0.0, 0.0], atol=1e-9)
    assert cs.delta_l[0] == pytest.approx(1e-3, abs=1e-9)
    np.testing.assert_array_equal(cs.force_tangential[0], 0.0)
    plant.reset(_touching(-1e-3), np.zeros(3), np.eye(3))  # 1 mm out of reach
    assert not plant.contacts().in_contact[0] and plant.contacts().force_normal[0] == 0.0


def _push(plant: SpatialPlant, tau: np.ndarray, seconds: float) -> None:
    for _ in range(round(seconds / DT)):
        plant.step(tau, DT)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, -0.8)])
def test_coulomb_friction_sticks_inside_the_cone_and_slips_at_it(direction):
    """Pressed with 50 N, mu = 0.5: a tangential push of 20 N is held (the tip settles, the
    friction balances it); 30 N slides the tip, the friction at mu f_n."""
    mu, f_z = 0.5, 50.0
    d = np.array([0.0, *direction])  # tangential: in the (y, z) plane
    plant = _plant(SpatialTip("tip", PAD, friction=mu, tangential_damping=200.0))
    plant.reset(_touching(f_z / PAD.stiffness), np.zeros(3), np.eye(3))
    hold = np.array([-f_z, *(20.0 * d[1:]), 0.0])
    _push(plant, hold, 0.4)
    cs = plant.contacts()
    assert not cs.slipping[0]
    # the tip is at rest: the contact force balances the push (the normal tilts a little as
    # the contact point moves on the sphere; the friction force stays in its tangent plane)
    F = cs.force_normal[0] * cs.normals[0] + cs.force_tangential[0]
    # (to 0.2 N: the paper's pad, 5 N s/m on 3 kg of slides, rings along the normal)
    np.testing.assert_allclose(F, [f_z, *(-20.0 * d[1:])], atol=0.2)
    assert abs(cs.force_tangential[0] @ cs.normals[0]) <= 1e-9
    assert np.linalg.norm(cs.force_tangential[0]) < mu * cs.force_normal[0]
    x_held = plant.q[1:3].copy()
    _push(plant, hold, 0.2)
    # it sticks: within 20 um (the stick spring holds 20 N at 0.4 mm; the ringing pad moves
    # the contact point by micrometres)
    assert np.abs(plant.q[1:3] - x_held).max() <= 2e-5
    slide = np.array([-f_z, *(30.0 * d[1:]), 0.0])
    _push(plant, slide, 0.05)  # (a short slide: the contact stays near the equator)
    cs = plant.contacts()
    assert cs.slipping[0]
    assert np.linalg.norm(cs.force_tangential[0]) == pytest.approx(
        mu * cs.force_normal[0], rel=1e-9
    )
    moved = plant.q[1:3] - x_held
    assert moved @ d[1:] > 1e-3  # (not exactly along d: the slides along y and z carry
    # different masses)


def test_soft_finger_torsion_sticks_and_slips():
    """A soft finger (mu_r = 5 mm) pressed with 50 N holds a torque of 0.2 N m about the
    normal (below mu_r f_n = 0.25 N m), and twists under 0.3 N m with the torsion at its
    limit; a hard finger (mu_r = 0) transmits none."""
    f_z = 50.0
    tip = SpatialTip("tip", PAD, friction=0.5, torsion_friction=5e-3, torsion_damping=0.15)
    plant = _plant(tip)
    plant.reset(_touching(f_z / PAD.stiffness), np.zeros(3), np.eye(3))
    _push(plant, np.array([-f_z, 0.0, 0.0, 0.2]), 0.4)
    cs = plant.contacts()
    assert not cs.twisting[0]
    assert cs.torsion[0] == pytest.approx(-0.2, abs=1e-3)
    angle = plant.q[3]
    _push(plant, np.array([-f_z, 0.0, 0.0, 0.2]), 0.2)
    assert abs(plant.q[3] - angle) <= 2e-5  # held (the twist spring: 0.04 rad at 0.2 N m)
    _push(plant, np.array([-f_z, 0.0, 0.0, 0.3]), 0.2)
    cs = plant.contacts()
    assert cs.twisting[0]
    assert abs(cs.torsion[0]) == pytest.approx(5e-3 * cs.force_normal[0], rel=1e-9)
    assert plant.q[3] - angle > 0.1
    hard = _plant(SpatialTip("tip", PAD, friction=0.5))
    hard.reset(_touching(f_z / PAD.stiffness), np.zeros(3), np.eye(3))
    _push(hard, np.array([-f_z, 0.0, 0.0, 0.01]), 0.1)
    assert hard.contacts().torsion[0] == 0.0 and hard.q[3] > 0.0


def test_object_pushed_by_a_tip_gets_the_opposite_wrench():
    """A light object (1 kg) pushed at its side by the pad: its centre accelerates with
    -f_n / m along the normal and it does not rotate (the force passes through the centre)."""
    plant = _plant(SpatialTip("tip", PAD), mass=1.0)
    plant.reset(_touching(1e-3), np.zeros(3), np.eye(3))
    f = plant.contacts().force_normal[0]
    plant.step(np.zeros(4), 1e-5)
    a = plant.object_twist[:3] / 1e-5
    np.testing.assert_allclose(a, [-f / 1.0, 0.0, 0.0], rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(plant.object_twist[3:], 0.0, atol=1e-12)


def test_errors_are_typed_and_named():
    with pytest.raises(ModelError, match="planar surface"):
        SpatialObject(Ellipse(0.1, 0.05), 1.0, np.eye(3))
    with pytest.raises(ModelError, match="positive definite"):
        SpatialObject(Sphere(0.1), 1.0, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(ModelError, match="mass"):
        SpatialObject(Sphere(0.1), 0.0, np.eye(3))
    with pytest.raises(ModelError, match="torsion_friction"):
        SpatialTip("tip", PAD, friction=0.5, torsion_friction=-1.0)
    obj = SpatialObject(Sphere(0.1), 1.0, np.eye(3))
    from conftest import one_finger_gripper

    planar = one_finger_gripper()
    with pytest.raises(ModelError, match="spatial robot"):
        SpatialPlant(planar, obj, [])
    plant = _plant(SpatialTip("tip", PAD))
    plant.reset(_touching(1e-3), np.zeros(3), np.eye(3))
    x = plant.x.copy()
    with pytest.raises(NonFiniteError):
        plant.step(np.array([np.nan, 0.0, 0.0, 0.0]), DT)
    np.testing.assert_array_equal(plant.x, x)
    with pytest.raises(ModelError, match="rotation"):
        plant.reset(np.zeros(4), np.zeros(3), 2.0 * np.eye(3))
    assert np.allclose(
        quaternion_matrix([math.cos(0.5), 0.0, 0.0, math.sin(0.5)]),
        rotation_matrix(np.array([0.0, 0.0, 1.0])),
    )


def test_a_free_tip_above_a_pole_of_the_chart_gets_no_force_and_a_touch_there_is_an_error(
    monkeypatch,
):
    """The chart is singular at its poles (v = +-pi/2): the robust search for a tip straight
    above one stops there. A free tip takes a point just inside the pole (it sets no force);
    a tip in contact there cannot be placed and is a ModelError (the loop stops safely)."""
    from conftest import UNEVEN

    from hqp_dex.contact import SoftPad
    from hqp_dex.exceptions import ModelError
    from hqp_dex.robots import build_dual_arm_hands
    from hqp_dex.sim.plant3d import SpatialObject, SpatialPlant, SpatialTip

    robot = build_dual_arm_hands()
    plant = SpatialPlant(
        robot, SpatialObject(UNEVEN, 0.3, 1.2e-3 * np.eye(3)), [SpatialTip("r_f1", SoftPad())]
    )
    import hqp_dex.sim.plant3d as plant3d
    from hqp_dex.exceptions import ChartDomainError

    def search_at_the_pole(surface, projector, xi0, p, **kw):  # type: ignore[no-untyped-def]
        raise ChartDomainError(surface.name, [0.0, np.pi / 2], surface.domain_description())

    monkeypatch.setattr(plant3d, "warm_closest_point", search_at_the_pole)
    above = np.array([0.0, 0.0, 0.3])
    plant._xi[0] = (0.3, 1.2)
    xi, _, n, sd = plant._project(above, 0, robust=True)
    assert sd > 0.1 and abs(xi[1]) < np.pi / 2 and n[2] > 0.99
    top = float(np.linalg.norm(UNEVEN.chart(np.array([0.0, np.pi / 2 - 1e-4]))))
    with pytest.raises(ModelError, match="pole of the chart"):
        plant._at_pole(np.array([0.0, 0.0, top - 1e-3]), 0)
