"""Symbolic (CasADi) kinematics and gravity derived from a Pinocchio model.

The Pinocchio model stays the one source of truth of a robot: :class:`SymbolicKinematics`
walks its kinematic tree (each joint's parent, placement ``jointPlacements[j]``, type and
axis; each frame's parent joint and placement) and composes the same rigid transforms as
Pinocchio's forward kinematics, as CasADi ``SX`` expressions of ``q``:

- the frame placements ``(o_{f}, R_{f})`` (section 2.1);
- the frame Jacobians ``J_f`` of eq. (2) in the base frame (Pinocchio's
  ``LOCAL_WORLD_ALIGNED``: rows ``(o_dot, w)``), built column by column from the joint axes
  (revolute: ``(a_j x (o_f - o_j), a_j)``; prismatic: ``(a_j, 0)``), and their stack ``J`` of
  eq. (3);
- the kinematic Hessians ``dJ_f/dq`` (the manipulability gradient of eq. 31 needs them), by
  CasADi's automatic differentiation of ``J_f``;
- the gravity torques ``g(q)`` of eq. (16), as the gradient of the potential energy
  ``U(q) = -sum_b m_b g . c_b(q)`` (``c_b`` the centre of mass of body ``b``);
- the joint-space inertia ``M(q)`` of eq. (16) (the second stage's inertial feedforward, the
  plant's dynamics), summed over the bodies from their centre-of-mass and angular Jacobians.

The pip wheel of Pinocchio (``pin``) has no ``pinocchio.casadi``; this module needs only the
model's data. The supported joints are the one-degree-of-freedom revolute and prismatic ones
(``RX``, ``RY``, ``RZ``, ``RevoluteUnaligned``, ``PX``, ``PY``, ``PZ``,
``PrismaticUnaligned``), the joints :class:`~hqp_dex.robots.RobotModel` accepts; any other
joint is refused by name. The expressions are checked against Pinocchio to 1e-12 on random
configurations in ``tests/test_symbolic_kinematics.py``.

Planar models keep the rows of their space (``(v_x, v_y, w_z)``), exactly as
:meth:`RobotModel.frame_jacobian` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.symbolic import dense_function

FloatArray = NDArray[np.float64]

__all__ = ["SUPPORTED_JOINTS", "SymbolicKinematics"]

_UNIT = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}

#: Pinocchio joint types (``JointModel.shortname()``) that :class:`SymbolicKinematics` models.
SUPPORTED_JOINTS: tuple[str, ...] = (
    "JointModelRX",
    "JointModelRY",
    "JointModelRZ",
    "JointModelRevoluteUnaligned",
    "JointModelPX",
    "JointModelPY",
    "JointModelPZ",
    "JointModelPrismaticUnaligned",
)


@dataclass(frozen=True)
class _Joint:
    """One joint of the tree: its parent, its placement in the parent, its motion."""

    name: str
    parent: int  # Pinocchio joint index of the parent (0: the universe)
    R0: FloatArray  # (3, 3) placement rotation in the parent joint's frame
    p0: FloatArray  # (3,) placement translation [m]
    axis: FloatArray  # (3,) unit axis in the joint's own frame
    revolute: bool
    index_q: int


def _joint_of(model: pin.Model, jid: int) -> _Joint:
    jm = model.joints[jid]
    kind = jm.shortname()
    if kind not in SUPPORTED_JOINTS or jm.nq != 1 or jm.nv != 1:
        raise ModelError(
            f"symbolic kinematics: joint {model.names[jid]!r} is a {kind} (nq={jm.nq}, "
            f"nv={jm.nv}); expected a one-degree-of-freedom revolute or prismatic joint, one of "
            f"{', '.join(SUPPORTED_JOINTS)}"
        )
    if kind.endswith("Unaligned"):
        axis = np.array(jm.extract().axis, dtype=np.float64)
        norm = float(np.linalg.norm(axis))
        if abs(norm - 1.0) > 1e-12:
            # Pinocchio assumes a unit axis and does not normalise it: its motion would not
            # be a rigid one, so there is nothing consistent to reproduce
            raise ModelError(
                f"symbolic kinematics: joint {model.names[jid]!r} ({kind}) should have a unit "
                f"axis but its axis {axis.tolist()} has norm {norm:.6g}"
            )
    else:
        axis = np.array(_UNIT[kind[-1]])
    M = model.jointPlacements[jid]
    return _Joint(
        name=str(model.names[jid]),
        parent=int(model.parents[jid]),
        R0=np.array(M.rotation, dtype=np.float64),
        p0=np.array(M.translation, dtype=np.float64),
        axis=axis,
        revolute=kind.startswith("JointModelR"),
        index_q=int(model.idx_qs[jid]),
    )


def _axis_rotation(axis: FloatArray, angle: Any) -> Any:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues), ``(3, 3)`` SX; exact zeros
    are kept for the coordinate axes so that the expressions stay small."""
    c, s = ca.cos(angle), ca.sin(angle)
    K = ca.SX(3, 3)
    x, y, z = (float(v) for v in axis)
    K[0, 1], K[0, 2], K[1, 0], K[1, 2], K[2, 0], K[2, 1] = -z, y, z, -x, -y, x
    outer = ca.SX(np.outer(axis, axis))
    return c * ca.SX.eye(3) + s * K + (1 - c) * outer


