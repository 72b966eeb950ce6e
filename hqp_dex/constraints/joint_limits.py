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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.cost import ConstraintCost, CostValue
from hqp_dex.robots.robot import RobotModel

FloatArray = NDArray[np.float64]

__all__ = ["JointLimits"]


class JointLimits(ConstraintCost):
    """``C_JL`` of eq. (33) over the given joints (default: all)."""

    equation = "eq. (33)"

    def __init__(
        self,
        lower: float,
        upper: float,
        *,
        k_j: float = 5.0,
        delta: float = 2.0,
        joints: Sequence[int] | None = None,
        name: str = "joint_limits",
    ) -> None:
        super().__init__(name)
        self.lower, self.upper = float(lower), float(upper)
        self.k_j, self.delta = float(k_j), float(delta)
        self.joints = None if joints is None else np.asarray(joints, dtype=np.int64)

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

    def margins(self, q: FloatArray) -> FloatArray:
        """Distance of each joint to the nearer safe bound [rad] (negative beyond it)."""
        qq = q if self.joints is None else q[self.joints]
        return np.minimum(qq - self.lower, self.upper - qq)
