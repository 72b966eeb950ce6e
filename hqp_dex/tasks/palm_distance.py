"""Distance between a palm and the object as a task (section 5.1, eq. 32).

With ``p_c^o`` the palm centroid in the object frame and a surface ``S`` around the object given
by ``F(p) = 0``, the task (eq. 32) is ``sigma_P = F(p_c^o)`` while the centroid is inside ``S``
and 0 outside, with desired value 0: it pushes the palm back onto ``S``. Here ``S`` is the
ellipse of semi-axes ``(a, b)`` centred on the object frame, ``F(p) = 1 - (x/a)^2 - (y/b)^2``
(positive inside). The object pose is the desired one (the main task keeps the object there), so
``d p_c^o / d q~ = R_o^T J_P,palm`` over the active joints.

In a hierarchy of QPs the task is, by default, a hard row: the palm stays outside ``S``,
``F + T F_dot <= 0`` damped (``F_dot <= -gain F / T``), for a palm within ``margin`` of ``S``.

:meth:`PalmDistance.use_backend` makes ``F`` and ``dF/dq`` one fused function of
``(q, p_o, R_o)`` (the palm's placement from :class:`~hqp_dex.robots.SymbolicKinematics`), the
compiled loop's form of the task.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from hqp_dex.exceptions import ModelError
from hqp_dex.rows import Inequality, TaskRows
from hqp_dex.tasks.task import Task, TaskContext, TaskValue

if TYPE_CHECKING:
    from hqp_dex.robots.robot import RobotModel
    from hqp_dex.symbolic import BufferedFunction

__all__ = ["PalmDistance"]


class PalmDistance(Task):
    """``sigma_P`` of one palm (eq. 32).

    Args:
        palm: The palm frame.
        semi_axes: ``(a, b)`` of the surface ``S`` [m] (planar).
        hard: In a hierarchy of QPs, ``F <= 0`` on the hard level (default) rather than the
            equality of eq. (32) in its place in the stack.
        damper_gain: Gain of the hard row's damper, in ``(0, 1]``.
        margin: The hard row exists when ``F > -margin``.
    """

    equation = "eq. (32)"

    def __init__(
        self,
        palm: str,
        semi_axes: tuple[float, float],
        *,
        name: str | None = None,
        gain: float = 1.0,
        max_rate: float | None = None,
        hard: bool = True,
        damper_gain: float = 0.5,
        margin: float = 0.5,
    ) -> None:
        super().__init__(name or f"palm_distance_{palm}", 1, gain=gain, max_rate=max_rate)
        if not 0.0 < damper_gain <= 1.0:
            raise ModelError(
                f"palm distance: damper_gain should be in (0, 1] but got {damper_gain}"
            )
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ModelError(f"palm distance: margin should be finite and >= 0 but got {margin}")
        self.hard = bool(hard)
        self.damper_gain = float(damper_gain)
        self.margin = float(margin)
        if not (semi_axes[0] > 0 and semi_axes[1] > 0):
            raise ModelError(f"palm distance: semi-axes should be positive but got {semi_axes}")
        self.palm = palm
        self.axes = np.asarray(semi_axes, dtype=np.float64)
        self._fused: BufferedFunction | None = None
        self._fused_model: object = None

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate ``F`` and ``dF/dq`` by ``backend``: ``"python"`` (Pinocchio, the reference)
        or one fused function of ``(q, p_o, R_o)`` (``"vm"``, ``"c"``) serving every robot with
        ``robot``'s Pinocchio model.

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler.
        """
        from hqp_dex.codegen.backend import fused_buffers

        self._fused = fused_buffers(lambda: self.symbolic(robot), backend)
        self._fused_model = robot.model

    def symbolic(self, robot: RobotModel) -> Any:
        """``F`` of eq. (32) and ``dF/dq`` ``(1, nq)`` as one CasADi function of ``q`` [rad],
        the object position ``p_o`` [m] and rotation ``R_o`` (inputs ``q``, ``p_o``, ``R_o``;
        outputs ``F``, ``dF_dq``).

        Raises:
            ModelError: semi-axes that do not match the robot's space.
        """
        import casadi as ca

        from hqp_dex.robots.symbolic import SymbolicKinematics
        from hqp_dex.symbolic import c_identifier, dense_function

        d = robot.space.dim_p
        if self.axes.size != d:
            raise ModelError(
                f"palm distance: expected {d} semi-axes for a {robot.space.name} robot but got "
                f"{self.axes.size}"
            )
        kin = SymbolicKinematics(robot, [self.palm])
        p, _ = kin.placement(self.palm)
        p_o, R_o = ca.SX.sym("p_o", d), ca.SX.sym("R_o", d, d)
        sc = ca.mtimes(R_o.T, p - p_o) / ca.DM(self.axes)
        F = 1.0 - ca.dot(sc, sc)
        return dense_function(
            f"palm_distance_{c_identifier(robot.name)}_{c_identifier(self.palm)}",
            [kin.q, p_o, R_o],
            [F, ca.jacobian(F, kin.q)],
            ["q", "p_o", "R_o"],
            ["F", "dF_dq"],
        )

    def _fused_at(self, ctx: TaskContext) -> tuple[float, np.ndarray] | None:
        """``F`` and ``dF/dq`` ``(nq,)`` from the fused function at ``ctx`` (``None``: Python)."""
        f = self._fused
        if f is None or self._fused_model is not ctx.robot.model:
            return None
        q, p_o, R_o = f.inputs
        if not (
            np.array_equal(q, ctx.q)
            and np.array_equal(p_o, ctx.p_o)
            and np.array_equal(R_o, ctx.R_o)
        ):
            q[:], p_o[:], R_o[:] = ctx.q, ctx.p_o, ctx.R_o
            f.eval()
        return float(f.outputs[0][0]), f.outputs[1][0]

    def implicit(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        """``F(p)`` and ``dF/dp`` (object frame)."""
        s = p / self.axes
        return 1.0 - float(s @ s), -2.0 * s / self.axes

    def _centroid(self, ctx: TaskContext) -> np.ndarray:
        """``p_c^o``: the palm in the object frame."""
        p, _ = ctx.robot.frame_pose(self.palm)
        return ctx.R_o.T @ (p - ctx.p_o)

    def value_at(self, p_palm: np.ndarray, p_o: np.ndarray, R_o: np.ndarray) -> float:
        """``F(p_c^o)`` for a palm at ``p_palm`` and an object at ``(p_o, R_o)`` (world frame)."""
        return self.implicit(R_o.T @ (p_palm - p_o))[0]

    def value(self, ctx: TaskContext) -> float:
        """``F(p_c^o)`` at ``ctx`` (positive inside ``S``)."""
        fused = self._fused_at(ctx)
        if fused is not None:
            return fused[0]
        return self.implicit(self._centroid(ctx))[0]

    def implicit_row(self, ctx: TaskContext) -> tuple[float, np.ndarray]:
        """``F(p_c^o)`` and ``dF/dq~`` ``(ctx.n,)`` at any palm position, inside ``S`` or not:
        the row of the hard level of the HQP first stage (``F <= 0`` linearised,
        :mod:`hqp_dex.control.hqp_stage`)."""
        robot = ctx.robot
        J = np.zeros(ctx.n)
        fused = self._fused_at(ctx)
        if fused is not None:
            J[: robot.nq] = fused[1]
            return fused[0], J
        F, dF = self.implicit(self._centroid(ctx))
        J[: robot.nq] = dF @ ctx.R_o.T @ robot.frame_jacobian(self.palm)[: robot.space.dim_p]
        return F, J

    def rows(self, ctx: TaskContext, period: float) -> TaskRows:
        """Hard (default): ``F_dot <= -gain F / T`` within ``margin`` of ``S``; otherwise the
        equality of eq. (32)."""
        if not self.hard:
            return super().rows(ctx, period)
        F = self.value(ctx)
        sigma = max(F, 0.0)
        if F + self.margin <= 0.0:  # farther, no tick can reach S
            return TaskRows(sigma)
        F, row = self.implicit_row(ctx)
        ineq = Inequality(
            row[None, :],
            np.array([-np.inf]),
            np.array([-self.damper_gain * F / period]),
            (self.name,),
        )
        return TaskRows(sigma, inequality=ineq)

    def compute(self, ctx: TaskContext) -> TaskValue:
        if self.value(ctx) <= 0.0:  # outside S: no Jacobian needed
            return TaskValue(np.zeros(1), np.zeros((1, ctx.n)))
        F, row = self.implicit_row(ctx)
        return TaskValue(np.array([F]), row[None, :])
