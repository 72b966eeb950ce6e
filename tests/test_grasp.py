"""Grasps of several extended fingers: closure of the direct kinematics, eq. (14) along
closed-chain motions, and the classification of section 2.3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hqp_dex.contact import (
    ExtendedFinger,
    GraspState,
    GraspSystem,
    SoftPad,
    analyse_grasp,
    analyse_matrices,
)
from hqp_dex.contact.equilibrium import antipodal_pair, equilibrium_residuals
from hqp_dex.contact.grasp_analysis import null_space
from hqp_dex.exceptions import ChartDomainError, ConvergenceError, InvalidFrameError, ShapeError
from hqp_dex.robots import build_spatial_arm_finger
from hqp_dex.spaces import SPATIAL
from hqp_dex.surfaces import Ellipsoid, Superquadric


def test_closure_every_finger_implies_the_same_object_pose(exchange, rng):
    """Random object poses and contact variables around the case study's grasp: after placing
    the grasp, the direct kinematics of every extended finger returns the object pose."""
    sys_ = exchange.system
    sp = sys_.space
    base = exchange.grasp
    for _ in range(10):
        p_o = exchange.object_position + rng.uniform(-0.05, 0.05, 2)
        R_o = sp.rotation(np.array([rng.uniform(-0.1, 0.1)]))
        xi = base.eta[:, :1] + rng.uniform(-0.1, 0.1, (4, 1))
        dl = rng.uniform(0.0, 1e-3, 4)
        st = sys_.solve_grasp(p_o, R_o, xi, dl, base.q)
        k = sys_.evaluate(st)
        for i in range(4):
            np.testing.assert_allclose(k.p_o[i], p_o, atol=1e-9)
            np.testing.assert_allclose(k.R_o[i], R_o, atol=1e-9)
        # the contact points are where they were asked to be
        np.testing.assert_array_equal(st.eta[:, 0], xi[:, 0])


def test_closure_spatial_finger_chain(rng):
    robot = build_spatial_arm_finger()
    surface = Ellipsoid(0.05, 0.04, 0.03)
    finger = ExtendedFinger("tip", surface, "soft_finger", SoftPad())
    sys_ = GraspSystem(robot, [finger])
    q0 = np.array([0.2, 0.5, -0.1, -1.2, 0.3, 0.6, 0.1, 0.2, 0.4, 0.3, 0.2])
    robot.update(q0)
    tip, _ = robot.frame_pose("tip")
    for _ in range(5):
        R_o = SPATIAL.rotation(rng.normal(size=3) * 0.5)
        xi = np.array([[rng.uniform(-3, 3), rng.uniform(-1, 1)]])
        dl = np.array([rng.uniform(0, 2e-3)])
        # place the object so that the contact lies near the current tip
        g = surface.geometry(xi[0])
        p_o = (
            tip - R_o @ (g.c + (finger.pad.rest_length - dl[0]) * g.n) + rng.uniform(-0.02, 0.02, 3)
        )
        st = sys_.solve_grasp(p_o, R_o, xi, dl, q0)
        k = sys_.evaluate(st)
        np.testing.assert_allclose(k.p_o[0], p_o, atol=1e-9)
        np.testing.assert_allclose(k.R_o[0], R_o, atol=1e-9)


def test_eq14_closed_chain_motions_keep_the_grasp_closed(exchange, rng):
    """(q_dot, eta_dot, v_o) in null([J~, -W^T]) (eq. 14) keeps all fingers on one object pose
    to second order; a motion outside it opens the chain at first order."""
    sys_ = exchange.system
    st = exchange.grasp
    k = sys_.evaluate(st).copy()
    A = np.hstack([k.J_tilde, -k.W.T])
    N = null_space(A)
    assert N.shape[1] == 11 + 0  # 20 joint DOF - 9 constraints, the object twist follows

    def spread(direction: np.ndarray, h: float) -> float:
        s = st.copy()
        s.q = st.q + h * direction[: sys_.nq]
        sys_.set_passive(s, sys_.passive(st) + h * direction[sys_.nq : sys_.n_dof])
        kk = sys_.evaluate(s)
        return float(np.max(np.abs(kk.p_o - kk.p_o[0])))

    h = 1e-4
    for _ in range(3):
        d = N @ rng.normal(size=N.shape[1])
        d /= np.linalg.norm(d[: sys_.n_dof])
        assert spread(d, h) < 50 * h**2
    bad = rng.normal(size=sys_.n_dof + 3)
    bad -= N @ (N.T @ bad)
    bad /= np.linalg.norm(bad[: sys_.n_dof])
    assert spread(bad, h) > 1e-3 * h


def test_case_study_grasp_is_determinate_and_redundant_with_the_papers_counts(exchange):
    a = analyse_grasp(exchange.system, exchange.grasp)
    assert (a.n_active, a.n_passive, a.n_dof) == (14, 6, 20)
    assert (a.n_rows, a.object_dof, a.n_constraints, a.n_free) == (12, 3, 9, 11)
    assert a.determinate and not a.indeterminate
    assert a.redundant and a.classification == "determinate, redundant"
    assert a.finger_redundancy == (3, 3, 4, 4)  # 3x(5+n_eta) blocks of rank 3
    assert a.finger_chain_redundancy == (2, 2, 2, 2)  # 5 joints for 3 twist components
    assert a.passive_null == (0, 0, 0, 0)  # point contacts (section 2.3)


def test_case_study_holding_tips_are_antipodal(exchange):
    xi12 = exchange.grasp.eta[:2, :1]
    eps_f, eps_m = equilibrium_residuals(exchange.surface, xi12)
    assert eps_f < 1e-24 and eps_m < 1e-24
    n1, n2 = (exchange.surface.normal(x) for x in xi12)
    c1, c2 = (exchange.surface.chart(x) for x in xi12)
    np.testing.assert_allclose(n1, -n2, atol=1e-12)
    d = (c1 - c2) / np.linalg.norm(c1 - c2)
    assert abs(d[0] * n1[1] - d[1] * n1[0]) < 1e-12  # normals on the line through the points


def _box_fingers(contact: str):
    """Two fingers on opposite faces (+-x) of a box-like superquadric, as matrices."""
    box = Superquadric(0.1, 0.06, 0.04, 0.2, 0.2)
    pad = SoftPad()
    fingers = [ExtendedFinger(f"f{i}", box, contact, pad) for i in (1, 2)]
    R_o = np.eye(3)
    p_o = np.zeros(3)
    blocks = []
    for f, u in zip(fingers, (0.0, math.pi), strict=True):
        xi = np.array([u, 0.0])
        p_f = f.finger_frame_position(p_o, R_o, xi, 1e-3)
        R_f = R_o @ box.frame(xi)  # theta = 0
        blocks.append(f.kinematics(p_f, R_f, np.concatenate([xi, np.zeros(3)]), 1e-3))
    rng = np.random.default_rng(0)
    J = rng.normal(size=(12, 8))  # the active joints do not enter the indeterminacy
    chains = [np.arange(4), np.arange(4, 8)]
    return analyse_matrices(J, [b.J_eta for b in blocks], [b.G for b in blocks], chains)


def test_box_held_by_two_opposite_hard_fingers_is_indeterminate():
    """The paper's example (section 2.3): the box rotates about the line through the contacts
    while the fingers are locked."""
    a = _box_fingers("hard_friction")
    assert a.indeterminate and a.indeterminacy == 1
    twist = a.indeterminate_twists[0]
    np.testing.assert_allclose(np.abs(twist), [0, 0, 0, 1, 0, 0], atol=1e-9)


def test_box_held_by_two_opposite_soft_fingers_is_determinate():
    # soft fingers cannot twist about the normal: the rotation about the contact line is locked
    assert _box_fingers("soft_finger").determinate


def test_frictionless_contacts_leave_more_object_freedom():
    a = _box_fingers("hard_frictionless")
    # sliding on both faces: translations in y, z, rotations about x, y and z (5 twists)
    assert a.indeterminacy > 1


def test_antipodal_pair_search_and_failure(exchange):
    surf = exchange.surface
    pair = antipodal_pair(surf, [[1.5], [-1.8]])
    assert max(equilibrium_residuals(surf, pair)) < 1e-24
    with pytest.raises(ConvergenceError, match="antipodal"):
        antipodal_pair(surf, [[0.0], [0.3]], tol=1e-30)


def test_grasp_system_errors(exchange):
    with pytest.raises(InvalidFrameError):
        GraspSystem(
            exchange.robot, [ExtendedFinger("nope", exchange.surface, "hard_friction", SoftPad())]
        )
    bad = GraspState(np.zeros(13), np.zeros((4, 2)), np.zeros(4))
    with pytest.raises(ShapeError, match="q should have shape"):
        exchange.system.check_state(bad)
    with pytest.raises(ConvergenceError, match="grasp placement"):
        exchange.system.solve_grasp(
            np.array([10.0, 0.0]),
            np.eye(2),
            exchange.grasp.eta[:, :1],
            np.zeros(4),
            exchange.grasp.q,
            max_iter=50,
        )
    sp_bad = Ellipsoid(0.1, 0.1, 0.1)
    f = ExtendedFinger("tip", sp_bad, "hard_friction", SoftPad())
    robot = build_spatial_arm_finger()
    s = GraspSystem(robot, [f])
    with pytest.raises(ChartDomainError):
        s.check_state(GraspState(np.zeros(11), np.array([[0.0, 2.0, 0, 0, 0]]), np.zeros(1)))


_FIELDS = ("J", "J_eta", "J_delta_l", "G", "W", "J_tilde", "p_o", "contact_points", "normals")


def _fused_matches_evaluate(sys_, states) -> float:
    from hqp_dex.symbolic import BufferedFunction

    fused = BufferedFunction(sys_.closure_function())
    d = sys_.space.dim_p
    worst = 0.0
    for st in states:
        fused(st.q, st.eta, st.delta_l)
        k = sys_.evaluate(st)
        for name in _FIELDS:
            expected = getattr(k, name)
            # a one-column output is a vector buffer: compare in the field's own shape
            got = fused.output(name).reshape(expected.shape)
            worst = max(worst, float(np.abs(got - expected).max()))
        R = fused.output("R_o").reshape(sys_.N, d, d)
        worst = max(worst, float(np.abs(R - k.R_o).max()))
    return worst


def test_fused_closure_function_is_evaluate_in_one_call_planar(exchange, rng):
    """The one CasADi function of eqs. (14)-(15) (symbolic kinematics from the Pinocchio
    model, extended fingers) gives what the per-finger evaluation gives, off the grasp too."""
    sys_ = exchange.system
    base = exchange.grasp
    states = []
    for _ in range(10):
        st = base.copy()
        st.q = base.q + rng.uniform(-0.3, 0.3, sys_.nq)
        st.eta[:, 0] += rng.uniform(-0.2, 0.2, sys_.N)
        st.delta_l = rng.uniform(0.0, 2e-3, sys_.N)
        states.append(st)
    assert _fused_matches_evaluate(sys_, states) <= 1e-12


def test_fused_closure_function_spatial_contact_types(rng):
    """Spatial: one arm-finger chain with each of the three contact types (their passive
    joints differ: 5, 3 and 2 columns of ``J_eta``)."""
    robot = build_spatial_arm_finger()
    surface = Ellipsoid(0.05, 0.04, 0.03)
    for contact in ("hard_frictionless", "hard_friction", "soft_finger"):
        sys_ = GraspSystem(robot, [ExtendedFinger("tip", surface, contact, SoftPad())])
        states = [
            GraspState(
                q=rng.uniform(-1.0, 1.0, robot.nq),
                eta=np.array([[rng.uniform(-3, 3), rng.uniform(-1, 1), *rng.normal(size=3)]]),
                delta_l=np.array([rng.uniform(0, 2e-3)]),
            )
            for _ in range(5)
        ]
        assert _fused_matches_evaluate(sys_, states) <= 1e-12, contact
