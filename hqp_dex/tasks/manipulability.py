"""Manipulability of a finger as a task (section 5.1, eqs. 29-31).

``w_i(q) = sqrt(det(J_i J_i^T))`` (eq. 29) with ``J_i`` the Jacobian of the arm ending with finger
``i`` (eq. 2); the task function (eq. 30) is

    sigma_w = 1/2 (w_bar - w)^2   if w < w_bar,     0 otherwise,

with desired value 0. Its Jacobian is ``J_sigma = -(w_bar - w) dw/dq`` below the threshold (and 0
above), where ``dw/dq_k = w tr((J J^T)^-1 J (dJ/dq_k)^T)`` uses the kinematic Hessian of the
finger frame. (Eq. 31 as printed, ``1/(2w) d/dq sqrt(det(J J^T))``, is not the derivative of
eq. 30; the form above is, and the finite-difference test checks it.)

In a hierarchy of QPs the task is the inequality ``w >= w_bar`` itself, linearised as
``dw/dq q_dot >= K_w (w_bar - w)``, with a row only within ``margin`` of the threshold (farther,
no one-tick step can reach it); the manipulability tasks of all fingers share one level.

:class:`FusedManipulability` is ``w`` and ``dw/dq`` of one frame as one CasADi function of
``q`` (the frame Jacobian from :class:`~hqp_dex.robots.SymbolicKinematics`, ``dw/dq`` by
automatic differentiation, which is the formula above), evaluated by CasADi's VM or as
compiled C: :meth:`Manipulability.use_backend` (the compiled loop).
"""

from __future__ import annotations

import math
import weakref

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Inequality, TaskRows
from hqp_dex.symbolic import c_identifier, dense_function
from hqp_dex.tasks.task import Task, TaskContext, TaskValue

FloatArray = NDArray[np.float64]

__all__ = [
    "FusedManipulability",
    "Manipulability",
    "fused_manipulability",
    "manipulability",
    "manipulability_function",
]


def manipulability(
    robot: RobotModel, frame: str, *, gradient: bool = False
) -> tuple[float, FloatArray | None]:
    """``w = sqrt(det(J J^T))`` of ``frame`` at the robot's current configuration, and
    (optionally) ``dw/dq`` ``(nq,)`` (from the kinematic Hessian, computed on demand)."""
    J = robot.frame_jacobian(frame)
    JJt = J @ J.T
    det = float(np.linalg.det(JJt))
    w = math.sqrt(max(det, 0.0))
    if not gradient:
        return w, None
    H = robot.frame_hessian(frame)
    A = np.linalg.solve(JJt, J)  # (J J^T)^-1 J
    return w, w * np.einsum("ab,abk->k", A, H)


def manipulability_function(robot: RobotModel, frame: str) -> ca.Function:
    """``w`` of eq. (29) and ``dw/dq`` ``(nq,)`` of ``frame`` as one CasADi function of ``q``
    (inputs ``q``; outputs ``w``, ``dw``)."""
    from hqp_dex.robots.symbolic import SymbolicKinematics

    kin = SymbolicKinematics(robot, [frame])
    J = kin.jacobian(frame)
    w = ca.sqrt(ca.fmax(ca.det(ca.mtimes(J, J.T)), 0.0))
    name = f"manipulability_{c_identifier(robot.name)}_{c_identifier(frame)}"
    return dense_function(name, [kin.q], [w, ca.gradient(w, kin.q)], ["q"], ["w", "dw"])


class FusedManipulability:
    """``w`` (eq. 29) and ``dw/dq`` ``(nq,)`` of one frame as one fused function, evaluated at
    the robot's last :meth:`~hqp_dex.robots.RobotModel.update` (what :func:`manipulability`
    reads), once per configuration: the task's rows, its value and the controller's record of
    ``w`` in one tick share one evaluation (:func:`fused_manipulability`).

    Args:
        robot: The robot.
        frame: The finger frame.
        backend: ``"vm"`` or ``"c"`` (:mod:`hqp_dex.codegen.backend`).
    """

    def __init__(self, robot: RobotModel, frame: str, backend: str) -> None:
        from hqp_dex.codegen.backend import buffered

        f = manipulability_function(robot, frame)
        self.robot = robot
        self.frame = frame
        self._f = buffered(f, backend)  # type: ignore[arg-type]
        self._f.inputs[0][:] = np.nan  # no configuration evaluated yet

    def __call__(self) -> tuple[float, FloatArray]:
        """``w`` and ``dw/dq`` (a buffer, overwritten when the configuration changes)."""
        f = self._f
        q = self.robot.updated_q
        if not np.array_equal(q, f.inputs[0]):
            f.inputs[0][:] = q
            f.eval()
        return float(f.outputs[0][0]), f.outputs[1]


