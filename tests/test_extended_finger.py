"""Extended-finger kinematics (eqs. 4-13): eq. (12) along smooth motions by finite
differences, the grasp matrix, the passive-joint Jacobians, the inverse relation, and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fd import REL_TOL, central_diff, rel_err

from hqp_dex.contact import ContactType, ExtendedFinger, SoftPad
from hqp_dex.exceptions import UnknownContactTypeError
from hqp_dex.robots import build_spatial_arm_finger
from hqp_dex.spaces import PLANAR, SPATIAL, rotation_matrix, rotation_vector, skew
from hqp_dex.surfaces import FourierStarCurve, Superquadric

CONTACTS = [c.value for c in ContactType]
ALL_SURFACES = [
    "star",
    "star_nonconvex",
    "ellipse",
    "sphere",
    "ellipsoid",
    "superquadric",
    "superquadric_round",
    "superquadric_uneven",
]


@pytest.fixture(scope="module")
def spatial_robot():
    return build_spatial_arm_finger()


@pytest.fixture(scope="module")
def dual_robot():
    from hqp_dex.robots import build_dual_arm_hands

    return build_dual_arm_hands()


def _cases(exchange, spatial_robot, dual_robot=None):
    from conftest import UNEVEN

    cases = {
        "planar": (exchange.robot, "f3", exchange.surface),
        "spatial": (spatial_robot, "tip", Superquadric(0.06, 0.05, 0.04, 0.6, 0.8)),
    }
    if dual_robot is not None:  # a thumb of the bimanual system on the uneven object
        cases["dual"] = (dual_robot, "l_f3", UNEVEN)
    return cases


def _object_twist(space, k_plus, k_minus, h):
    """Twist (o_dot, w) of the object pose implied by the finger, by central differences."""
    v = (k_plus.p_o - k_minus.p_o) / (2 * h)
    E = k_plus.R_o @ k_minus.R_o.T
    w = space.orientation_error(E, np.eye(space.dim_p)) / (2 * h)
    return np.concatenate([v, w])


@pytest.mark.parametrize("which", ["planar", "spatial", "dual"])
@pytest.mark.parametrize("contact", CONTACTS)
def test_eq12_holds_along_smooth_motions(exchange, spatial_robot, dual_robot, rng, which, contact):
    """J_f q_dot + J_eta eta_dot + J_delta_l delta_l_dot = G^T v_o (eq. 12), with v_o the
    twist of the object pose given by the finger's direct kinematics (``dual``: a thumb of the
    41-joint bimanual system of Fig. 1 on the uneven superquadric)."""
    robot, frame, surface = _cases(exchange, spatial_robot, dual_robot)[which]
    finger = ExtendedFinger(frame, surface, contact, SoftPad())
    sp = robot.space
    h = 1e-6
    for _ in range(8):
        q0 = robot.random_configuration(rng, margin=0.3)
        qd = rng.normal(size=robot.nq)
        e0 = np.concatenate([rng.uniform(-2, 2, sp.dim_xi), rng.uniform(-1, 1, sp.dim_theta)])
        if not sp.is_planar:
            e0[1] = rng.uniform(-1.0, 1.0)
        ed = rng.normal(size=sp.dim_eta)
        ed[finger.fixed] = 0.0  # constant contact variables of this contact type
        dl0, dld = 1e-3, rng.normal() * 1e-3

        def kin(t: float, q0=q0, qd=qd, e0=e0, ed=ed, dl0=dl0, dld=dld):
            robot.update(q0 + t * qd)
            p, R = robot.frame_pose(frame)
            return finger.kinematics(p, R, e0 + t * ed, dl0 + t * dld)

        robot.update(q0)
        J_f = robot.frame_jacobian(frame)
        k0 = kin(0.0)
        v_o = _object_twist(sp, kin(h), kin(-h), h)
        lhs = J_f @ qd + k0.J_eta @ ed[finger.varying] + k0.J_delta_l * dld
        assert rel_err(lhs, k0.G.T @ v_o) <= REL_TOL


@pytest.mark.parametrize("name", ALL_SURFACES)
def test_every_contact_variable_column_matches_finite_differences(
    exchange, spatial_robot, surfaces, rng, name
):
    """Column j of J_eta_full is the velocity of the extended finger's end (the finger frame)
    relative to the object, for a unit rate of contact variable j: with the finger locked,
    J_eta_full e_j = G^T v_o(e_j). On every surface, in both spaces."""
    surface = surfaces[name]
    robot, frame = (exchange.robot, "f3") if surface.space is PLANAR else (spatial_robot, "tip")
    finger = ExtendedFinger(frame, surface, "hard_frictionless", SoftPad())
    sp = robot.space
    robot.update(robot.random_configuration(rng, margin=0.3))
    p, R = robot.frame_pose(frame)
    eta = np.concatenate([rng.uniform(-2, 2, sp.dim_xi), rng.uniform(-1, 1, sp.dim_theta)])
    if not sp.is_planar:
        eta[1] = 0.4
    k = finger.kinematics(p, R, eta, 2e-3)
    h = 1e-6
    for j in range(sp.dim_eta):
        d = np.zeros(sp.dim_eta)
        d[j] = h
        v_o = _object_twist(
            sp, finger.kinematics(p, R, eta + d, 2e-3), finger.kinematics(p, R, eta - d, 2e-3), h
        )
        assert rel_err(k.J_eta_full[:, j], k.G.T @ v_o) <= REL_TOL
    v_o = _object_twist(
        sp, finger.kinematics(p, R, eta, 2e-3 + h), finger.kinematics(p, R, eta, 2e-3 - h), h
    )
    assert rel_err(k.J_delta_l, k.G.T @ v_o) <= REL_TOL
    # J_eta keeps the varying columns only
    np.testing.assert_array_equal(k.J_eta, k.J_eta_full[:, finger.varying])


@pytest.mark.parametrize("which", ["planar", "spatial"])
def test_grasp_matrix_maps_the_object_twist_to_the_finger_frame_point(
    exchange, spatial_robot, rng, which
):
    """G^T v_o is the twist of the finger-frame origin rigidly attached to the object."""
    robot, frame, surface = _cases(exchange, spatial_robot)[which]
    finger = ExtendedFinger(frame, surface, "hard_friction", SoftPad())
    sp = robot.space
    robot.update(robot.random_configuration(rng, margin=0.3))
    p, R = robot.frame_pose(frame)
    eta = np.concatenate([rng.uniform(-2, 2, sp.dim_xi), rng.uniform(-1, 1, sp.dim_theta)])
    if not sp.is_planar:
        eta[1] = -0.5
    k = finger.kinematics(p, R, eta, 1e-3)
    r = p - k.p_o  # lever arm o_f - o_o

    def attached(delta: np.ndarray) -> np.ndarray:
        dp, dw = delta[: sp.dim_p], delta[sp.dim_p :]
        Rd = sp.rotation(dw)
        return np.concatenate([k.p_o + dp + Rd @ r, dw])

    J_fd = central_diff(attached, np.zeros(sp.dim_twist))
    assert rel_err(k.G.T, J_fd) <= REL_TOL
    # G = [[I, 0], [X(r), I]] with X(r) = S(r) in 3-D and [-r_y, r_x] in 2-D
    X = skew(r) if sp is SPATIAL else np.array([[-r[1], r[0]]])
    np.testing.assert_allclose(k.G[sp.dim_p :, : sp.dim_p], X, atol=1e-14)
    assert np.linalg.matrix_rank(k.G) == sp.dim_twist


def test_paper_printed_G_delta_l_sign_would_violate_eq12(exchange, rng):
    """The block (delta_l - l) S(R_o n) printed after eq. (11) gives the lever arm
    c - (l - delta_l) n; with it eq. (12) fails by (l - delta_l) |w_o| (documented correction)."""
    robot, surface = exchange.robot, exchange.surface
    finger = ExtendedFinger("f1", surface, "hard_frictionless", SoftPad())
    robot.update(robot.random_configuration(rng, margin=0.3))
    p, R = robot.frame_pose("f1")
    eta = np.array([0.7, 0.2])
    k = finger.kinematics(p, R, eta, 1e-3)
    rho = finger.pad.rest_length - 1e-3
    n = k.normal
    G_paper = k.G.copy()
    G_paper[2, :2] -= 2 * rho * np.array([-n[1], n[0]])
    v_o = np.array([0.0, 0.0, 1.0])  # pure rotation of the object
    assert np.linalg.norm((k.G - G_paper).T @ v_o) == pytest.approx(2 * rho, rel=1e-12)


@pytest.mark.parametrize("which", ["planar", "spatial"])
def test_contact_variables_invert_the_direct_kinematics(exchange, spatial_robot, rng, which):
    robot, frame, surface = _cases(exchange, spatial_robot)[which]
    finger = ExtendedFinger(frame, surface, "soft_finger", SoftPad())
    sp = robot.space
    for _ in range(5):
        robot.update(robot.random_configuration(rng, margin=0.3))
        p, R = robot.frame_pose(frame)
        eta = np.concatenate([rng.uniform(-2, 2, sp.dim_xi), rng.uniform(-1, 1, sp.dim_theta)])
        if not sp.is_planar:
            eta[1] = rng.uniform(-1, 1)
        dl = float(rng.uniform(0, 4e-3))
        p_o, R_o = finger.direct_kinematics(p, R, eta, dl)
        eta_back, dl_back = finger.contact_variables(p, R, p_o, R_o)
        assert dl_back == pytest.approx(dl, abs=1e-12)
        np.testing.assert_allclose(
            surface.wrap(eta_back[: sp.dim_xi]), surface.wrap(eta[: sp.dim_xi]), atol=1e-9
        )
        p_back, R_back = finger.direct_kinematics(p, R, eta_back, dl_back)
        np.testing.assert_allclose(R_back, R_o, atol=1e-9)
        np.testing.assert_allclose(p_back, p_o, atol=1e-9)
        p_f = finger.finger_frame_position(p_o, R_o, eta[: sp.dim_xi], dl)
        np.testing.assert_allclose(p_f, p, atol=1e-12)


def test_varying_masks_of_the_contact_types():
    assert ContactType.HARD_FRICTIONLESS.varying_mask(SPATIAL).tolist() == [True] * 5
    assert ContactType.HARD_FRICTION.varying_mask(SPATIAL).tolist() == [
        False,
        False,
        True,
        True,
        True,
    ]
    assert ContactType.SOFT_FINGER.varying_mask(SPATIAL).tolist() == [
        False,
        False,
        True,
        True,
        False,
    ]
    assert ContactType.HARD_FRICTIONLESS.varying_mask(PLANAR).tolist() == [True, True]
    # planar: the contact angle is a swing, so a soft finger is a hard finger with friction
    assert ContactType.SOFT_FINGER.varying_mask(PLANAR).tolist() == [False, True]
    assert ContactType.HARD_FRICTION.has_friction and not ContactType.HARD_FRICTIONLESS.has_friction


def test_unknown_contact_type_lists_the_valid_ones():
    surface = FourierStarCurve(0.3)
    with pytest.raises(UnknownContactTypeError, match="'sticky'") as ei:
        ExtendedFinger("f1", surface, "sticky", SoftPad())
    assert set(ei.value.valid) == set(CONTACTS)
    assert isinstance(ei.value, KeyError)


def test_pad_compression_is_force_over_stiffness():
    pad = SoftPad()
    assert pad.compression_for_force(20.0) == pytest.approx(20.0 / 5e4)
    assert pad.max_force == pytest.approx(250.0)
    with pytest.raises(ValueError, match="beyond its rest length"):
        pad.compression_for_force(300.0)
    with pytest.raises(ValueError, match=">= 0 N"):
        pad.compression_for_force(-1.0)
    with pytest.raises(ValueError, match="stiffness should be positive"):
        SoftPad(stiffness=0.0)


def test_rotation_helpers_are_inverse():
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0, 3.1) / np.linalg.norm(w)  # unique below pi
        np.testing.assert_allclose(rotation_vector(rotation_matrix(w)), w, atol=1e-10)
    w = np.array([0.0, 0.0, math.pi - 1e-9])
    np.testing.assert_allclose(np.abs(rotation_vector(rotation_matrix(w))), np.abs(w), atol=1e-6)
