"""The stacked differential kinematics of a whole arm/hand system (eq. 14).

A :class:`GraspSystem` is a robot with ``N`` extended fingers in contact with one object. For a
:class:`GraspState` ``(q, eta, delta_l)`` it evaluates

    J(q) q_dot + J_eta(eta, q, delta_l) eta_dot = G^T(eta, delta_l) v~_o           (eq. 14)

with ``J`` the stacked finger Jacobians of eq. (3), ``J_eta = diag(J_eta_1, ..., J_eta_N)``,
``G = diag(G_1, ..., G_N)`` and ``v~_o = (v_o, ..., v_o)``; equivalently
``G^T v~_o = W^T v_o`` with ``W = [G_1 ... G_N]`` (shape ``(t, N t)``), the form used by the
grasp analysis. ``J~ = [J  J_eta]`` is the Jacobian of eq. (15) over ``q~ = (q, eta)``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.contact.extended_finger import ExtendedFinger
from hqp_dex.exceptions import ConvergenceError, ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.symbolic import BufferedFunction, dense_function

FloatArray = NDArray[np.float64]

__all__ = ["GraspKinematics", "GraspState", "GraspSystem"]


@dataclass
class GraspState:
    """Configuration of a grasp: active joints, contact variables and pad compressions.

    Attributes:
        q: Active joints, ``(nq,)`` [rad].
        eta: All contact variables ``(xi_i, theta_i)`` of every finger, ``(N, dim_eta)``; the
            constant ones (by contact type) are kept here too.
        delta_l: Pad compressions, ``(N,)`` [m].
    """

    q: FloatArray
    eta: FloatArray
    delta_l: FloatArray

    def copy(self) -> GraspState:
        return GraspState(self.q.copy(), self.eta.copy(), self.delta_l.copy())


@dataclass
class GraspKinematics:
    """Kinematic matrices of eq. (14) at one state (buffers owned by the system).

    Attributes:
        J: Stacked finger Jacobians (eq. 3), ``(N t, nq)``.
        J_eta: Block-diagonal passive-joint Jacobian, ``(N t, n_eta)``.
        J_delta_l: Block-diagonal pad Jacobian, ``(N t, N)``.
        G: Block-diagonal grasp matrix ``diag(G_i)``, ``(N t, N t)``.
        W: ``[G_1 ... G_N]``, ``(t, N t)``: ``G^T v~_o = W^T v_o``.
        J_tilde: ``[J  J_eta]``, ``(N t, nq + n_eta)``.
        p_o: Object positions implied by each finger, ``(N, d)`` [m].
        R_o: Object orientations implied by each finger, ``(N, d, d)``.
        contact_points: Contact points in the base frame, ``(N, d)`` [m].
        normals: Outward contact normals in the base frame, ``(N, d)``.
    """

    J: FloatArray
    J_eta: FloatArray
    J_delta_l: FloatArray
    G: FloatArray
    W: FloatArray
    J_tilde: FloatArray
    p_o: FloatArray
    R_o: FloatArray
    contact_points: FloatArray
    normals: FloatArray

    def copy(self) -> GraspKinematics:
        return GraspKinematics(*(np.array(getattr(self, f)) for f in self.__dataclass_fields__))


class GraspSystem:
    """A robot whose fingers are in contact with one object, as extended fingers (eq. 14).

    Args:
        robot: The robot model.
        fingers: The extended fingers, in order; each names a finger frame of ``robot``.

    Raises:
        InvalidFrameError: a finger frame that the robot does not have.
        ModelError: fingers of another space than the robot's, or duplicated fingers.
    """

    def __init__(self, robot: RobotModel, fingers: Sequence[ExtendedFinger]) -> None:
        self.robot = robot
        self.fingers = tuple(fingers)
        self.space = robot.space
        names = [f.name for f in self.fingers]
        if len(set(names)) != len(names):
            raise ModelError(f"grasp system: duplicated finger names {names}")
        for f in self.fingers:
            robot.frame_id(f.frame)
            if f.space is not robot.space:
                raise ModelError(
                    f"finger {f.name!r} is {f.space.name} but robot {robot.name!r} is "
                    f"{robot.space.name}"
                )
        self.N = len(self.fingers)
        self.nq = robot.nq
        t = self.space.dim_twist
        self.dim_twist = t
        offsets = np.cumsum([0] + [f.n_eta for f in self.fingers])
        self.eta_slices = tuple(slice(int(a), int(b)) for a, b in itertools.pairwise(offsets))
        self.n_eta = int(offsets[-1])
        self.n_dof = self.nq + self.n_eta
        d = self.space.dim_p
        N = self.N
        self._kin = GraspKinematics(
            J=np.zeros((N * t, self.nq)),
            J_eta=np.zeros((N * t, self.n_eta)),
            J_delta_l=np.zeros((N * t, N)),
            G=np.zeros((N * t, N * t)),
            W=np.zeros((t, N * t)),
            J_tilde=np.zeros((N * t, self.nq + self.n_eta)),
            p_o=np.zeros((N, d)),
            R_o=np.zeros((N, d, d)),
            contact_points=np.zeros((N, d)),
            normals=np.zeros((N, d)),
        )

        self.backend = "python"
        self._fused: BufferedFunction | None = None

    def use_backend(self, backend: str) -> None:
        """Evaluate :meth:`evaluate` by ``backend``: ``"python"`` (Pinocchio and each
        finger's function, scattered into the matrices) or, for ``"vm"`` and ``"c"``, the
        fused :meth:`closure_function` through CasADi's VM (one call per tick). A controller
        builds one system per set of fingers in the grasp, when the set first occurs during
        a run: compiling each would stall that tick for seconds, and C would save about
        15 us per tick over the VM (``studies/bench_codegen.py``).

        Raises:
            UnknownNameError: an unknown backend.
        """
        from hqp_dex.codegen.backend import check_backend

        check_backend(backend)
        self._fused = None if backend == "python" else BufferedFunction(self.closure_function())
        self.backend = backend

    # ------------------------------------------------------------------ state helpers

    def passive(self, state: GraspState) -> FloatArray:
        """The passive joints ``eta = (eta_1, ..., eta_N)`` (varying variables), ``(n_eta,)``."""
        return np.concatenate([state.eta[i, f.varying] for i, f in enumerate(self.fingers)])

    def set_passive(self, state: GraspState, eta: ArrayLike) -> None:
        """Write the passive joints ``eta`` ``(n_eta,)`` into ``state.eta`` (in place)."""
        e = as_array("eta", eta, (self.n_eta,))
        for i, f in enumerate(self.fingers):
            state.eta[i, f.varying] = e[self.eta_slices[i]]

    def check_state(self, state: GraspState) -> None:
        """Validate shapes, finiteness and chart domains of a state (typed errors)."""
        as_array("q", state.q, (self.nq,))
        as_array("eta", state.eta, (self.N, self.space.dim_eta))
        as_array("delta_l", state.delta_l, (self.N,))
        for i, f in enumerate(self.fingers):
            f.surface.check_domain(state.eta[i, : self.space.dim_xi])

    # ------------------------------------------------------------------ kinematics

    def evaluate(self, state: GraspState) -> GraspKinematics:
        """Matrices of eq. (14) at ``state``.

        The returned object's arrays are buffers owned by the system, overwritten by the next
        call (use :meth:`GraspKinematics.copy` to keep them).
        """
        self.robot.update(state.q)  # the tick's other terms read the robot's kinematics
        k = self._kin
        fused = self._fused
        if fused is not None:
            inp, o = fused.inputs, fused.outputs
            inp[0][:] = state.q
            inp[1][:] = state.eta
            inp[2][:] = state.delta_l
            fused.eval()
            k.J[:] = o[0]
            k.J_eta[:] = o[1]
            k.J_delta_l[:] = o[2]
            k.G[:] = o[3]
            k.W[:] = o[4]
            k.J_tilde[:] = o[5]
            k.p_o[:] = o[6]
            k.R_o.reshape(o[7].shape)[:] = o[7]
            k.contact_points[:] = o[8]
            k.normals[:] = o[9]
            return k
        t = self.dim_twist
        for i, f in enumerate(self.fingers):
            rows = slice(i * t, (i + 1) * t)
            p_f, R_f = self.robot.frame_pose(f.frame)
            k.J[rows] = self.robot.frame_jacobian(f.frame)
            buf = f.buffer
            buf.inputs[0][:] = p_f
            buf.inputs[1][:] = R_f
            buf.inputs[2][:] = state.eta[i]
            buf.inputs[3][:] = state.delta_l[i]
            buf.eval()
            p_o, R_o, G, J_eta, _, J_dl, o_c, n = buf.outputs
            k.p_o[i] = p_o
            k.R_o[i] = R_o
            k.G[rows, rows] = G
            k.W[:, rows] = G
            k.J_eta[rows, self.eta_slices[i]] = J_eta.reshape(t, f.n_eta)
            k.J_delta_l[rows, i] = J_dl
            k.contact_points[i] = o_c
            k.normals[i] = n
        k.J_tilde[:, : self.nq] = k.J
        k.J_tilde[:, self.nq :] = k.J_eta
        return k

    # ------------------------------------------------------------------ one fused function

    def closure_function(self, name: str = "grasp_kinematics") -> ca.Function:
        """Everything :meth:`evaluate` computes, as one CasADi function of the state.

        The finger kinematics come from the robot's Pinocchio model through
        :class:`~hqp_dex.robots.SymbolicKinematics`, the extended fingers' terms from
        :meth:`ExtendedFinger.expressions`, so that the matrices of eqs. (14)-(15) are one
        expression graph (one call per tick, and C code by CasADi's generator).

        Inputs: ``q`` ``(nq,)`` [rad], ``eta`` ``(N, dim_eta)`` (every contact variable,
        constant ones included), ``delta_l`` ``(N,)`` [m].

        Outputs (the fields of :class:`GraspKinematics`): ``J`` ``(N t, nq)``, ``J_eta``
        ``(N t, n_eta)``, ``J_delta_l`` ``(N t, N)``, ``G`` ``(N t, N t)``, ``W`` ``(t, N t)``,
        ``J_tilde`` ``(N t, nq + n_eta)``, ``p_o`` ``(N, d)`` [m], ``R_o`` ``(N d, d)`` (the
        finger ``i``'s block in rows ``i d .. (i + 1) d``), ``contact_points`` ``(N, d)`` [m],
        ``normals`` ``(N, d)``.
        """
        from hqp_dex.robots.symbolic import SymbolicKinematics

        sp = self.space
        t, N = self.dim_twist, self.N
        sym = SymbolicKinematics(self.robot, [f.frame for f in self.fingers])
        q = sym.q
        eta = ca.SX.sym("eta", N, sp.dim_eta)
        dl = ca.SX.sym("delta_l", N)
        J = ca.SX.zeros(N * t, self.nq)
        J_eta = ca.SX.zeros(N * t, self.n_eta)
        J_dl = ca.SX.zeros(N * t, N)
        G = ca.SX.zeros(N * t, N * t)
        W = ca.SX.zeros(t, N * t)
        p_o, R_o, o_c, n = [], [], [], []
        for i, f in enumerate(self.fingers):
            rows = slice(i * t, (i + 1) * t)
            p_f, R_f = sym.placement(f.frame)
            ex = f.expressions(p_f, R_f, eta[i, :].T, dl[i])
            J[rows, :] = sym.jacobian(f.frame)
            sl = self.eta_slices[i]
            if sl.stop > sl.start:
                J_eta[rows, sl] = ex["J_eta"]
            J_dl[rows, i] = ex["J_delta_l"]
            G[rows, rows] = ex["G"]
            W[:, rows] = ex["G"]
            p_o.append(ex["p_o"].T)
            R_o.append(ex["R_o"])
            o_c.append(ex["o_c"].T)
            n.append(ex["n"].T)
        outs = [
            J,
            J_eta,
            J_dl,
            G,
            W,
            ca.horzcat(J, J_eta),
            ca.vertcat(*p_o),
            ca.vertcat(*R_o),
            ca.vertcat(*o_c),
            ca.vertcat(*n),
        ]
        names = ["J", "J_eta", "J_delta_l", "G", "W", "J_tilde", "p_o", "R_o"]
        names += ["contact_points", "normals"]
        return dense_function(name, [q, eta, dl], outs, ["q", "eta", "delta_l"], names)

    # ------------------------------------------------------------------ placing a grasp

    def solve_grasp(
        self,
        p_o: ArrayLike,
        R_o: ArrayLike,
        xi: ArrayLike,
        delta_l: ArrayLike,
        q0: ArrayLike,
        *,
        q_ref: ArrayLike | None = None,
        tol: float = 1e-12,
        max_iter: int = 2000,
        posture_gain: float = 0.5,
    ) -> GraspState:
        """A consistent grasp: joints ``q`` such that every finger touches the object at ``xi_i``
        with compression ``delta_l_i`` when the object is at ``(p_o, R_o)``.

        Solves ``o_{f_i}(q) = o_o + R_o (c^o(xi_i) + (l_i - delta_l_i) n^o(xi_i))`` for all ``i``
        (``N d`` equations in ``nq`` unknowns) by damped Gauss-Newton from ``q0``, moving the
        redundant joints towards ``q_ref`` (default ``q0``) in the null space until the
        solution is locally the closest to ``q_ref``; then the contact
        angles ``theta_i`` follow from the orientations, so that the direct kinematics of every
        extended finger returns ``(p_o, R_o)``.

        Args:
            p_o, R_o: Object pose ``(d,)`` [m], ``(d, d)``.
            xi: Contact points in chart coordinates, ``(N, dim_xi)``.
            delta_l: Pad compressions, ``(N,)`` [m].
            q0: Initial guess, ``(nq,)`` [rad].
            q_ref: Preferred posture for the redundant joints, ``(nq,)`` [rad].
            tol: Position tolerance [m].
            max_iter: Iteration limit.
            posture_gain: Null-space step towards ``q_ref`` per iteration (0 disables it).

        Raises:
            ConvergenceError: the fingers cannot reach the contact points (the error's
                ``data`` holds the last ``q`` and the residuals).
        """
        sp = self.space
        d = sp.dim_p
        po = as_array("p_o", p_o, (d,))
        Ro = as_array("R_o", R_o, (d, d))
        xis = as_array("xi", xi, (self.N, sp.dim_xi))
        dls = as_array("delta_l", delta_l, (self.N,))
        q = as_array("q0", q0, (self.nq,)).copy()
        qr = q.copy() if q_ref is None else as_array("q_ref", q_ref, (self.nq,))
        targets = np.array(
            [
                f.finger_frame_position(po, Ro, xis[i], float(dls[i]))
                for i, f in enumerate(self.fingers)
            ]
        )
        rows = np.concatenate([np.arange(d) + i * sp.dim_twist for i in range(self.N)])
        frames = [f.frame for f in self.fingers]
        err = np.inf
        for _ in range(max_iter):
            self.robot.update(q)
            e = np.concatenate(
                [targets[i] - self.robot.frame_pose(fr)[0] for i, fr in enumerate(frames)]
            )
            err = float(np.max(np.abs(e)))
            Jp = self.robot.jacobian(frames)[rows]
            lam2 = min(1e-2, err) ** 2
            JJt = Jp @ Jp.T + lam2 * np.eye(Jp.shape[0])
            dq = Jp.T @ np.linalg.solve(JJt, e)
            # posture in the null space: converge to the nearest solution to q_ref
            z = posture_gain * (qr - q)
            dz = z - Jp.T @ np.linalg.solve(JJt, Jp @ z)
            if err <= tol and float(np.max(np.abs(dz))) <= 1e-10:
                break
            dq += dz
            step = float(np.max(np.abs(dq)))
            if step > 0.3:
                dq *= 0.3 / step
            q += dq
        else:
            if err > tol:
                raise ConvergenceError(
                    "grasp placement (inverse kinematics)",
                    max_iter,
                    err,
                    {"q": q, "targets": targets},
                )
        self.robot.update(q)
        eta = np.zeros((self.N, sp.dim_eta))
        for i, f in enumerate(self.fingers):
            R_f = self.robot.frame_pose(f.frame)[1]
            eta[i, : sp.dim_xi] = xis[i]
            eta[i, sp.dim_xi :] = f.contact_angles(R_f, Ro, xis[i])
        return GraspState(q=q, eta=eta, delta_l=dls.copy())

    def __repr__(self) -> str:
        return (
            f"GraspSystem(robot={self.robot.name!r}, fingers={[f.name for f in self.fingers]}, "
            f"nq={self.nq}, n_eta={self.n_eta})"
        )