_FUSED: weakref.WeakKeyDictionary[RobotModel, dict[tuple[str, str], FusedManipulability]] = (
    weakref.WeakKeyDictionary()
)


def fused_manipulability(robot: RobotModel, frame: str, backend: str) -> FusedManipulability:
    """The one :class:`FusedManipulability` of ``(robot, frame, backend)`` (built on first
    use, kept while the robot lives)."""
    per_robot = _FUSED.setdefault(robot, {})
    key = (frame, backend)
    if key not in per_robot:
        per_robot[key] = FusedManipulability(robot, frame, backend)
    return per_robot[key]


class Manipulability(Task):
    """``sigma_w_i`` of one finger (eq. 30) with threshold ``w_bar``.

    Args:
        frame: The finger frame.
        threshold: ``w_bar`` (paper: 2.55).
        margin: In a hierarchy of QPs, the row exists when ``w < w_bar + margin``.
        damping: In a hierarchy of QPs, the damping of its level (:attr:`Task.damping`).
    """

    equation = "eqs. (29)-(31)"
    group = "manipulability"

    def __init__(
        self,
        frame: str,
        threshold: float,
        *,
        name: str | None = None,
        gain: float = 1.0,
        max_rate: float | None = None,
        margin: float = 0.5,
        damping: float = 0.0,
    ) -> None:
        super().__init__(name or f"manipulability_{frame}", 1, gain=gain, max_rate=max_rate)
        if not (math.isfinite(damping) and damping >= 0.0):
            raise ModelError(
                f"manipulability: damping should be finite and >= 0 but got {damping!r}"
            )
        self.damping = float(damping)
        self.frame = frame
        self.threshold = float(threshold)
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ModelError(f"manipulability: margin should be finite and >= 0 but got {margin!r}")
        self.margin = float(margin)
        self._fused: FusedManipulability | None = None

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate ``w`` and ``dw/dq`` by ``backend``: ``"python"`` (:func:`manipulability`,
        Pinocchio) or one :class:`FusedManipulability` of ``robot`` (``"vm"``, ``"c"``); a
        context of another robot falls back to Python."""
        self._fused = (
            None if backend == "python" else fused_manipulability(robot, self.frame, backend)
        )

    def symbolic(self, robot: RobotModel) -> ca.Function:
        """``w`` and ``dw/dq`` of the finger (:func:`manipulability_function`)."""
        return manipulability_function(robot, self.frame)

    def _w(self, ctx: TaskContext, gradient: bool) -> tuple[float, FloatArray | None]:
        fused = self._fused
        if fused is not None and fused.robot is ctx.robot:
            w, dw = fused()
            return w, (dw.copy() if gradient else None)
        return manipulability(ctx.robot, self.frame, gradient=gradient)

    def sigma_of(self, w: float) -> float:
        """``sigma_w`` of eq. (30) for the manipulability ``w``."""
        gap = self.threshold - w
        return 0.5 * gap * gap if gap > 0.0 else 0.0

    def inequality_row(self, ctx: TaskContext, margin: float) -> tuple[float, FloatArray | None]:
        """``w`` and, when ``w < w_bar + margin``, ``dw/dq~`` ``(ctx.n,)`` (else ``None``): the
        row of ``w >= w_bar`` (linearised) in the HQP first stage
        (:mod:`hqp_dex.control.hqp_stage`)."""
        w, _ = self._w(ctx, False)
        if w >= self.threshold + margin:
            return w, None
        w, dw = self._w(ctx, True)
        row = np.zeros(ctx.n)
        row[: ctx.robot.nq] = dw
        return w, row

    def rows(self, ctx: TaskContext, period: float) -> TaskRows:
        """``dw/dq~ q~_dot >= K_w (w_bar - w)`` within ``margin`` of the threshold."""
        w, dw = self.inequality_row(ctx, self.margin)
        if dw is None:
            return TaskRows(self.sigma_of(w))
        ineq = Inequality(
            dw[None, :],
            np.array([self.gain * (self.threshold - w)]),
            np.array([np.inf]),
            (self.name,),
        )
        return TaskRows(self.sigma_of(w), inequality=ineq)

    def compute(self, ctx: TaskContext) -> TaskValue:
        J = np.zeros((1, ctx.n))
        w, _ = self._w(ctx, False)
        if w >= self.threshold:
            return TaskValue(np.zeros(1), J)
        w, dw = self._w(ctx, True)
        gap = self.threshold - w
        J[0, : ctx.robot.nq] = -gap * dw  # type: ignore[operator]
        return TaskValue(np.array([self.sigma_of(w)]), J)
