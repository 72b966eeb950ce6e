"""One priority level of a hierarchy: equality rows (a task) and inequality rows (limits).

A level ``k`` of the hierarchy holds

* equality rows ``A_k x = b_k`` (a task, e.g. ``J_t x = K_t e_t`` of eq. (17)), and
* inequality rows ``lower_k <= C_k x <= upper_k`` (limits; one-sided rows use ``+-inf``),

and its meaning, as in Kanoun, Lamiraux & Wieber (2011), *Kinematic control of redundant
manipulators: generalizing the task-priority framework to inequality tasks*, IEEE T-RO 27(4),
is the least-squares problem

.. math::

    \\min_{x,\\,w_k} \\; \\|A_k x - b_k\\|^2 + \\|w_k\\|^2
    \\quad \\text{s.t.} \\quad lower_k \\le C_k x - w_k \\le upper_k ,

solved over the set left optimal by the levels above it. The slack ``w_k`` measures how much
each inequality row is violated (zero when the row holds); the residual ``A_k x - b_k`` how much
each equality row is. The units of a row are those of its task (e.g. [m/s] for a Cartesian
velocity task, [rad/s] for joint-velocity limits): rows of one level are weighed against each
other in those units, so scale rows whose units differ before putting them in one level.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.exceptions import BoundsOrderError, ShapeError

FloatArray = NDArray[np.float64]

__all__ = ["Level"]

_EMPTY = np.zeros(0)


class Level:
    """Equality and inequality rows of one priority level.

    Args:
        A: Equality-row matrix, shape ``(m, n)``; ``None`` for no equality row.
        b: Equality targets, shape ``(m,)``; ``None`` means zeros.
        C: Inequality-row matrix, shape ``(p, n)``; ``None`` for no inequality row.
        lower: Lower bounds of ``C x``, shape ``(p,)``, may hold ``-inf``; ``None`` means all
            ``-inf``.
        upper: Upper bounds of ``C x``, shape ``(p,)``, may hold ``+inf``; ``None`` means all
            ``+inf``.
        name: Label used in diagnostics and error messages.
        damping: Levenberg–Marquardt damping ``lambda >= 0`` of this level, overriding the
            solver's default (see :class:`~hqp_dex.hqp.HierarchicalSolver`); ``None`` keeps
            the default.
        n: Number of variables; needed only when the level has neither ``A`` nor ``C``.

    Raises:
        ShapeError: wrong shapes, or ``A`` and ``C`` with different numbers of columns.
        NonFiniteError: NaN or inf in ``A``, ``b``, ``C``; NaN in the bounds.
        BoundsOrderError: ``lower > upper``, ``lower = +inf`` or ``upper = -inf``.
        ValueError: negative or non-finite ``damping``.

    The arrays are stored as given (no copy when already float64): do not modify them while
    the level is in use. Rows are not reordered or scaled.
    """

    __slots__ = ("A", "C", "b", "damping", "lower", "m", "n", "name", "p", "upper")

    A: FloatArray
    b: FloatArray
    C: FloatArray
    lower: FloatArray
    upper: FloatArray
    name: str
    damping: float | None
    n: int
    m: int
    p: int

    def __init__(
        self,
        A: ArrayLike | None = None,
        b: ArrayLike | None = None,
        C: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        name: str = "",
        *,
        damping: float | None = None,
        n: int | None = None,
    ) -> None:
        label = name or "level"
        if A is None:
            if b is not None:
                raise ShapeError(f"{label}.A", (None, n), (0,), "b was given without A")
            A_arr = None
        else:
            A_arr = as_array(f"{label}.A", A, (None, n))
            n = A_arr.shape[1]
        if C is None:
            if lower is not None or upper is not None:
                raise ShapeError(f"{label}.C", (None, n), (0,), "bounds were given without C")
            C_arr = None
        else:
            C_arr = as_array(f"{label}.C", C, (None, n))
            n = C_arr.shape[1]
        if n is None:
            raise ShapeError(
                f"{label}.A", (None, None), (0,), "a level without A and C needs n= to be given"
            )
        if A_arr is None:
            A_arr = np.zeros((0, n))
        if C_arr is None:
            C_arr = np.zeros((0, n))
        m, p = A_arr.shape[0], C_arr.shape[0]
        b_arr = np.zeros(m) if b is None else as_array(f"{label}.b", b, (m,))
        lo = (
            np.full(p, -np.inf)
            if lower is None
            else as_array(f"{label}.lower", lower, (p,), allow_inf=True)
        )
        up = (
            np.full(p, np.inf)
            if upper is None
            else as_array(f"{label}.upper", upper, (p,), allow_inf=True)
        )
        if p:
            bad = (lo > up) | (lo == np.inf) | (up == -np.inf)
            if bad.any():
                raise BoundsOrderError(label, np.flatnonzero(bad)[:10].tolist())
        if damping is not None and not (math.isfinite(damping) and damping >= 0.0):
            raise ValueError(f"{label}: damping should be finite and >= 0 but got {damping!r}")
        self.A = A_arr
        self.b = b_arr
        self.C = C_arr
        self.lower = lo
        self.upper = up
        self.name = name
        self.damping = damping
        self.n = int(n)
        self.m = int(m)
        self.p = int(p)

    @classmethod
    def unchecked(
        cls,
        n: int,
        A: FloatArray | None = None,
        b: FloatArray | None = None,
        C: FloatArray | None = None,
        lower: FloatArray | None = None,
        upper: FloatArray | None = None,
        name: str = "",
    ) -> Level:
        """A level from float64 arrays the caller has already checked, without validation.

        For per-tick loops that build their levels from arrays of their own (a control
        tick, where the checks of the constructor would cost more than the solve): ``A``
        ``(m, n)`` with ``b`` ``(m,)`` (``None``: zeros), ``C`` ``(p, n)`` with ``lower``/``upper``
        ``(p,)`` (``None``: unbounded), finite except infinite bounds, ``lower <= upper``;
        bounds without ``C`` are ignored. Nothing is copied. Bad input here gives
        wrong results or errors deep in a solver, not the constructor's clear ones: use the
        constructor anywhere else."""
        lv = cls.__new__(cls)
        lv.A = _empty_rows(n) if A is None else A
        lv.b = np.zeros(lv.A.shape[0]) if b is None else b
        lv.C = _empty_rows(n) if C is None else C
        p = lv.C.shape[0]
        lv.lower = np.full(p, -np.inf) if lower is None else lower
        lv.upper = np.full(p, np.inf) if upper is None else upper
        lv.name = name
        lv.damping = None
        lv.n = int(n)
        lv.m = int(lv.A.shape[0])
        lv.p = int(p)
        return lv

    @property
    def n_rows(self) -> int:
        """Number of rows, equality and inequality: ``m + p``."""
        return self.m + self.p

    def residual(self, x: FloatArray) -> FloatArray:
        """Equality residuals ``A x - b``, shape ``(m,)``, in the units of the task."""
        return self.A @ x - self.b if self.m else _EMPTY

    def slack(self, x: FloatArray) -> FloatArray:
        """Optimal inequality slacks at ``x``: ``w = C x - clip(C x, lower, upper)``, shape
        ``(p,)``; positive above ``upper``, negative below ``lower``, zero when the row holds."""
        if not self.p:
            return _EMPTY
        cx = self.C @ x
        return cx - np.clip(cx, self.lower, self.upper)

    def slacks(self, x: FloatArray) -> FloatArray:
        """Equality residuals followed by inequality slacks, shape ``(m + p,)``."""
        return np.concatenate((self.residual(x), self.slack(x)))

    def cost(self, x: FloatArray) -> float:
        """Level objective at ``x``: ``||A x - b||^2 + ||w||^2`` with the optimal slack."""
        s = self.slacks(x)
        return float(s @ s)

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"Level({label}n={self.n}, equalities={self.m}, inequalities={self.p})"


def _empty_rows(n: int) -> FloatArray:
    return np.zeros((0, n))
