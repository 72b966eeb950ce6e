"""Second stage: parallel force/position control of the fingers (eq. 16), joint PD of the rest.

For the joints ``q_fi`` of finger ``i`` (the joints between its palm and its tip):

    tau_i = J_i^T (k_P dp_i + f_di + k_F df_ni + k_I int df_ni) - k_d q_dot_i + g_i(q)   (eq. 16)

where ``J_i`` is the Jacobian of the fingertip position with respect to ``q_fi``, ``dp_i`` the error
between the tip position computed from the references ``q_d`` and the current one, both relative
to the palm and expressed in the palm frame (section 3), ``f_di = f_di (-n_i)`` the desired
contact force (pushing along the inward normal, plus an optional planned tangential component
``f_ti t_i`` that friction must transmit), ``df_ni = (f_di - f_ni) (-n_i)`` the force error
projected on the normal, with ``f_ni`` the measured normal force, and ``g_i`` the gravity torques.
The integral runs only while the finger is force-controlled (in contact). Joints that belong to
no finger (the trunks) follow ``tau = K_p (q_d - q) - K_d q_dot + g(q)``, plus (optionally, on
by default) the feedforward ``J_t^T f_d`` of the desired contact forces of their fingers.

:meth:`ParallelForcePosition.torques` evaluates it with Pinocchio (the reference);
:meth:`ParallelForcePosition.use_backend` switches it to one fused CasADi function of the same
terms (:meth:`ParallelForcePosition.symbolic`), evaluated by CasADi's virtual machine or as
compiled C (:mod:`hqp_dex.codegen.backend`): the second stage of the compiled loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel

if TYPE_CHECKING:
    from hqp_dex.symbolic import BufferedFunction

FloatArray = NDArray[np.float64]

__all__ = ["ForcePositionGains", "ParallelForcePosition"]


@dataclass(frozen=True)
class ForcePositionGains:
    """Gains of eq. (16) and of the joint PD.

    Attributes:
        k_P: Position gain [N/m].
        k_F: Proportional force gain [-].
        k_I: Integral force gain [1/s].
        k_d: Finger joint damping [N m s/rad].
        trunk_kp: Joint stiffness of the other joints [N m/rad].
        trunk_kd: Their damping [N m s/rad].
        trunk_force_feedforward: Whether the other joints also receive ``J^T f_d`` of the
            desired contact forces (the load of the held object, which their PD would otherwise
            take up as a position error).
    """

    k_P: float = 3000.0
    k_F: float = 0.5
    k_I: float = 20.0
    k_d: float = 5.0
    trunk_kp: float = 1000.0
    trunk_kd: float = 20.0
    trunk_force_feedforward: bool = True


class ParallelForcePosition:
    """Eq. (16) for every finger, joint PD with gravity compensation for the other joints.

    Args:
        robot: The robot (its palm frames define the fingers' joints).
        tips: Finger frames in tip order.
        gains: The gains.

    Raises:
        ModelError: a finger frame that no palm frame of the robot precedes.
    """

    def __init__(self, robot: RobotModel, tips: Sequence[str], gains: ForcePositionGains) -> None:
        self.robot = robot
        self.tips = tuple(tips)
        self.gains = gains
        self._data = robot.model.createData()
        self.palm_of: list[str] = []
        self.finger_joints: list[NDArray[np.int64]] = []
        palm_chains = {p: set(robot.chain(p).tolist()) for p in robot.palm_frames}
        for tip in self.tips:
            chain = robot.chain(tip)
            owners = [p for p, c in palm_chains.items() if c <= set(chain.tolist())]
            if not owners:
                raise ModelError(f"finger {tip!r}: no palm frame precedes it in the robot")
            palm = max(owners, key=lambda p: len(palm_chains[p]))
            self.palm_of.append(palm)
            self.finger_joints.append(np.array([j for j in chain if j not in palm_chains[palm]]))
        fj = np.concatenate(self.finger_joints) if self.finger_joints else np.zeros(0, int)
        self.other_joints = np.setdiff1d(np.arange(robot.nq), fj)
        self.integral = np.zeros(len(self.tips))
        self._ref = robot.model.createData()
        self._inertial = robot.model.createData()  # the inertial feedforward's own
        self._zeros = np.zeros(robot.model.nv)
        self._fids = [robot.frame_id(t) for t in self.tips]
        self._pids = [robot.frame_id(p) for p in self.palm_of]
        self.backend = "python"
        self._fused: BufferedFunction | None = None
        self._eye = np.eye(len(self.tips))

    # ------------------------------------------------------------------ fused

    SYMBOLIC_INPUTS = (
        "q", "q_dot", "q_d", "q_dot_d", "q_ddot_d", "f_measured", "f_desired", "normals",
        "force_controlled", "integral", "integral_projector", "tangential_desired", "dt",
    )  # fmt: skip
    """Inputs of :meth:`symbolic`, in the order and units of :meth:`torques` (``q_dot_d`` and
    ``q_ddot_d`` zero and ``integral_projector`` the identity for the printed eq. 16;
    ``force_controlled`` 0/1; ``integral`` the force integrals before the tick, ``(N,)``)."""

    def symbolic(self, name: str = "second_stage") -> ca.Function:
        """Eq. (16) for every finger and the joint PD as one CasADi function of
        :data:`SYMBOLIC_INPUTS`, with outputs ``tau`` ``(nq,)`` [N m] and the updated
        force integrals ``(N,)`` [N s]; equal to :meth:`torques` to rounding (tested)."""
        from hqp_dex.robots.symbolic import SymbolicKinematics

        robot, g = self.robot, self.gains
        n, N, d = robot.nq, len(self.tips), robot.space.dim_p
        frames = sorted(set(self.tips) | set(self.palm_of))
        kin = SymbolicKinematics(robot, frames)
        q = kin.q
        sym = {k: ca.SX.sym(k, n) for k in ("q_dot", "q_d", "q_dot_d", "q_ddot_d")}
        f_m, f_d = ca.SX.sym("f_measured", N), ca.SX.sym("f_desired", N)
        normals = ca.SX.sym("normals", N, d)
        fc, integral = ca.SX.sym("force_controlled", N), ca.SX.sym("integral", N)
        P = ca.SX.sym("integral_projector", N, N)
        f_t = (
            ca.SX.sym("tangential_desired", N) if d == 2 else ca.SX.sym("tangential_desired", N, d)
        )
        dt = ca.SX.sym("dt")
        at_q = ca.Function("at_q", [q], [e for f in frames for e in kin.placement(f)])

        def poses(x: ca.SX) -> dict[str, tuple[ca.SX, ca.SX]]:
            """Position and rotation of every frame at the configuration ``x``."""
            out = at_q(x)
            return {f: (out[2 * k], out[2 * k + 1]) for k, f in enumerate(frames)}

        pose, pose_d = poses(q), poses(sym["q_d"])
        tau = kin.gravity() + ca.mtimes(kin.mass_matrix(), sym["q_ddot_d"])
        o = [int(j) for j in self.other_joints]
        v_err = sym["q_dot_d"] - sym["q_dot"]
        trunk = [ca.SX(0.0)] * n
        for j in o:
            trunk[j] = g.trunk_kp * (sym["q_d"][j] - q[j]) + g.trunk_kd * v_err[j]
        tau = tau + ca.vertcat(*trunk)
        df_all = ca.if_else(fc > 0.5, f_d - f_m, ca.SX.zeros(N))
        integral_next = integral + ca.mtimes(P, df_all) * dt
        for i, (tip, palm) in enumerate(zip(self.tips, self.palm_of, strict=True)):
            (pp, Rp), (pt, _) = pose[palm], pose[tip]
            (pp_d, Rp_d), (pt_d, _) = pose_d[palm], pose_d[tip]
            rel = ca.mtimes(Rp.T, pt - pp)
            rel_d = ca.mtimes(Rp_d.T, pt_d - pp_d)
            F = g.k_P * ca.mtimes(Rp, rel_d - rel)
            inward = -normals[i, :].T
            f_ff = f_d[i] * inward
            if d == 2:
                f_ff = f_ff + f_t[i] * robot.space.cross_matrix(normals[i, :]).T  # t_i
            else:
                f_ff = f_ff + f_t[i, :].T  # the planned tangential force, a world vector
            on = fc[i] > 0.5
            F = F + ca.if_else(
                on, f_ff + (g.k_F * df_all[i] + g.k_I * integral_next[i]) * inward, 0.0
            )
            J = kin.jacobian(tip)[:d, :]
            jj = [int(j) for j in self.finger_joints[i]]
            add = [ca.SX(0.0)] * n
            JF = ca.mtimes(J.T, F)
            for j in jj:
                add[j] = JF[j] + g.k_d * v_err[j]
            if g.trunk_force_feedforward:
                Jf = ca.mtimes(J.T, ca.if_else(on, f_ff, 0.0))
                for j in o:
                    add[j] = add[j] + Jf[j]
            tau = tau + ca.vertcat(*add)
        ins = [q, sym["q_dot"], sym["q_d"], sym["q_dot_d"], sym["q_ddot_d"], f_m, f_d, normals]
        ins += [fc, integral, P, f_t, dt]
        return ca.Function(
            name, ins, [ca.densify(tau), ca.densify(integral_next)],
            list(self.SYMBOLIC_INPUTS), ["tau", "integral_next"], {"cse": True},
        )  # fmt: skip

    def use_backend(self, backend: str) -> None:
        """Evaluate :meth:`torques` by ``backend``: ``"python"`` (Pinocchio), ``"vm"`` or
        ``"c"`` (the fused :meth:`symbolic` function).

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler.
        """
        from hqp_dex.codegen.backend import fused_buffers

        self._fused = fused_buffers(self.symbolic, backend)
        self.backend = backend

    def reset(self) -> None:
        """Clear the force integrals."""
        self.integral[:] = 0.0

    def torques(
        self,
        q: FloatArray,
        q_dot: FloatArray,
        q_d: FloatArray,
        f_measured: FloatArray,
        f_desired: FloatArray,
        normals: FloatArray,
        force_controlled: NDArray[np.bool_],
        dt: float,
        integral_projector: FloatArray | None = None,
        tangential_desired: FloatArray | None = None,
        q_dot_d: FloatArray | None = None,
        q_ddot_d: FloatArray | None = None,
    ) -> FloatArray:
        """Joint torques [N m], ``(nq,)``.

        Args:
            q, q_dot: Measured joints [rad], [rad/s].
            q_d: First-stage references [rad].
            f_measured: Measured normal forces [N], ``(N,)``.
            f_desired: Desired normal forces [N], ``(N,)``.
            normals: Outward contact normals in the world, ``(N, d)``.
            force_controlled: Which fingers are in contact (force terms and integral on).
            dt: Control period [s] (for the integral).
            integral_projector: Optional ``(N, N)`` matrix applied to the vector of force
                errors before it is integrated (default: identity, eq. 16 as printed); see
                :class:`~hqp_dex.control.two_stage.TwoStageController` for its use.
            tangential_desired: Optional planned tangential forces [N], added to the
                feedforward ``f_di``: planar ``(N,)`` along ``t_i = (-n_y, n_x)``, spatial
                ``(N, 3)`` world vectors in each contact's tangent plane.
            q_dot_d: Optional reference joint velocities [rad/s] (the first stage's): the
                damping then acts on the velocity error ``q_dot_d - q_dot`` (eq. 16 as printed:
                ``q_dot_d = 0``), which removes the lag of a pure damper on moving references.
            q_ddot_d: Optional reference joint accelerations [rad/s^2]: the inertial torques
                ``M(q) q_ddot_d`` (joint-space inertia, armature included) are added, so that
                the position loops do not have to build up an error to accelerate the joints.
        """
        fused = self._fused
        if fused is not None:
            inp = fused.inputs
            inp[0][:] = q
            inp[1][:] = q_dot
            inp[2][:] = q_d
            inp[3][:] = 0.0 if q_dot_d is None else q_dot_d
            inp[4][:] = 0.0 if q_ddot_d is None else q_ddot_d
            inp[5][:] = f_measured
            inp[6][:] = f_desired
            inp[7][:] = normals
            inp[8][:] = force_controlled
            inp[9][:] = self.integral
            inp[10][:] = self._eye if integral_projector is None else integral_projector
            inp[11][:] = 0.0 if tangential_desired is None else tangential_desired
            inp[12][0] = dt
            fused.eval()
            self.integral[:] = fused.outputs[1]
            return fused.outputs[0].copy()
        g = self.gains
        robot = self.robot
        d = robot.space.dim_p
        model = robot.model
        data = self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        grav = pin.computeGeneralizedGravity(model, data, q)
        ref = self._ref
        pin.framesForwardKinematics(model, ref, q_d)
        tau = np.array(grav)
        if q_ddot_d is not None:  # M(q) q_ddot_d = rnea(q, 0, q_ddot_d) - g(q), one pass
            tau += pin.rnea(model, self._inertial, q, self._zeros, q_ddot_d)
            tau -= grav
        o = self.other_joints
        v_err = -q_dot if q_dot_d is None else q_dot_d - q_dot
        tau[o] += g.trunk_kp * (q_d[o] - q[o]) + g.trunk_kd * v_err[o]
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        df_all = np.where(force_controlled, f_desired - f_measured, 0.0)
        if integral_projector is None:
            self.integral += df_all * dt
        else:
            self.integral += (integral_projector @ df_all) * dt
        for i in range(len(self.tips)):
            fid, pid = self._fids[i], self._pids[i]
            Mp, Mt = data.oMf[pid], data.oMf[fid]
            Mp_d, Mt_d = ref.oMf[pid], ref.oMf[fid]
            Rp = Mp.rotation[:d, :d]
            rel = Rp.T @ (Mt.translation[:d] - Mp.translation[:d])
            rel_d = Mp_d.rotation[:d, :d].T @ (Mt_d.translation[:d] - Mp_d.translation[:d])
            F = g.k_P * (Rp @ (rel_d - rel))
            if force_controlled[i]:
                df = float(df_all[i])
                inward = -normals[i]
                f_ff = f_desired[i] * inward
                if tangential_desired is not None and d == 2:
                    f_ff = f_ff + tangential_desired[i] * np.array([-normals[i, 1], normals[i, 0]])
                elif tangential_desired is not None:
                    f_ff = f_ff + tangential_desired[i]
                F = F + f_ff + (g.k_F * df + g.k_I * self.integral[i]) * inward
            jj = self.finger_joints[i]
            J6 = pin.getFrameJacobian(model, data, fid, lwa)
            J = J6[:d][:, jj]
            tau[jj] += J.T @ F + g.k_d * v_err[jj]
            if g.trunk_force_feedforward and force_controlled[i]:
                tau[o] += J6[:d][:, o].T @ f_ff
        return tau
