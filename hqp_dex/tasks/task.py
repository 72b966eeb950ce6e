"""Secondary tasks of the first stage (section 3.1): the base class and the context they read.

A task is a function ``sigma_t(q~)`` of the active and passive joints ``q~ = (q, eta)`` of the
fingers in the grasp, with its Jacobian ``J_t = d sigma_t / d q~``, a desired value
``sigma_td`` and a gain ``K_t``; its error is ``e_t = sigma_td - sigma_t`` (section 3.1). A task
implements :meth:`Task.compute` (value and Jacobian at a :class:`TaskContext`); the analytical
law and the supervisor use nothing else. The hierarchy of QPs reads :meth:`Task.rows`, by
default the equality ``J_t q~_dot = K_t e_t``; a task whose natural form there is an
inequality (manipulability ``w >= w_bar``, the palm outside ``S``) overrides it. Neither
resolver knows a task's type.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact.extended_finger import ExtendedFinger
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Equality, TaskRows

FloatArray = NDArray[np.float64]

__all__ = ["Task", "TaskContext", "TaskValue"]


@dataclass
class TaskContext:
    """What a task may read at the current references ``(q_d, eta_d)``.

    Attributes:
        robot: The robot, updated at ``q`` (with kinematic Hessians when a task needs them).
        q: Active joints ``q_d`` [rad], ``(nq,)``.
        eta: All contact variables of every finger, ``(N, dim_eta)``.
        fingers: All extended fingers (tip order).
        active: Indices of the fingers in the grasp, in the order of ``q~``'s passive block.
        eta_columns: Per finger index, the columns of ``q~`` of its passive joints (empty for a
            finger out of the grasp), in the order of ``finger.varying``.
        p_o, R_o: Object pose used by object-relative tasks (the desired one) [m], ``(d,)``,
            ``(d, d)``.
        n: Size of ``q~`` (``nq + n_eta`` of the grasp).
        settled: Fingers whose contact has settled (default: all in the grasp); tasks that
            move contact points wait for them.
    """

    robot: RobotModel
    q: FloatArray
    eta: FloatArray
    fingers: tuple[ExtendedFinger, ...]
    active: tuple[int, ...]
    eta_columns: tuple[NDArray[np.int64], ...]
    p_o: FloatArray
    R_o: FloatArray
    n: int
    settled: tuple[int, ...] | None = None

    @classmethod
    def build(
        cls,
        robot: RobotModel,
        q: FloatArray,
        eta: FloatArray,
        fingers: tuple[ExtendedFinger, ...],
        active: tuple[int, ...],
        p_o: FloatArray,
        R_o: FloatArray,
        settled: tuple[int, ...] | None = None,
    ) -> TaskContext:
        """The context of a grasp: passive columns laid out after the ``nq`` active ones."""
        cols: list[NDArray[np.int64]] = [np.zeros(0, dtype=np.int64) for _ in fingers]
        start = robot.nq
        for i in active:
            k = fingers[i].n_eta
            cols[i] = np.arange(start, start + k, dtype=np.int64)
            start += k
        return cls(robot, q, eta, fingers, active, tuple(cols), p_o, R_o, start, settled)

    def is_settled(self, i: int) -> bool:
        """Whether finger ``i`` is in the grasp with a settled contact."""
        return i in (self.active if self.settled is None else self.settled)

    def xi_columns(self, i: int) -> NDArray[np.int64]:
        """Columns of ``q~`` of the varying chart coordinates of finger ``i`` (may be empty),
        aligned with the components of ``xi_i`` they move (``-1`` for a constant one)."""
        f = self.fingers[i]
        out = np.full(f.space.dim_xi, -1, dtype=np.int64)
        cols = self.eta_columns[i]
        for k, j in enumerate(f.varying):
            if j < f.space.dim_xi and cols.size:
                out[j] = cols[k]
        return out


@dataclass(frozen=True)
class TaskValue:
    """A task's value ``sigma`` ``(m,)`` and Jacobian ``J`` ``(m, n)`` at one context."""

    sigma: FloatArray
    J: FloatArray


class Task(ABC):
    """A secondary task ``sigma_t(q~)`` with desired value, gain and equation reference.

    Attributes:
        name: Unique name (used in logs and outputs).
        dim: Number of components ``m``.
        gain: ``K_t`` [1/s] (scalar: ``K_t = gain I``).
        desired: ``sigma_td`` ``(m,)``.
        equation: Where the task is defined in the paper.
        max_rate: Optional bound on the norm of the task's velocity command ``J^+ K_t e_t`` in
            ``q~`` space (``None``: no bound), so that a far goal does not command fast joints.
        hard: In a hierarchy of QPs, put the task's rows on the hard level with the limits
            instead of in its place in the stack (the analytical law ignores it).
        group: In a hierarchy of QPs, consecutive tasks of the same group share one level
            (named after the group); ``None``: a level of its own, named after the task.
        damping: In a hierarchy of QPs, the Levenberg-Marquardt damping ``lambda`` of the
            task's level (the largest of a group's; 0: none), in the variables of the stage
            (``y = W^(1/2) q~_dot``): near an algorithmic singularity the level trades its
            residual against ``lambda^2 |y|^2`` instead of asking an unbounded velocity (see
            :class:`~hqp_dex.hqp.HierarchicalSolver` for the definition).
    """

    equation: str = ""
    hard: bool = False
    group: str | None = None
    damping: float = 0.0

    def __init__(
        self,
        name: str,
        dim: int,
        *,
        gain: float = 1.0,
        desired: FloatArray | None = None,
        max_rate: float | None = None,
    ) -> None:
        self.name = name
        self.dim = int(dim)
        self.gain = float(gain)
        self.desired = (
            np.zeros(self.dim) if desired is None else np.asarray(desired, dtype=np.float64)
        )
        self.max_rate = max_rate

    def applicable(self, ctx: TaskContext) -> bool:
        """Whether the task is defined at ``ctx`` (e.g. the equilibrium residuals need every
        tip in the grasp); an inapplicable task is kept out of the stack."""
        return True

    @abstractmethod
    def compute(self, ctx: TaskContext) -> TaskValue:
        """Value ``sigma_t`` and Jacobian ``J_t`` (``(dim, ctx.n)``) at ``ctx``."""

    def symbolic(self, robot: RobotModel) -> Any:
        """The task's fused CasADi function (what the compiled loop evaluates and
        ``hqp-dex codegen`` exports), or ``None`` (default: the task has no symbolic form)."""
        return None

    def error(self, value: TaskValue) -> FloatArray:
        """``e_t = sigma_td - sigma_t``."""
        return self.desired - value.sigma

    def rows(self, ctx: TaskContext, period: float) -> TaskRows:
        """The task's rows of ``q~_dot`` in a hierarchy of QPs at ``ctx`` (called only when
        :meth:`applicable`), for a control period ``period`` [s]: by default the equality
        ``J_t q~_dot = K_t e_t`` of its value and Jacobian."""
        v = self.compute(ctx)
        return TaskRows(float(v.sigma[0]), Equality(v.J, self.gain * self.error(v)))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, dim={self.dim}, gain={self.gain})"
