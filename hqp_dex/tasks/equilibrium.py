"""Unit frictionless equilibrium residuals as tasks (section 5.1, eqs. 25-28).

``eps_f = 1/2 f^T f`` with ``f = sum_i n_i^o(xi_i)`` (eq. 25) and ``eps_m = 1/2 m^T m`` with
``m = sum_i c_i^o(xi_i) x n_i^o(xi_i)`` (eq. 26), functions of the contact points
``zeta = (xi_1, ..., xi_N)`` of every finger. Their Jacobians (eqs. 27-28) are
``J = f^T (df/dzeta) (dzeta/dq~)`` and ``J = m^T (dm/dzeta) (dzeta/dq~)``: the first factor comes
from the CasADi chart and normals (built once), ``dzeta/dq~`` selects the passive joints that are
chart coordinates (the contact points of frictional tips are constant, so their columns vanish).
Desired value 0. The tasks apply only while every finger is in the grasp. ``fingers`` chooses
which fingers' contacts enter (default: the first ``n_fingers``), e.g. the three frictionless
tips of one hand while the other hand holds the object.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from hqp_dex.contact.equilibrium import equilibrium_force_moment
from hqp_dex.exceptions import ModelError
from hqp_dex.surfaces.surface import Surface
from hqp_dex.symbolic import BufferedFunction, dense_function
from hqp_dex.tasks.task import Task, TaskContext, TaskValue

__all__ = ["FrictionlessForceResidual", "FrictionlessMomentResidual"]


class _EquilibriumResidual(Task):
    kind = ""

    def __init__(
        self,
        surface: Surface,
        n_fingers: int,
        *,
        name: str,
        gain: float = 1.0,
        max_rate: float | None = None,
        fingers: Sequence[int] | None = None,
    ) -> None:
        super().__init__(name, 1, gain=gain, max_rate=max_rate)
        self.surface = surface
        self.n_fingers = int(n_fingers)
        idx = tuple(range(self.n_fingers)) if fingers is None else tuple(int(i) for i in fingers)
        if len(idx) != self.n_fingers or len(set(idx)) != len(idx) or min(idx, default=0) < 0:
            raise ModelError(
                f"{name}: expected {self.n_fingers} distinct non-negative finger indices but got "
                f"{list(idx)}"
            )
        self.fingers = idx
        dx = surface.dim_xi
        z = ca.SX.sym("zeta", self.n_fingers * dx)
        f, m = equilibrium_force_moment(
            surface, [z[i * dx : (i + 1) * dx] for i in range(self.n_fingers)]
        )
        v = f if self.kind == "force" else m
        eps = 0.5 * ca.dot(v, v)
        fn = dense_function(
            f"eps_{self.kind}", [z], [eps, ca.gradient(eps, z)], ["zeta"], ["eps", "grad"]
        )
        self.function = fn
        self._buf = BufferedFunction(fn)

    def symbolic(self, robot: object) -> ca.Function:
        """``(eps, d eps / d zeta)`` of the contact points ``zeta`` (:attr:`function`)."""
        return self.function

    def applicable(self, ctx: TaskContext) -> bool:
        """Every finger in the grasp with a settled contact, and at least one contact point
        free to slide."""
        if not all(ctx.is_settled(i) for i in self.fingers):
            return False
        return any(bool((ctx.xi_columns(i) >= 0).any()) for i in self.fingers)

    def evaluate(self, zeta: np.ndarray) -> tuple[float, np.ndarray]:
        """``(eps, d eps / d zeta)`` for contact points ``zeta`` ``(N dim_xi,)``."""
        b = self._buf
        b.inputs[0][:] = zeta
        b.eval()
        return float(b.outputs[0][0]), b.outputs[1].copy()

    def compute(self, ctx: TaskContext) -> TaskValue:
        dx = self.surface.dim_xi
        eps, grad = self.evaluate(ctx.eta[list(self.fingers), :dx].ravel())
        J = np.zeros((1, ctx.n))
        for a, i in enumerate(self.fingers):
            for k, col in enumerate(ctx.xi_columns(i)):
                if col >= 0:
                    J[0, col] += grad[a * dx + k]
        return TaskValue(np.array([eps]), J)


class FrictionlessForceResidual(_EquilibriumResidual):
    """``eps_f`` (eqs. 25, 27): the force residual of unit frictionless equilibrium."""

    kind = "force"
    equation = "eqs. (25), (27)"

    def __init__(
        self,
        surface: Surface,
        n_fingers: int,
        *,
        name: str = "eps_f",
        gain: float = 1.0,
        max_rate: float | None = None,
        fingers: Sequence[int] | None = None,
    ) -> None:
        super().__init__(
            surface, n_fingers, name=name, gain=gain, max_rate=max_rate, fingers=fingers
        )


class FrictionlessMomentResidual(_EquilibriumResidual):
    """``eps_m`` (eqs. 26, 28): the moment residual of unit frictionless equilibrium."""

    kind = "moment"
    equation = "eqs. (26), (28)"

    def __init__(
        self,
        surface: Surface,
        n_fingers: int,
        *,
        name: str = "eps_m",
        gain: float = 1.0,
        max_rate: float | None = None,
        fingers: Sequence[int] | None = None,
    ) -> None:
        super().__init__(
            surface, n_fingers, name=name, gain=gain, max_rate=max_rate, fingers=fingers
        )
