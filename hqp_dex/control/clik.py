"""First stage: closed-loop inverse kinematics of the main task (eq. 15).

Over the active and passive joints ``q~ = (q_d, eta_d)`` of the fingers in the grasp,

    q~_dot = J~^+ G^T (v~_od + K_o e~_o) + N_o sigma,        N_o = I - J~^+ J~         (eq. 15)

with ``J~ = [J  J_eta]`` and ``G = diag(G_i)`` of eq. (14) evaluated at ``(q_d, eta_d, delta_l_d)``,
``v~_od`` the desired object twist stacked once per finger, ``e~_o = (e_o1, ..., e_oN)`` the errors
between the desired object pose and the pose implied by each extended finger (its direct
kinematics), ``K_o`` a positive gain and ``J~^+`` the right pseudo-inverse weighted by
``W = diag(w_q, w_eta)``: ``J~^+ = W^-1 J~^T (J~ W^-1 J~^T)^-1``. ``sigma`` is the
null-space velocity given by the secondary tasks (here: the approach of the free fingertips;
section 3.1 for the prioritised stack). The pad compressions follow the desired normal
forces, ``delta_l_d = f_d / k`` (section 2.3); the references are integrated by forward Euler at
the control rate.

Fingers join the grasp (:meth:`ClosedLoopIK.activate`) when their contact is established and
leave it when they release; the grasp systems of the finger sets used are built once.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.contact import ExtendedFinger, GraspKinematics, GraspState, GraspSystem
from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.spaces import rotation_vector

FloatArray = NDArray[np.float64]

__all__ = ["ClikTerms", "ClosedLoopIK", "pose_error"]


def pose_error(
    p_d: FloatArray, R_d: FloatArray, p: FloatArray, R: FloatArray, out: FloatArray
) -> FloatArray:
    """Object pose error ``e_o = (p_d - p, e_O)`` into ``out`` ``(t,)`` (position [m], then the
    orientation error [rad]: the wrapped angle difference in the plane, the rotation vector of
    ``R_d R^T`` in space)."""
    d = p_d.shape[0]
    out[:d] = p_d - p
    if d == 2:
        E = R_d @ R.T
        out[2] = math.atan2(E[1, 0], E[0, 0])
    else:
        out[3:] = rotation_vector(R_d @ R.T)
    return out


@dataclass
class ClikTerms:
    """The quantities of eq. (15) at one tick (views of buffers owned by the stage).

    Attributes:
        active: Indices of the fingers in the grasp.
        system: Their grasp system (eq. 14).
        J_tilde: ``[J  J_eta]``, ``(N t, nq + n_eta)``.
        J_pinv: Weighted right pseudo-inverse, ``(nq + n_eta, N t)``.
        N_o: Null-space projector ``I - J~^+ J~``, ``(nq + n_eta, nq + n_eta)``.
        e_o: Per-finger object pose errors, ``(N, t)``.
        main: The main-task velocity ``J~^+ G^T (v~_od + K_o e~_o)``, ``(nq + n_eta,)``.
        kinematics: The eq. (14) matrices the terms were computed from (``None`` without
            fingers in the grasp).
    """

    active: tuple[int, ...]
    system: GraspSystem | None
    J_tilde: FloatArray
    J_pinv: FloatArray
    N_o: FloatArray
    e_o: FloatArray
    main: FloatArray
    kinematics: GraspKinematics | None = None


class ClosedLoopIK:
    """First stage of the controller (eq. 15) over a robot and its extended fingers.

    Args:
        robot: The robot (its model is used for the references ``q_d``).
        fingers: All extended fingers of the task, in tip order; any subset is in the grasp.
        gain: ``K_o`` [1/s], scalar or per twist component ``(t,)``.
        weight_active: Diagonal of ``W`` for the active joints: a scalar, or one weight per
            joint ``(nq,)``.
        weight_passive: Diagonal of ``W`` for the passive joints.
        damping: Optional damping ``lambda`` of the inverse ``(J W^-1 J^T + lambda^2 I)^-1``
            (0: the exact pseudo-inverse of the paper).
    """

    def __init__(
        self,
        robot: RobotModel,
        fingers: Sequence[ExtendedFinger],
        *,
        gain: float | ArrayLike = 50.0,
        weight_active: float | ArrayLike = 1.0,
        weight_passive: float = 1.0,
        damping: float = 0.0,
    ) -> None:
        self.robot = robot
        self.fingers = tuple(fingers)
        self.space = robot.space
        t = self.space.dim_twist
        self.gain = np.broadcast_to(np.asarray(gain, dtype=np.float64), (t,)).copy()
        if np.any(self.gain <= 0):
            raise ModelError(f"CLIK gain K_o should be positive but got {self.gain.tolist()}")
        self.weight_active = np.broadcast_to(
            np.asarray(weight_active, dtype=np.float64), (robot.nq,)
        ).copy()
        if np.any(self.weight_active <= 0) or not weight_passive > 0:
            raise ModelError("CLIK weights should be positive")
        self.weight_passive = float(weight_passive)
        self.damping = float(damping)
        N = len(self.fingers)
        self.state = GraspState(
            q=np.zeros(robot.nq), eta=np.zeros((N, self.space.dim_eta)), delta_l=np.zeros(N)
        )
        self.active: tuple[int, ...] = ()
        self._systems: dict[tuple[tuple[int, int], ...], GraspSystem] = {}
        self.backend = "python"
        self._robot_only = np.zeros((0, robot.nq))
        self.e_o = np.full((N, t), np.nan)

    # ------------------------------------------------------------------ set-up

    def prepare(self, finger_sets: Sequence[Sequence[int]]) -> None:
        """Build the grasp systems of the finger sets the task will use (set-up time)."""
        for s in finger_sets:
            self._system(tuple(sorted(s)))

    def _system(self, active: tuple[int, ...]) -> GraspSystem:
        key = tuple((i, id(self.fingers[i])) for i in active)
        sys_ = self._systems.get(key)
        if sys_ is None:
            sys_ = GraspSystem(self.robot, [self.fingers[i] for i in active])
            if self.backend != "python":
                sys_.use_backend(self.backend)
            self._systems[key] = sys_
        return sys_

    def use_backend(self, backend: str) -> None:
        """Evaluate the grasp systems' eq. (14) matrices by ``backend``
        (:meth:`GraspSystem.use_backend`), those built so far and those to come."""
        for sys_ in self._systems.values():
            sys_.use_backend(backend)
        self.backend = backend

    def set_finger(self, i: int, finger: ExtendedFinger) -> None:
        """Replace finger ``i`` (e.g. the same finger with another contact type). Its full
        contact variables are kept, so the references do not jump; which of them are passive
        joints follows the new contact type."""
        if finger.frame != self.fingers[i].frame:
            raise ModelError(
                f"finger {i}: expected frame {self.fingers[i].frame!r} but got {finger.frame!r}"
            )
        fingers = list(self.fingers)
        fingers[i] = finger
        self.fingers = tuple(fingers)
        if self.active:
            self._system(self.active)

    def reset(
        self, q_d: ArrayLike, eta_d: ArrayLike, delta_l_d: ArrayLike, active: Sequence[int]
    ) -> None:
        """Set the references and the fingers in the grasp."""
        N = len(self.fingers)
        self.state.q[:] = as_array("q_d", q_d, (self.robot.nq,))
        self.state.eta[:] = as_array("eta_d", eta_d, (N, self.space.dim_eta))
        self.state.delta_l[:] = as_array("delta_l_d", delta_l_d, (N,))
        self.active = tuple(sorted(int(i) for i in active))
        self._system(self.active)

    def activate(self, i: int, eta_full: ArrayLike, delta_l: float) -> None:
        """Finger ``i`` joins the grasp with contact variables ``eta_full`` and compression."""
        self.state.eta[i] = as_array("eta_full", eta_full, (self.space.dim_eta,))
        self.state.delta_l[i] = float(delta_l)
        self.active = tuple(sorted({*self.active, int(i)}))
        self._system(self.active)

    def deactivate(self, i: int) -> None:
        """Finger ``i`` leaves the grasp (its passive joints are no longer integrated)."""
        self.active = tuple(k for k in self.active if k != i)
        self.e_o[i] = np.nan
        self._system(self.active)

    @property
    def system(self) -> GraspSystem | None:
        """The grasp system of the fingers currently in the grasp (``None`` if none)."""
        return self._system(self.active) if self.active else None

    # ------------------------------------------------------------------ per tick

    def terms(self, p_d: FloatArray, R_d: FloatArray, v_od: FloatArray) -> ClikTerms:
        """Evaluate eq. (15) at the current references for the desired object pose and twist."""
        nq = self.robot.nq
        sys_ = self.system
        t = self.space.dim_twist
        if sys_ is None:
            eye = np.eye(nq)
            return ClikTerms(
                (), None, self._robot_only, np.zeros((nq, 0)), eye, self.e_o, np.zeros(nq)
            )
        sub = self._substate()
        k = sys_.evaluate(sub)
        Jt = k.J_tilde
        n = Jt.shape[1]
        w = self.inverse_weights(n)
        rhs = np.empty(sys_.N * t)
        e = np.empty(t)
        for a, i in enumerate(self.active):
            pose_error(p_d, R_d, k.p_o[a], k.R_o[a], e)
            self.e_o[i] = e
            G = k.G[a * t : (a + 1) * t, a * t : (a + 1) * t]
            rhs[a * t : (a + 1) * t] = G.T @ (v_od + self.gain * e)
        JW = Jt * w  # J W^-1
        A = JW @ Jt.T
        if self.damping > 0:
            A[np.diag_indices_from(A)] += self.damping**2
        J_pinv: FloatArray = np.asarray(np.linalg.solve(A, JW).T, dtype=np.float64)
        N_o: FloatArray = np.eye(n) - J_pinv @ Jt
        return ClikTerms(self.active, sys_, Jt, J_pinv, N_o, self.e_o, J_pinv @ rhs, k)

    def inverse_weights(self, n: int) -> FloatArray:
        """Diagonal of ``W^-1`` over ``q~`` of size ``n`` (``nq`` active, then passive)."""
        w = np.empty(n)
        w[: self.robot.nq] = 1.0 / self.weight_active
        w[self.robot.nq :] = 1.0 / self.weight_passive
        return w

    def integrate(self, qtilde_dot: FloatArray, dt: float) -> None:
        """Advance the references: ``q_d += dt q_dot_d`` and the passive joints of the grasp."""
        nq = self.robot.nq
        self.state.q += dt * qtilde_dot[:nq]
        sys_ = self.system
        if sys_ is not None:
            sub = self._substate()
            sys_.set_passive(sub, sys_.passive(sub) + dt * qtilde_dot[nq:])
            self.state.eta[list(self.active)] = sub.eta

    def _substate(self) -> GraspState:
        """The state of the fingers in the grasp, in the order of their grasp system (rows of
        ``eta`` and ``delta_l`` of the active fingers; ``q`` shared)."""
        idx = list(self.active)
        return GraspState(q=self.state.q, eta=self.state.eta[idx], delta_l=self.state.delta_l[idx])

    def grasp_kinematics(self) -> GraspKinematics | None:
        """Eq. (14) matrices of the fingers in the grasp at the current references."""
        sys_ = self.system
        return None if sys_ is None else sys_.evaluate(self._substate())
