"""Constraints as cost functions (section 3.1, eqs. 18-19).

A constraint is a cost ``C(q~)`` that grows as the system comes close to violating it; its
gradient, written through a parametrisation ``psi(q~)`` of the space the constraint lives in,
is (eq. 18)

    grad_q~ C = (d psi / d q~)^+ grad_psi C(psi(q~)),

a fictitious force moving the system away from the constraint. The overall cost is the weighted
sum ``C_Sigma = sum_cs gamma_cs C_cs`` (eq. 19). The constraints of the case study (joint
limits, finger distances) depend on the active joints only, so costs are evaluated from a robot
updated at ``q``; their gradients have zero passive-joint components.

A limit may also give its cost as CasADi expressions of ``q`` (:meth:`Limit.cost_expression`,
a :class:`CostExpression`); :meth:`WeightedCostSum.use_backend` then makes ``C_Sigma`` and the
gradient of every such limit one fused function of ``q`` (evaluated by CasADi's VM or as
compiled C, the compiled loop), and only the pseudo-inverse of eq. (18) of a
non-trivial parametrisation is left to numpy, when its ``grad_psi C`` is not zero.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex._validation import as_array
from hqp_dex.exceptions import ModelError
from hqp_dex.hqp.laws import pinv
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import LimitRows
from hqp_dex.tasks.task import TaskContext

if TYPE_CHECKING:
    from hqp_dex.robots.symbolic import SymbolicKinematics
    from hqp_dex.symbolic import BufferedFunction

FloatArray = NDArray[np.float64]

__all__ = [
    "CostExpression",
    "CostValue",
    "Limit",
    "WeightedCostSum",
    "check_gain",
    "check_nonnegative",
    "damper",
]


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


@dataclass(frozen=True)
class CostExpression:
    """A limit's cost as CasADi expressions of the configuration symbol ``q`` of a
    :class:`~hqp_dex.robots.SymbolicKinematics` (the symbolic form of :meth:`Limit.evaluate`).

    Attributes:
        C: The cost ``C(q)``, scalar SX.
        grad_psi: ``grad_psi C`` ``(p, 1)`` SX; entries of the parametrisation that do not
            contribute (e.g. couples of fingers farther than ``d_s``) are 0.
        dpsi_dq: ``d psi / d q`` ``(p, nq)`` SX, rows of non-contributing entries 0 (so that its
            pseudo-inverse acts on the contributing ones only); ``None`` when ``psi = q`` and
            the gradient of eq. (18) is ``grad_psi C`` itself.
    """

    C: Any
    grad_psi: Any
    dpsi_dq: Any | None = None


class Limit(ABC):
    """A constraint of the first stage: a limit the configuration must respect.

    Both resolvers consume a limit through this protocol only, never by its type:

    - the analytical law (eq. 17 with the supervisor of section 4) takes its **cost form**,
      :meth:`evaluate` (value, parametrisation and gradient, eqs. 18-19), summed with the
      weight ``weight`` (``gamma_cs`` of eq. 19) by :class:`WeightedCostSum`;
    - the hierarchy of QPs takes its **rows**, :meth:`rows`: bounds and general rows of
      ``q~_dot`` on the hard level, a velocity damper with the limit's own parameters.

    A limit without a cost form in the paper (velocity bounds, chart domains) sets
    ``has_cost = False``: the analytical law has no term for it.

    Attributes:
        name: Name in logs and outputs.
        weight: ``gamma_cs`` of eq. (19) (> 0).
        equation: Where the limit is defined in the paper.
        has_cost: Whether :meth:`evaluate` is a cost of eqs. (18)-(19).
    """

    equation: str = ""
    has_cost: bool = True

    def __init__(self, name: str, *, weight: float = 1.0) -> None:
        if not (math.isfinite(weight) and weight > 0.0):
            raise ModelError(f"limit {name!r}: weight should be finite and > 0 but got {weight!r}")
        self.name = name
        self.weight = float(weight)

    def evaluate(self, robot: RobotModel, q: FloatArray) -> CostValue:
        """The cost at ``q`` (``robot`` updated at ``q``); default: none (zero)."""
        nq = q.shape[0]
        return CostValue(0.0, np.zeros(0), np.zeros((0, nq)), np.zeros(0))

    def cost_expression(self, kin: SymbolicKinematics) -> CostExpression | None:
        """The cost of :meth:`evaluate` as expressions of ``kin.q`` (the same values), for
        :meth:`WeightedCostSum.use_backend`; default ``None``: the cost is evaluated in
        Python."""
        return None

    @abstractmethod
    def rows(self, ctx: TaskContext, period: float) -> LimitRows:
        """The limit's bounds and rows of ``q~_dot`` at ``ctx`` (``ctx.robot`` updated at
        ``ctx.q``) for a control period ``period`` [s]."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


