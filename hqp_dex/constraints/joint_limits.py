"""Joint-limit avoidance as a cost (section 5.1, eq. 33).

The configuration is safe when every ``q_j`` is in ``[q_lo, q_hi]`` (paper: +-110 deg, chosen far
enough from the mechanical limits). The cost is ``C_JL = sum_j c_j(q_j)`` with

    c_j = k_j exp(delta (q_j - q_lo)^2) - 1   if q_j <= q_lo,
          0                                   if q_lo < q_j <= q_hi,
          k_j exp(delta (q_j - q_hi)^2) - 1   if q_j > q_hi,

(paper: ``k_j = 5``, ``delta = 2``). As printed, ``c_j`` jumps from 0 to ``k_j - 1`` at the safe
bounds: the cost is a trigger for the supervisor (section 4) as much as a barrier; its gradient
``2 k_j delta (q_j - q_b) exp(delta (q_j - q_b)^2)`` is continuous and zero inside the safe range.
The parametrisation of eq. (18) is ``psi = q`` itself.

In a hierarchy of QPs the safe range is a damper on the references (exact: they are
integrated linearly), ``gain (q_lo - q) / T <= q_dot <= gain (q_hi - q) / T`` (bounds of the
joints' columns, :meth:`JointLimits.rows`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex.constraints.cost import CostExpression, CostValue, Limit, check_gain
from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Bounds, LimitRows
from hqp_dex.tasks.task import TaskContext

if TYPE_CHECKING:
    from hqp_dex.robots.symbolic import SymbolicKinematics

FloatArray = NDArray[np.float64]

__all__ = ["JointLimits"]


class JointLimits(Limit):
    """``C_JL`` of eq. (33) over the given joints (default: all active joints).

    Args:
        lower, upper: The safe range ``[q_lo, q_hi]`` [rad]: scalars, or one value per joint
            ``(n_joints,)`` (e.g. a narrower range on some joints).
        k_j, delta: ``k_j`` and ``delta`` of eq. (33).
        joints: The joints (default: all).
        name: Name in logs.
        weight: ``gamma`` of eq. (19).
        damper_gain: Gain of the damper of the rows, in ``(0, 1]``.
    """

    equation = "eq. (33)"

    def __init__(
        self,
        lower: float | ArrayLike,
        upper: float | ArrayLike,
        *,
        k_j: float = 5.0,
        delta: float = 2.0,
        joints: Sequence[int] | None = None,
        name: str = "joint_limits",
        weight: float = 1.0,
        damper_gain: float = 0.5,
    ) -> None:
        super().__init__(name, weight=weight)
        self.damper_gain = check_gain("joint limits: damper_gain", damper_gain)
        self.joints = None if joints is None else np.asarray(joints, dtype=np.int64)
        lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
        n_joints = None if self.joints is None else self.joints.size
        if any(a.ndim > 1 or (a.ndim and n_joints not in (None, a.size)) for a in (lo, hi)):
            raise ModelError(
                f"joint limits: lower and upper should be scalars or one value per joint but "
                f"got shapes {lo.shape} and {hi.shape}"
            )
        if not np.all(np.isfinite(lo) & np.isfinite(hi) & (lo < hi)):
            raise ModelError(
                f"joint limits: expected finite lower < upper but got {lower!r}, {upper!r}"
            )
        self.lower: float | FloatArray = float(lo) if lo.ndim == 0 else lo
        self.upper: float | FloatArray = float(hi) if hi.ndim == 0 else hi
        self.k_j, self.delta = float(k_j), float(delta)

    def terms(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-joint ``c_j`` and ``dc_j/dq_j``."""
        qq = q if self.joints is None else q[self.joints]
        below, above = qq <= self.lower, qq > self.upper
        dev = np.where(below, qq - self.lower, np.where(above, qq - self.upper, 0.0))
        outside = below | above
        e = np.exp(self.delta * dev * dev)
        c = np.where(outside, self.k_j * e - 1.0, 0.0)
        dc = np.where(outside, 2.0 * self.k_j * self.delta * dev * e, 0.0)
        return c, dc

    def evaluate(self, robot: RobotModel, q: FloatArray) -> CostValue:
        c, dc = self.terms(q)
        nq = q.shape[0]
        grad = np.zeros(nq)
        if self.joints is None:
            grad[:] = dc
        else:
            grad[self.joints] = dc
        return CostValue(float(c.sum()), q.copy(), np.eye(nq), grad)

    def cost_expression(self, kin: SymbolicKinematics) -> CostExpression:
        """``C_JL`` of eq. (33) and ``dC_JL/dq`` as expressions of ``kin.q`` (``psi = q``)."""
        import casadi as ca

        nq = kin.nq
        joints = range(nq) if self.joints is None else self.joints.tolist()
        lo = np.broadcast_to(self.lower, (len(joints),))
        hi = np.broadcast_to(self.upper, (len(joints),))
        C = ca.SX(0.0)
        grad = ca.SX.zeros(nq)
        for k, j in enumerate(joints):
            qj = kin.q[j]
            below, above = qj <= float(lo[k]), qj > float(hi[k])
            dev = ca.if_else(below, qj - float(lo[k]), ca.if_else(above, qj - float(hi[k]), 0.0))
            outside = ca.logic_or(below, above)
            e = ca.exp(self.delta * dev * dev)
            C += ca.if_else(outside, self.k_j * e - 1.0, 0.0)
            grad[j] += ca.if_else(outside, 2.0 * self.k_j * self.delta * dev * e, 0.0)
        return CostExpression(C, grad)

    def rows(self, ctx: TaskContext, period: float) -> LimitRows:
        """Bounds of the joints' velocities: the damper of the safe range; the cost ``C_JL``
        at ``ctx.q`` (computed only beyond the range, where it is not zero)."""
        g = self.damper_gain / period
        if self.joints is None:
            qq = ctx.q
            cols: slice | NDArray[np.int64] = slice(0, ctx.robot.nq)
        else:
            qq = ctx.q[self.joints]
            cols = self.joints
        bounds = Bounds(cols, g * (self.lower - qq), g * (self.upper - qq))
        cost = 0.0
        if np.any(qq <= self.lower) or np.any(qq > self.upper):
            cost = float(self.terms(ctx.q)[0].sum())
        return LimitRows([bounds], None, cost)

    def margins(self, q: FloatArray) -> FloatArray:
        """Distance of each joint to the nearer safe bound [rad] (negative beyond it)."""
        qq = q if self.joints is None else q[self.joints]
        return np.minimum(qq - self.lower, self.upper - qq)
