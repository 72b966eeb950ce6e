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
#: (left) on the +y side, two fingers above the equator and the thumb below.
XI = {
    "r_f1": (-np.pi / 2 + 0.35, 0.3),
    "r_f2": (-np.pi / 2 - 0.35, 0.3),
    "r_f3": (-np.pi / 2, -0.5),
    "l_f1": (np.pi / 2 - 0.25, 0.3),
    "l_f2": (np.pi / 2 + 0.25, 0.3),
    "l_f3": (np.pi / 2, -0.5),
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