def damper(gain: float, period: float, margin: FloatArray | float) -> FloatArray | float:
    """The velocity damper of a quantity ``g`` that must stay ``>= g_min``:
    ``g_dot >= gain (g_min - g) / T`` with ``margin = g_min - g``, so that, to first order,
    ``g(k+1) - g_min >= (1 - gain) (g(k) - g_min)`` (``0 < gain <= 1``)."""
    return gain * margin / period


def check_gain(name: str, gain: float) -> float:
    """A damper gain in ``(0, 1]``, or :class:`~hqp_dex.exceptions.ModelError`."""
    g = float(gain)
    if not 0.0 < g <= 1.0:
        raise ModelError(f"{name} should be in (0, 1] but got {gain!r}")
    return g


def check_nonnegative(name: str, value: float) -> float:
    """A finite value ``>= 0``, or :class:`~hqp_dex.exceptions.ModelError`."""
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise ModelError(f"{name} should be finite and >= 0 but got {value!r}")
    return v


class WeightedCostSum:
    """``C_Sigma = sum_cs gamma_cs C_cs`` (eq. 19) and its gradient (eq. 18 per term).

    Args:
        limits: The limits; those without a cost form (``has_cost = False``) are left out.
        weights: Their positive weights ``gamma_cs`` (default: each limit's ``weight``).
    """

    equation = "eq. (19)"

    def __init__(self, limits: Sequence[Limit], weights: Sequence[float] | None = None) -> None:
        if weights is not None and len(limits) != len(weights):
            raise ModelError(
                f"expected one weight per limit ({len(limits)}) but got {len(weights)}"
            )
        w = [lim.weight for lim in limits] if weights is None else list(weights)
        keep = [k for k, lim in enumerate(limits) if lim.has_cost]
        self.limits = tuple(limits)
        self.costs = tuple(limits[k] for k in keep)
        self.weights = np.asarray([w[k] for k in keep], dtype=np.float64)
        self._fused: _FusedCost | None = None
        self.backend = "python"

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate the costs that have a :meth:`Limit.cost_expression` as one fused function
        of ``q`` by ``backend`` (``"vm"`` or ``"c"``; ``"python"``: every cost by
        :meth:`Limit.evaluate`, the reference). The others stay in Python, summed in. The
        fused function serves every robot with ``robot``'s Pinocchio model (the supervisor's
        copy for predictions too).

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler.
        """
        from hqp_dex.codegen.backend import check_backend

        check_backend(backend)
        self._fused = None if backend == "python" else _FusedCost(self, robot, backend)
        self.backend = backend

    def function(self, robot: RobotModel) -> Any:
        """The fused function of :meth:`use_backend`: input ``q`` [rad]; outputs ``C`` (the
        weighted sum of the costs with a :meth:`Limit.cost_expression`), ``grad`` (the
        weighted gradients of those with ``psi = q``), then ``dpsi_<limit>`` and
        ``grad_psi_<limit>`` of each of the others, whose gradient is
        ``gamma (d psi / d q)^+ grad_psi C`` (eq. 18)."""
        return _cost_function(self, robot)[0]

    def value(self, robot: RobotModel, q: FloatArray) -> float:
        """``C_Sigma(q)``; updates ``robot`` at ``q`` (with a fused function, only when a cost
        is evaluated in Python)."""
        fused = self._fused
        if fused is not None and fused.model is robot.model:
            return fused.evaluate(robot, q, gradient=False)[0]
        robot.update(q)
        return float(
            sum(w * c.evaluate(robot, q).C for c, w in zip(self.costs, self.weights, strict=True))
        )

    def value_and_gradient(self, robot: RobotModel, q: FloatArray) -> tuple[float, FloatArray]:
        """``C_Sigma(q)`` and ``grad_q C_Sigma`` ``(nq,)``; updates ``robot`` at ``q`` (with a
        fused function, only when a cost is evaluated in Python)."""
        fused = self._fused
        if fused is not None and fused.model is robot.model:
            return fused.evaluate(robot, q, gradient=True)
        robot.update(q)
        total, grad = 0.0, np.zeros(robot.nq)
        for c, w in zip(self.costs, self.weights, strict=True):
            v = c.evaluate(robot, q)
            total += w * v.C
            grad += w * v.gradient()
        return total, grad


def _cost_function(total: WeightedCostSum, robot: RobotModel) -> tuple[Any, list[Any]]:
    """The function of :meth:`WeightedCostSum.function`, and the list of ``(gamma, index of
    d psi / d q)`` of its projected costs and ``(gamma, limit)`` of those left to Python."""
    import casadi as ca

    from hqp_dex.robots.symbolic import SymbolicKinematics
    from hqp_dex.symbolic import c_identifier, dense_function

    kin = SymbolicKinematics(robot)
    C = ca.SX(0.0)
    g = ca.SX.zeros(robot.nq)
    outs: list[Any] = []
    names = ["C", "grad"]
    projected: list[tuple[float, int]] = []
    python: list[tuple[float, Limit]] = []
    for lim, w in zip(total.costs, total.weights, strict=True):
        e = lim.cost_expression(kin)
        if e is None:
            python.append((float(w), lim))
            continue
        C += float(w) * e.C
        if e.dpsi_dq is None:
            g += float(w) * e.grad_psi
        else:
            projected.append((float(w), 2 + len(outs)))
            outs += [e.dpsi_dq, e.grad_psi]
            names += [f"dpsi_{c_identifier(lim.name)}", f"grad_psi_{c_identifier(lim.name)}"]
    f = dense_function(f"cost_sum_{c_identifier(robot.name)}", [kin.q], [C, g, *outs], ["q"], names)
    return f, [projected, python]


class _FusedCost:
    """The costs of a :class:`WeightedCostSum` with a symbolic form as one function of ``q``
    (:meth:`WeightedCostSum.function`), the others evaluated in Python."""

    def __init__(self, total: WeightedCostSum, robot: RobotModel, backend: str) -> None:
        from hqp_dex.codegen.backend import buffered

        f, (projected, python) = _cost_function(total, robot)
        self.projected: list[tuple[float, int]] = projected
        self.python: list[tuple[float, Limit]] = python
        self.model = robot.model
        self.nq = robot.nq
        self._f: BufferedFunction = buffered(f, backend)  # type: ignore[arg-type]

    def evaluate(
        self, robot: RobotModel, q: FloatArray, gradient: bool
    ) -> tuple[float, FloatArray]:
        f = self._f
        try:
            f.inputs[0][:] = q
        except ValueError:
            as_array("q", q, (self.nq,))
            raise
        f.eval()
        out = f.outputs
        total = float(out[0][0])
        grad = out[1].copy() if gradient else out[1]
        if gradient:
            for w, k in self.projected:
                g_psi = out[k + 1]
                if g_psi.any():
                    D = out[k]
                    tol = 1e-10 * max(float(np.linalg.norm(D)), 1e-300)
                    grad += w * (pinv(D, tol) @ g_psi)
        if self.python:
            robot.update(q)
            for w, lim in self.python:
                v = lim.evaluate(robot, q)
                total += w * v.C
                if gradient:
                    grad += w * v.gradient()
        return total, grad
