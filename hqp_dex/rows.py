"""Rows: what a task or a limit contributes to a hierarchy of QPs at one tick.

Both resolvers of the first stage consume tasks and limits through their own small
protocols and never by their type (the way Pink/mink tasks return ``(error, jacobian)`` and
limits ``(G, h)``):

- a **task** (:class:`hqp_dex.tasks.Task`) gives the analytical law (eq. 17) its value and
  Jacobian over ``q~ = (q, eta)`` and its desired value (:meth:`~hqp_dex.tasks.Task.compute`),
  and gives the hierarchy its :class:`TaskRows` (:meth:`~hqp_dex.tasks.Task.rows`): equality
  rows ``A q~_dot = b`` (default: ``J q~_dot = K_t e_t``) or inequality rows
  ``lower <= C q~_dot <= upper`` (e.g. ``w >= w_bar`` for manipulability);
- a **limit** (:class:`hqp_dex.constraints.Limit`) gives the analytical law its cost form
  (value and gradient, eqs. 18-19) and gives the hierarchy its :class:`LimitRows`: bounds of
  single columns of ``q~_dot`` and general rows, as velocity dampers with the limit's own
  parameters.

Every matrix here has ``n = ctx.n`` columns (the size of ``q~`` at the tick) and is in the
units of ``q~_dot`` (rad/s for revolute joints, the chart's unit per second for ``xi``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = ["Bounds", "Equality", "Inequality", "LimitRows", "TaskRows"]


@dataclass(frozen=True, slots=True)
class Equality:
    """Equality rows ``A q~_dot = b``: ``A`` ``(m, n)``, ``b`` ``(m,)``."""

    A: FloatArray
    b: FloatArray

    @property
    def m(self) -> int:
        return int(self.A.shape[0])


@dataclass(frozen=True, slots=True)
class Inequality:
    """Inequality rows ``lower <= C q~_dot <= upper``: ``C`` ``(p, n)``, bounds ``(p,)``
    (infinite where one-sided).

    ``keys`` (optional, ``(p,)``) names each row for the ticks it exists (e.g. the couple of
    fingertips a collision row is for): a hierarchy then knows when a row *first appears*
    and can bring it in without a step in the command (the HQP stage eases its bound in from
    the previous command, :attr:`~hqp_dex.control.hqp_stage.HQPStageConfig.row_entry_time`).
    Rows without keys are taken as they are."""

    C: FloatArray
    lower: FloatArray
    upper: FloatArray
    keys: tuple[str, ...] | None = None

    @property
    def p(self) -> int:
        return int(self.C.shape[0])


@dataclass(frozen=True, slots=True)
class Bounds:
    """Bounds ``lower <= q~_dot[columns] <= upper`` of single columns.

    Attributes:
        columns: Column indices of ``q~_dot`` ``(k,)`` (or a slice).
        lower, upper: ``(k,)`` (infinite where one-sided).
        velocity: ``True`` for a bound on the velocity itself (it always holds), ``False``
            for a damper of a position limit. Where a position limit cannot be reached
            within the velocity bounds (a reference beyond it), the hierarchy keeps the
            velocity bound on the hard level and moves the limit's row to a level of its own
            just below, so that the least-violation command recovers at the velocity bound.
    """

    columns: IntArray | slice
    lower: FloatArray
    upper: FloatArray
    velocity: bool = False


@dataclass(slots=True)
class TaskRows:
    """A task's contribution to the hierarchy at one tick.

    Attributes:
        sigma: The task's value to log (first component for a vector task).
        equality: Its equality rows (``None``: none).
        inequality: Its inequality rows (``None``: none, e.g. far from a threshold where no
            tick can reach it).
    """

    sigma: float
    equality: Equality | None = None
    inequality: Inequality | None = None


@dataclass(slots=True)
class LimitRows:
    """A limit's contribution to the hard level at one tick.

    Attributes:
        bounds: Bounds of single columns (merged into one identity block by the hierarchy).
        rows: General rows (``None``: none at this tick).
        cost: The limit's own cost ``C_cs`` at the tick (unweighted; logged by the hierarchy
            for comparison with the analytical law, never in its command).
    """

    bounds: list[Bounds] = field(default_factory=list)
    rows: Inequality | None = None
    cost: float = 0.0
