"""Constraints as cost functions (section 3.1, eqs. 18-19).

A constraint is a cost ``C(q~)`` that grows as the system comes close to violating it; its
gradient, written through a parametrisation ``psi(q~)`` of the space the constraint lives in,
is (eq. 18)

    grad_q~ C = (d psi / d q~)^+ grad_psi C(psi(q~)),

a fictitious force moving the system away from the constraint. The overall cost is the weighted
sum ``C_Sigma = sum_cs gamma_cs C_cs`` (eq. 19). The constraints of the case study (joint
limits, finger distances) depend on the active joints only, so costs are evaluated from a robot
updated at ``q``; their gradients have zero passive-joint components.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.laws import pinv
from hqp_dex.robots.robot import RobotModel

FloatArray = NDArray[np.float64]

__all__ = ["ConstraintCost", "CostValue", "WeightedCostSum"]


@dataclass(frozen=True)
class CostValue:
    """A cost ``C``, its parametrisation ``psi`` with ``d psi / d q`` and ``grad_psi C``."""

    C: float
    psi: FloatArray
    dpsi_dq: FloatArray
    grad_psi: FloatArray

    def gradient(self, rank_tol: float = 1e-10) -> FloatArray:
        """``grad_q C = (d psi / d q)^+ grad_psi C`` (eq. 18), ``(nq,)``."""
        if self.psi.size == 0 or not np.any(self.grad_psi):
            return np.zeros(self.dpsi_dq.shape[1])
        tol = rank_tol * max(float(np.linalg.norm(self.dpsi_dq)), 1e-300)
        return pinv(self.dpsi_dq, tol) @ self.grad_psi


class ConstraintCost(ABC):
    """A constraint of the first stage as a cost function (section 3.1).

    Attributes:
        name: Name in logs and outputs.
        equation: Where the cost is defined in the paper.
    """

    equation: str = ""

    def __init__(self, name: str) -> None:
        self.name = name

    @abstractmethod
    def evaluate(self, robot: RobotModel, q: FloatArray) -> CostValue:
        """The cost at ``q`` (``robot`` updated at ``q``)."""


class WeightedCostSum:
    """``C_Sigma = sum_cs gamma_cs C_cs`` (eq. 19) and its gradient (eq. 18 per term).

    Args:
        costs: The constraint costs.
        weights: Their positive weights ``gamma_cs``.
    """

    equation = "eq. (19)"

    def __init__(self, costs: Sequence[ConstraintCost], weights: Sequence[float]) -> None:
        if len(costs) != len(weights):
            raise ValueError(f"expected one weight per cost ({len(costs)}) but got {len(weights)}")
        self.costs = tuple(costs)
        self.weights = np.asarray(weights, dtype=np.float64)

    def value(self, robot: RobotModel, q: FloatArray) -> float:
        """``C_Sigma(q)``; updates ``robot`` at ``q``."""
        robot.update(q)
        return float(
            sum(w * c.evaluate(robot, q).C for c, w in zip(self.costs, self.weights, strict=True))
        )

    def value_and_gradient(self, robot: RobotModel, q: FloatArray) -> tuple[float, FloatArray]:
        """``C_Sigma(q)`` and ``grad_q C_Sigma`` ``(nq,)``; updates ``robot`` at ``q``."""
        robot.update(q)
        total, grad = 0.0, np.zeros(robot.nq)
        for c, w in zip(self.costs, self.weights, strict=True):
            v = c.evaluate(robot, q)
            total += w * v.C
            grad += w * v.gradient()
        return total, grad