class SymbolicKinematics:
    """CasADi expressions of a robot's kinematics (eqs. 2-3, Hessians) and gravity (eq. 16).

    Args:
        robot: A :class:`~hqp_dex.robots.RobotModel` (its space chooses the twist rows and
            the position components) or a bare ``pinocchio.Model`` (spatial rows).
        frames: Frames to make functions of by :meth:`function`; default: the robot's finger
            and palm frames (every operational frame of a bare model).

    Attributes:
        q: The configuration symbol, ``SX`` of shape ``(nq, 1)`` [rad or m].
        nq: Number of configuration variables.

    Raises:
        ModelError: a joint that is not a one-degree-of-freedom revolute or prismatic joint.
        InvalidFrameError: (through :meth:`placement` and the others) an unknown frame.
    """

    def __init__(self, robot: RobotModel | pin.Model, frames: Sequence[str] | None = None) -> None:
        if isinstance(robot, RobotModel):
            self.robot: RobotModel | None = robot
            model = robot.model
            self._rows = list(robot.space.pin_rows)
            self._dim_p = robot.space.dim_p
            default = (*robot.finger_frames, *robot.palm_frames)
        else:
            self.robot = None
            model = robot
            self._rows = [0, 1, 2, 3, 4, 5]
            self._dim_p = 3
            default = tuple(f.name for f in model.frames if f.type == pin.FrameType.OP_FRAME)
        self.model = model
        self.name = str(model.name) or "robot"
        self.nq = int(model.nq)
        self.frames = tuple(frames) if frames is not None else tuple(default)
        self._joints = [_joint_of(model, j) for j in range(1, model.njoints)]
        if model.nq != len(self._joints):
            raise ModelError(
                f"symbolic kinematics: expected one configuration variable per joint, but "
                f"nq={model.nq} for {len(self._joints)} joints"
            )
        self.q = ca.SX.sym("q", self.nq)
        self._R: list[Any] = [ca.SX.eye(3)]  # world rotation of joint j (index 0: universe)
        self._p: list[Any] = [ca.SX.zeros(3)]  # world origin of joint j [m]
        self._a: list[Any] = [ca.SX.zeros(3)]  # world axis of joint j
        for jt in self._joints:
            qj = self.q[jt.index_q]
            Rp, pp = self._R[jt.parent], self._p[jt.parent]
            R = ca.mtimes(Rp, ca.SX(jt.R0))
            p = pp + ca.mtimes(Rp, ca.SX(jt.p0))
            a = ca.mtimes(R, ca.SX(jt.axis))
            if jt.revolute:
                R = ca.mtimes(R, _axis_rotation(jt.axis, qj))
            else:
                p = p + a * qj
            self._R.append(R)
            self._p.append(p)
            self._a.append(a)
        self._ancestors = [self._ancestor_set(j) for j in range(model.njoints)]

    # ------------------------------------------------------------------ expressions

    def placement(self, frame: str) -> tuple[Any, Any]:
        """Placement of ``frame`` in the base frame, as expressions of ``q``.

        Returns:
            Position ``(dim_p, 1)`` [m] and rotation ``(dim_p, dim_p)``, SX.
        """
        p, R = self._placement3(frame)
        d = self._dim_p
        return p[:d], R[:d, :d]

    def jacobian(self, frame: str) -> Any:
        """Frame Jacobian ``J_f`` of eq. (2), ``(dim_twist, nq)`` SX: ``(o_dot_f, w_f) = J_f
        q_dot`` in the base frame (Pinocchio's ``LOCAL_WORLD_ALIGNED``)."""
        fid = self._frame_id(frame)
        p_f, _ = self._placement3(frame)
        J = ca.SX.zeros(6, self.nq)
        for jid in self._ancestors[int(self.model.frames[fid].parentJoint)]:
            jt = self._joints[jid - 1]
            a = self._a[jid]
            if jt.revolute:
                J[0:3, jt.index_q] = ca.cross(a, p_f - self._p[jid])
                J[3:6, jt.index_q] = a
            else:
                J[0:3, jt.index_q] = a
        return J[self._rows, :]

    def stacked_jacobian(self, frames: Sequence[str] | None = None) -> Any:
        """Stacked Jacobian ``J`` of eq. (3), ``(N dim_twist, nq)`` SX (default: the finger
        frames of the robot)."""
        if frames is None:
            frames = self.robot.finger_frames if self.robot is not None else self.frames
        return ca.vertcat(*[self.jacobian(f) for f in frames])

    def hessian(self, frame: str) -> Any:
        """Kinematic Hessian of ``frame`` as a ``(dim_twist * nq, nq)`` SX: row ``i + dim_twist
        * j``, column ``k`` is ``dJ_f[i, j] / dq_k`` (the column-major ``vec`` of ``J_f``
        differentiated; :meth:`function` returns it reshaped as ``(dim_twist, nq, nq)``)."""
        return ca.jacobian(ca.vec(self.jacobian(frame)), self.q)

    def gravity(self) -> Any:
        """Gravity torques ``g(q)`` of eq. (16), ``(nq, 1)`` SX [N m or N]: the gradient of the
        potential energy ``-sum_b m_b g . c_b(q)`` with Pinocchio's ``model.gravity``."""
        g = ca.SX(np.array(self.model.gravity.linear, dtype=np.float64))
        U = ca.SX(0.0)
        for jid in range(1, self.model.njoints):
            inertia = self.model.inertias[jid]
            m = float(inertia.mass)
            if m == 0.0:
                continue
            c = self._p[jid] + ca.mtimes(self._R[jid], ca.SX(np.array(inertia.lever)))
            U = U - m * ca.dot(g, c)
        return ca.gradient(U, self.q)

    def mass_matrix(self) -> Any:
        """Joint-space inertia ``M(q)`` of eq. (16), ``(nq, nq)`` SX [kg m^2, kg]:
        ``sum_b m_b Jv_b^T Jv_b + Jw_b^T R_b I_b R_b^T Jw_b`` over the bodies (``Jv_b`` the
        Jacobian of the centre of mass, ``Jw_b`` the angular rows of the body's joint, ``I_b``
        the rotational inertia about the centre of mass in the body frame), plus the model's
        ``armature`` on the diagonal (what Pinocchio's CRBA computes)."""
        M = ca.SX.zeros(self.nq, self.nq)
        for jid in range(1, self.model.njoints):
            inertia = self.model.inertias[jid]
            m = float(inertia.mass)
            I_c = np.array(inertia.inertia, dtype=np.float64)
            if m == 0.0 and not I_c.any():
                continue
            R = self._R[jid]
            c = self._p[jid] + ca.mtimes(R, ca.SX(np.array(inertia.lever, dtype=np.float64)))
            Jv = ca.jacobian(c, self.q)
            Jw = ca.SX.zeros(3, self.nq)
            for k in self._ancestors[jid]:
                jt = self._joints[k - 1]
                if jt.revolute:
                    Jw[:, jt.index_q] = self._a[k]
            I_w = ca.mtimes([R, ca.SX(I_c), R.T])
            M = M + m * ca.mtimes(Jv.T, Jv) + ca.mtimes([Jw.T, I_w, Jw])
        armature = np.array(self.model.armature, dtype=np.float64)
        return M + ca.diag(ca.SX(armature)) if armature.any() else M

    def nonlinear_effects(self, v: Any) -> Any:
        """Coriolis, centrifugal and gravity torques ``C(q, v) v + g(q)`` of eq. (16), ``(nq,
        1)`` SX of ``q`` and the velocity ``v`` ``(nq, 1)`` [rad/s or m/s] (Pinocchio's
        ``nonLinearEffects``): the recursive Newton-Euler algorithm with zero acceleration and
        the base accelerated by ``-g``, in each joint's own frame (linear in the number of
        joints, unlike differentiating ``M``)."""
        model = self.model
        n = model.njoints
        g = np.array(model.gravity.linear, dtype=np.float64)
        lin: list[Any] = [ca.SX.zeros(3)] * n  # spatial velocity, linear part
        ang: list[Any] = [ca.SX.zeros(3)] * n  # spatial velocity, angular part
        acc_l: list[Any] = [ca.SX(-g)] + [ca.SX.zeros(3)] * (n - 1)
        acc_a: list[Any] = [ca.SX.zeros(3)] * n
        f_l: list[Any] = [ca.SX.zeros(3)] * n
        f_a: list[Any] = [ca.SX.zeros(3)] * n
        Rl: list[Any] = [ca.SX.eye(3)] * n  # rotation child -> parent of joint i
        pl: list[Any] = [ca.SX.zeros(3)] * n  # child origin in the parent joint's frame [m]
        for i, jt in enumerate(self._joints, start=1):
            qj, vj = self.q[jt.index_q], v[jt.index_q]
            a = ca.SX(jt.axis)
            if jt.revolute:
                R = ca.mtimes(ca.SX(jt.R0), _axis_rotation(jt.axis, qj))
                p = ca.SX(jt.p0)
                s_l, s_a = ca.SX.zeros(3), a * vj
            else:
                R = ca.SX(jt.R0)
                p = ca.SX(jt.p0) + ca.mtimes(ca.SX(jt.R0), a * qj)
                s_l, s_a = a * vj, ca.SX.zeros(3)
            Rl[i], pl[i] = R, p
            k = jt.parent
            # the parent's motion in this joint's frame (SE3 actInv), plus the joint's
            w_i = ca.mtimes(R.T, ang[k]) + s_a
            v_i = ca.mtimes(R.T, lin[k] - ca.cross(p, ang[k])) + s_l
            al = ca.mtimes(R.T, acc_l[k] - ca.cross(p, acc_a[k]))
            aa = ca.mtimes(R.T, acc_a[k])
            # + v_i x (S qd)
            al = al + ca.cross(w_i, s_l) + ca.cross(v_i, s_a)
            aa = aa + ca.cross(w_i, s_a)
            lin[i], ang[i], acc_l[i], acc_a[i] = v_i, w_i, al, aa
            inertia = model.inertias[i]
            m = float(inertia.mass)
            c = ca.SX(np.array(inertia.lever, dtype=np.float64))
            Ic = ca.SX(np.array(inertia.inertia, dtype=np.float64))

            def apply(vl: Any, va: Any, m: float = m, c: Any = c, Ic: Any = Ic) -> Any:
                fl = m * (vl - ca.cross(c, va))
                return fl, ca.mtimes(Ic, va) + ca.cross(c, fl)

            fl, fa = apply(al, aa)
            hl, ha = apply(v_i, w_i)
            f_l[i] = fl + ca.cross(w_i, hl)
            f_a[i] = fa + ca.cross(w_i, ha) + ca.cross(v_i, hl)
        tau = [ca.SX(0.0)] * self.nq
        for i in range(n - 1, 0, -1):
            jt = self._joints[i - 1]
            a = ca.SX(jt.axis)
            tau[jt.index_q] = ca.dot(a, f_a[i] if jt.revolute else f_l[i])
            k = jt.parent
            fl = ca.mtimes(Rl[i], f_l[i])
            f_l[k] = f_l[k] + fl
            f_a[k] = f_a[k] + ca.mtimes(Rl[i], f_a[i]) + ca.cross(pl[i], fl)
        return ca.vertcat(*tau)

    def forward_dynamics(self, v: Any, tau: Any) -> Any:
        """Joint accelerations ``M(q)^-1 (tau - C(q, v) v - g(q))``, ``(nq, 1)`` SX (what
        Pinocchio's ABA computes): an unrolled ``L D L^T`` factorisation of ``M`` per
        kinematic tree (the blocks of ``M``'s structural sparsity), so that the expression
        stays small for several robots in one model."""
        M = self.mass_matrix()
        rhs = tau - self.nonlinear_effects(v)
        out = [ca.SX(0.0)] * self.nq
        for block in _blocks(M.sparsity()):
            A = M[block, block]
            x = _ldl_solve(A, rhs[block])
            for k, i in enumerate(block):
                out[i] = x[k]
        return ca.vertcat(*out)

    # ------------------------------------------------------------------ functions

    def function(
        self,
        frames: Sequence[str] | None = None,
        *,
        hessians: bool = False,
        gravity: bool = False,
        mass: bool = False,
        name: str | None = None,
    ) -> ca.Function:
        """One ``casadi.Function`` of ``q`` with, per frame ``f``, the outputs ``p_f``
        ``(dim_p,)``, ``R_f`` ``(dim_p, dim_p)``, ``J_f`` ``(dim_twist, nq)`` (and ``H_f``,
        ``(dim_twist * nq, nq)``, see :meth:`hessian`), then ``g`` ``(nq,)`` and ``M``
        ``(nq, nq)`` (:meth:`mass_matrix`) when asked.

        Dense outputs with common-subexpression elimination: evaluate it through
        :class:`~hqp_dex.symbolic.BufferedFunction` on a per-tick path, or call it with
        symbolic arguments to inline it into a larger (fused) function.
        """
        frames = self.frames if frames is None else tuple(frames)
        outs: list[Any] = []
        names: list[str] = []
        for f in frames:
            p, R = self.placement(f)
            J = self.jacobian(f)
            outs += [p, R, J]
            names += [f"p_{f}", f"R_{f}", f"J_{f}"]
            if hessians:
                outs.append(ca.jacobian(ca.vec(J), self.q))
                names.append(f"H_{f}")
        if gravity:
            outs.append(self.gravity())
            names.append("g")
        if mass:
            outs.append(self.mass_matrix())
            names.append("M")
        fname = name or f"kinematics_{self.name}"
        return dense_function(fname, [self.q], outs, ["q"], names)

    @staticmethod
    def hessian_tensor(H: FloatArray, dim_twist: int) -> FloatArray:
        """A numeric :meth:`hessian` ``(dim_twist * nq, nq)`` as ``T[i, j, k] = dJ[i, j] /
        dq_k``, ``(dim_twist, nq, nq)`` (the layout of :meth:`RobotModel.frame_hessian`)."""
        nq = H.shape[1]
        return np.asarray(H).reshape(nq, dim_twist, nq).transpose(1, 0, 2)

    # ------------------------------------------------------------------ internals

    def _frame_id(self, frame: str) -> int:
        if self.robot is not None:
            return self.robot.frame_id(frame)
        if not self.model.existFrame(frame):
            from hqp_dex.exceptions import InvalidFrameError

            raise InvalidFrameError(frame, [f.name for f in self.model.frames])
        return int(self.model.getFrameId(frame))

    def _placement3(self, frame: str) -> tuple[Any, Any]:
        fr = self.model.frames[self._frame_id(frame)]
        j = int(fr.parentJoint)
        R, p = self._R[j], self._p[j]
        Mf = fr.placement
        p_f = p + ca.mtimes(R, ca.SX(np.array(Mf.translation, dtype=np.float64)))
        R_f = ca.mtimes(R, ca.SX(np.array(Mf.rotation, dtype=np.float64)))
        return p_f, R_f

    def _ancestor_set(self, jid: int) -> list[int]:
        out: list[int] = []
        while jid > 0:
            out.append(jid)
            jid = int(self.model.parents[jid])
        return out

    def __repr__(self) -> str:
        return f"SymbolicKinematics({self.name!r}, nq={self.nq}, frames={list(self.frames)})"


def _blocks(sp: ca.Sparsity) -> list[list[int]]:
    """The index sets of the connected components of a symmetric sparsity pattern (the
    kinematic trees of a joint-space inertia), each sorted."""
    n = sp.size1()
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(sp.row(), sp.get_col(), strict=True):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[ri] = rj
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def _ldl_solve(A: Any, b: Any) -> list[Any]:
    """``A^-1 b`` for a symmetric positive-definite ``A`` ``(n, n)`` SX by an unrolled
    ``L D L^T`` factorisation (no pivoting; an inertia matrix needs none)."""
    n = A.size1()
    L = [[ca.SX(0.0)] * n for _ in range(n)]
    D = [ca.SX(0.0)] * n
    for j in range(n):
        D[j] = A[j, j] - sum((L[j][k] * L[j][k] * D[k] for k in range(j)), ca.SX(0.0))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * D[k] for k in range(j)), ca.SX(0.0))) / D[
                j
            ]
    y = [ca.SX(0.0)] * n
    for i in range(n):
        y[i] = b[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0.0))
    x = [ca.SX(0.0)] * n
    for i in reversed(range(n)):
        x[i] = y[i] / D[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0.0))
    return x
