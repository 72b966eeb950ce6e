"""General stacked active set: degenerate and damped hierarchies without the cascade.

:class:`HcodActiveSet` wraps the compiled :func:`~hqp_dex.hqp.hcod_kernel.hcod_active_set`
(rank-revealing stacked decomposition per level, slacks, ``lower == upper`` rows as
equalities, Levenberg–Marquardt damping; see that module for the algorithm and its KKT
verification). The solver uses it when the regular stacked path
(:mod:`~hqp_dex.hqp.stacked_active_set`) does not apply, and for damped hierarchies; the
cascade stays the exact fallback.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp import hcod_kernel
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.stacked_active_set import _NO_ROWS, _NO_UPS, StackedOutcome, _pack

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["HcodActiveSet"]

_warmed_up = False


class HcodActiveSet:
    """Whole-hierarchy active set on the rank-revealing stacked decomposition, warm-started.

    Args:
        n: Number of variables.
        rank_tol: Relative tolerance under which a row counts as dependent on the rows above
            it and before it in its level.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.
        max_iter: Maximum number of decompositions per solve (default ``60 + 2 P``, with
            ``P`` the inequality rows).
    """

    def __init__(
        self,
        n: int,
        *,
        rank_tol: float = 1e-10,
        feas_tol: float = 1e-9,
        mu_tol: float = 1e-9,
        max_iter: int | None = None,
    ) -> None:
        self.n = n
        self.rank_tol = rank_tol
        self.feas_tol = feas_tol
        self.mu_tol = mu_tol
        self.max_iter = max_iter
        self._signature: tuple[tuple[int, int], ...] = ()
        self._warm: tuple[IntArray, BoolArray, IntArray] = (_NO_ROWS, _NO_UPS, _NO_ROWS)
        self._lam: dict[int, FloatArray] = {}  # a damping buffer per number of levels
        warm_up()

    def reset(self) -> None:
        """Forget the warm start."""
        self._signature = ()
        self._warm = (_NO_ROWS, _NO_UPS, _NO_ROWS)

    def solve(
        self,
        levels: Sequence[Level],
        damping: Sequence[float] | None = None,
        warm: bool = True,
        signature: tuple[tuple[int, int], ...] | None = None,
    ) -> StackedOutcome | None:
        """Exact (damped) lexicographic solution of ``levels``, or ``None`` when this path
        cannot verify one (then the cascade solves the hierarchy).

        Args:
            levels: The hierarchy, highest priority first.
            damping: The damping ``lambda_k >= 0`` of each level (0: exact); ``None``: no
                level is damped.
            warm: Start from the working set of the previous call (same sizes).
            signature: ``(m, p)`` of each level, if the caller has it.

        Returns:
            The solution, with the directions each level's rows took (``ranks``).
        """
        if signature is None:
            signature = tuple([(lv.m, lv.p) for lv in levels])
        d = _pack(levels, signature, self.n)
        lam = self._lam.get(len(signature))
        if lam is None:
            lam = self._lam.setdefault(len(signature), np.zeros(len(signature)))
        lam[:] = 0.0 if damping is None else damping
        rows, ups, stages = _NO_ROWS, _NO_UPS, _NO_ROWS
        if warm and signature == self._signature:
            rows, ups, stages = self._warm
        P = d.C.shape[0]
        max_iter = self.max_iter if self.max_iter is not None else 60 + 2 * P
        status, x, w_rows, w_ups, w_stages, iterations, ranks = hcod_kernel.hcod_active_set(
            d.A, d.b, d.a_off, d.C, d.lo, d.up, d.c_off, lam, rows, ups, stages, max_iter,
            self.rank_tol, self.feas_tol, self.mu_tol,
        )  # fmt: skip
        if status != hcod_kernel.DONE:
            self.reset()
            return None
        self._signature = signature
        self._warm = (w_rows, w_ups, w_stages)
        return StackedOutcome(x, iterations, w_rows, d.c_off_t, ranks)


def warm_up() -> None:
    """Compile the kernel, or load it from numba's cache, once per process."""
    global _warmed_up
    if not _warmed_up:
        hcod_kernel.warm_up()
        _warmed_up = True
