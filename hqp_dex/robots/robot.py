"""Robot kinematics and gravity on Pinocchio, in the planar or the spatial space.

:class:`RobotModel` wraps a ``pinocchio.Model`` whose end-effectors are the finger frames
``Sigma_{f_i}`` of the paper (section 2.1). It gives, for the current configuration ``q``:

- frame placements ``(o_{f_i}, R_{f_i})``;
- frame Jacobians ``J_{f_i}`` of eq. (2) (``v_{f_i} = J_{f_i} q_dot``, twist ``(o_dot, w)`` in the
  base frame, i.e. Pinocchio's ``LOCAL_WORLD_ALIGNED``) and their stack ``J`` of eq. (3);
- kinematic Hessians ``dJ_{f_i}/dq`` (for the gradient of manipulability, eq. 31);
- gravity torques ``g(q)`` (eq. 16).

A planar model is a Pinocchio model whose joints all rotate about ``z`` and whose bodies lie in
the ``x-y`` plane (checked at construction); its twists keep the rows ``(v_x, v_y, w_z)``.
Everything else is the same code path.

The model keeps one ``pinocchio.Data``; :meth:`RobotModel.update` computes the kinematics for a
configuration once, and the getters read from it without recomputation.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.exceptions import InvalidFrameError, ModelError
from hqp_dex.spaces import Space

FloatArray = NDArray[np.float64]

__all__ = ["RobotModel"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotModel:
    """A Pinocchio model with named finger frames, in a given space.

    Args:
        model: The Pinocchio model (revolute joints; one configuration variable per joint).
        space: :data:`~hqp_dex.spaces.PLANAR` or :data:`~hqp_dex.spaces.SPATIAL`.
        finger_frames: Names of the finger frames ``Sigma_{f_i}`` (end of the rigid finger,
            where the soft pad is attached), in finger order ``i = 1..N``.
        palm_frames: Names of palm frames (the branching point of each hand), optional.
        name: Name of the robot.

    Raises:
        ModelError: a joint with more than one degree of freedom, or (planar) a joint axis or
            a placement outside the plane.
        InvalidFrameError: a finger or palm frame that the model does not define.
    """

    def __init__(
        self,
        model: pin.Model,
        space: Space,
        finger_frames: Sequence[str],
        palm_frames: Sequence[str] = (),
        *,
        name: str = "",
    ) -> None:
        self.model = model
        self.data = model.createData()
        self.space = space
        self.name = name or model.name
        if model.nq != model.nv:
            raise ModelError(
                f"robot {self.name!r}: expected one configuration variable per degree of freedom "
                f"(revolute/prismatic joints), but nq={model.nq} and nv={model.nv}"
            )
        self.nq = model.nq
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.finger_frames = tuple(finger_frames)
        self.palm_frames = tuple(palm_frames)
        self._frame_ids = {n: self.frame_id(n) for n in (*self.finger_frames, *self.palm_frames)}
        self._rows = np.asarray(space.pin_rows)
        if space.is_planar:
            _check_planar(model, self.name)
        self.lower = np.array(model.lowerPositionLimit, dtype=np.float64)
        self.upper = np.array(model.upperPositionLimit, dtype=np.float64)
        self._q = np.full(self.nq, np.nan)
        self._hessians_valid = False

    # ------------------------------------------------------------------ look-ups

    def frame_id(self, name: str) -> int:
        """Pinocchio index of the frame called ``name``.

        Raises:
            InvalidFrameError: unknown name (the message lists the valid ones).
        """
        if not self.model.existFrame(name):
            raise InvalidFrameError(name, [f.name for f in self.model.frames])
        return int(self.model.getFrameId(name))

    def chain(self, frame: str) -> NDArray[np.int64]:
        """Indices (into ``q``) of the joints that move ``frame``: ``q_i`` of eq. (2)."""
        fid = self.frame_id(frame)
        jid = self.model.frames[fid].parentJoint
        idx: list[int] = []
        while jid > 0:
            idx.append(int(self.model.idx_qs[jid]))
            jid = self.model.parents[jid]
        return np.array(sorted(idx), dtype=np.int64)

    # ------------------------------------------------------------------ kinematics

    @property
    def updated_q(self) -> FloatArray:
        """The configuration of the last :meth:`update` [rad], ``(nq,)`` (NaN before the
        first; read-only view): what the frame quantities are evaluated at."""
        view = self._q.view()
        view.flags.writeable = False
        return view

    def update(self, q: ArrayLike, *, hessians: bool = False) -> None:
        """Compute placements and Jacobians (and optionally kinematic Hessians) at ``q``.

        Args:
            q: Joint configuration, ``(nq,)`` [rad].
            hessians: Also compute the kinematic Hessians.
        """
        qa = as_array("q", q, (self.nq,))
        if not np.array_equal(qa, self._q):
            pin.computeJointJacobians(self.model, self.data, qa)
            pin.updateFramePlacements(self.model, self.data)
            self._q[:] = qa
            self._hessians_valid = False
        if hessians and not self._hessians_valid:
            pin.computeJointKinematicHessians(self.model, self.data)
            self._hessians_valid = True

    def frame_pose(self, frame: str) -> tuple[FloatArray, FloatArray]:
        """Placement ``(o_f, R_f)`` of ``frame`` in the base frame after :meth:`update`.

        Returns:
            Position ``(dim_p,)`` [m] and rotation ``(dim_p, dim_p)``.
        """
        oMf = self.data.oMf[self._fid(frame)]
        d = self.space.dim_p
        return np.array(oMf.translation[:d]), np.array(oMf.rotation[:d, :d])

    def frame_jacobian(self, frame: str) -> FloatArray:
        """Jacobian ``J_f`` of eq. (2), ``(dim_twist, nq)``, after :meth:`update`.

        Maps ``q_dot`` to the twist ``(o_dot_f, w_f)`` of the frame, expressed in the base frame.
        """
        J6 = pin.getFrameJacobian(self.model, self.data, self._fid(frame), _LWA)
        return np.array(J6[self._rows, :])

    def jacobian(self, frames: Sequence[str] | None = None) -> FloatArray:
        """Stacked Jacobian ``J`` of eq. (3), ``(N dim_twist, nq)``, after :meth:`update`."""
        frames = self.finger_frames if frames is None else frames
        return np.vstack([self.frame_jacobian(f) for f in frames])

    def frame_hessian(self, frame: str) -> FloatArray:
        """Kinematic Hessian ``H[:, j, k] = dJ_f[:, j]/dq_k``, ``(dim_twist, nq, nq)``.

        Computed on first use after :meth:`update` (or by ``update(q, hessians=True)``).
        """
        if not self._hessians_valid:
            if np.isnan(self._q[0]):
                raise ModelError("frame_hessian needs update(q) first")
            pin.computeJointKinematicHessians(self.model, self.data)
            self._hessians_valid = True
        H = pin.getFrameKinematicHessian(self.model, self.data, self._fid(frame), _LWA)
        return _hessian_tensor(np.asarray(H), self.nq)[self._rows]

    def gravity(self, q: ArrayLike) -> FloatArray:
        """Gravity torques ``g(q)``, ``(nq,)`` [N m]."""
        qa = as_array("q", q, (self.nq,))
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, qa))

    # ------------------------------------------------------------------ configurations

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> FloatArray:
        """Uniformly random configuration within the joint limits shrunk by ``margin`` [rad]."""
        return rng.uniform(self.lower + margin, self.upper - margin)

    def _fid(self, frame: str) -> int:
        fid = self._frame_ids.get(frame)
        if fid is None:
            fid = self.frame_id(frame)
            self._frame_ids[frame] = fid
        return fid

    def __repr__(self) -> str:
        return (
            f"RobotModel({self.name!r}, space={self.space.name}, nq={self.nq}, "
            f"fingers={list(self.finger_frames)})"
        )


def _check_planar(model: pin.Model, name: str) -> None:
    """Every joint rotates about ``z`` and every placement stays in the ``x-y`` plane."""
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        sname = jm.shortname()
        if sname != "JointModelRZ":
            raise ModelError(
                f"planar robot {name!r}: joint {model.names[jid]!r} should be a revolute joint "
                f"about z (JointModelRZ) but is {sname}"
            )
    placements = [model.jointPlacements[j] for j in range(1, model.njoints)]
    placements += [f.placement for f in model.frames]
    for M in placements:
        R, p = M.rotation, M.translation
        if abs(p[2]) > 1e-12 or np.abs(R[2, :2]).max() > 1e-12 or abs(R[2, 2] - 1.0) > 1e-12:
            raise ModelError(
                f"planar robot {name!r}: placements should be in-plane rotations about z and "
                f"translations with z = 0, but one has translation {p.tolist()} and rotation "
                f"row z {R[2].tolist()}"
            )


def _hessian_tensor(H: FloatArray, nv: int) -> FloatArray:
    """Pinocchio's kinematic Hessian as ``T[i, j, k] = dJ[i, j]/dq_k``.

    Some versions of Pinocchio's Python bindings return the column-major Eigen tensor with
    its memory read as a C-ordered ``(6, nv, nv)`` array; the layout is detected once, by
    comparison with a finite difference on a small reference model.
    """
    if _binding_returns_raw_memory():
        return np.ascontiguousarray(H).ravel().reshape(nv, nv, 6).transpose(2, 1, 0)
    return H


@cache
def _binding_returns_raw_memory() -> bool:
    m = pin.Model()
    j1 = m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "a")
    j2 = m.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([1.0, 0.0, 0.0])), "b")
    fid = m.addFrame(
        pin.Frame("t", j2, pin.SE3(np.eye(3), np.array([1.0, 0.2, 0.0])), pin.FrameType.OP_FRAME)
    )
    d = m.createData()
    q = np.array([0.3, -0.4])
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    pin.computeJointKinematicHessians(m, d)
    H = np.asarray(pin.getFrameKinematicHessian(m, d, fid, _LWA))
    h = 1e-6
    fd = np.zeros((6, 2, 2))
    for k in range(2):
        dq = np.zeros(2)
        dq[k] = h
        Jp = pin.computeFrameJacobian(m, m.createData(), q + dq, fid, _LWA)
        Jm = pin.computeFrameJacobian(m, m.createData(), q - dq, fid, _LWA)
        fd[:, :, k] = (Jp - Jm) / (2 * h)
    raw = np.ascontiguousarray(H).ravel().reshape(2, 2, 6).transpose(2, 1, 0)
    err_direct = float(np.abs(H - fd).max())
    err_raw = float(np.abs(raw - fd).max())
    if min(err_direct, err_raw) > 1e-6:
        raise ModelError(
            "cannot interpret Pinocchio's kinematic Hessian layout "
            f"(errors {err_direct:.2e}, {err_raw:.2e} against finite differences)"
        )
    return err_raw < err_direct
