"""DAQP's own hierarchical mode as a whole-hierarchy backend (``solver="daqp-hierarchical"``).

DAQP (Arnström, Bemporad & Axehill 2022, *A dual active-set solver for embedded quadratic
programming using recursive LDL^T updates*, IEEE TAC 67(8); hierarchical mode after Arnström,
Bemporad & Axehill 2021, *Exact and efficient lexicographic least-squares*) solves a whole
hierarchy in one call, ``daqp.solve(None, None, A, bupper, blower, sense, break_points=bp)``:
the rows of all levels stacked, ``bp[k]`` the end row of level ``k``, an equality row given as
``blower = bupper = b``. It is a least-distance problem (``min ||x||^2`` at the end) in which
each level's rows are made soft in turn, their violation minimised, then frozen.

**Differences of semantics from** :func:`~hqp_dex.hqp.solve_hierarchy` (tested in
``tests/hqp/test_hqp_daqp_hierarchical.py``):

1. *Rows are normalised.* DAQP scales every constraint row to unit norm, so a level minimises
   ``sum_i (w_i / ||c_i||)^2``, the violations measured in normalised rows, instead of
   ``||A x - b||^2 + ||w||^2``. When a level's rows conflict and their norms differ the
   compromise differs (rows ``x_0 = 0`` and ``2 x_0 = 2``: DAQP gives ``x_0 = 0.5``, this
   package ``0.8``); DAQP's result is then this package's solution of the *row-normalised*
   hierarchy. When every level is met, or conflicting rows have equal norms, the two agree.
2. *Soft penalty, not exact slacks.* The violation of a level is found with a penalty
   (``rho_soft = 1e-8`` in DAQP's hierarchical loop), so levels are optimal only to about
   ``1e-6`` to ``1e-5`` in ``x`` on well-conditioned problems (more on ill-conditioned ones),
   not to rounding error.
3. *The first level cannot be overdetermined.* Its equality rows (``blower = bupper``) are in
   the initial working set; more of them than variables, or dependent ones with conflicting
   targets, make DAQP stop with exit flag ``-6`` (overdetermined initial working set). Lower
   levels may conflict (they are made soft first). On that failure the solver falls back to
   its own path and the solution says so (``fallback=True`` in the level records).
4. Levels after the one that uses the last free direction are not looked at (they are
   determined); their residuals are what the solution gives them, as in this package.

Rows with both bounds infinite are dropped; infinite bounds are passed as ``+-1e30``, DAQP's
infinity.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.level import Level

FloatArray = NDArray[np.float64]

__all__ = ["DaqpHierarchical", "DaqpOutcome", "daqp_available"]

DAQP_INF = 1e30


def stack_levels(
    levels: Sequence[Level], n: int
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.intc]]:
    """DAQP's hierarchical data for ``levels`` of ``n`` variables: ``(A, bupper, blower,
    break_points)``, the rows of all levels stacked (equality rows with ``blower = bupper = b``,
    inequality rows without both bounds infinite, infinite bounds as ``+-DAQP_INF``),
    ``break_points[k]`` the end row of level ``k`` (levels without rows left out)."""
    blocks: list[FloatArray] = []
    ups: list[FloatArray] = []
    los: list[FloatArray] = []
    bps: list[int] = []
    total = 0
    for lv in levels:
        rows = 0
        if lv.m:
            blocks.append(lv.A)
            ups.append(lv.b)
            los.append(lv.b)
            rows += lv.m
        if lv.p:
            keep = np.isfinite(lv.lower) | np.isfinite(lv.upper)
            if keep.any():
                blocks.append(lv.C[keep])
                ups.append(np.minimum(lv.upper[keep], DAQP_INF))
                los.append(np.maximum(lv.lower[keep], -DAQP_INF))
                rows += int(keep.sum())
        if rows:
            total += rows
            bps.append(total)
    if not total:
        return np.zeros((0, n)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.intc)
    A = np.ascontiguousarray(np.concatenate(blocks))
    return A, np.concatenate(ups), np.concatenate(los), np.array(bps, dtype=np.intc)


def daqp_available() -> bool:
    """Whether the ``daqp`` package is installed."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return False
    return True


class DaqpOutcome(NamedTuple):
    """Result of :meth:`DaqpHierarchical.solve`.

    Attributes:
        x: Solution, shape ``(n,)``, or ``None`` on failure.
        exitflag: DAQP's exit flag (``1`` optimal, ``2`` soft-optimal; negative on failure).
        iterations: Iterations DAQP reports.
    """

    x: FloatArray | None
    exitflag: int
    iterations: int


class DaqpHierarchical:
    """Stacks a hierarchy and solves it with DAQP's hierarchical mode.

    Args:
        n: Number of variables.
        settings: DAQP settings passed as keyword arguments to ``daqp.solve``
            (``primal_tol``, ``iter_limit``, ...).
    """

    name = "daqp-hierarchical"

    def __init__(self, n: int, settings: Mapping[str, Any] | None = None) -> None:
        import daqp

        self._daqp = daqp
        self.n = n
        self._settings = dict(settings or {})

    def stack(
        self, levels: Sequence[Level]
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.intc]]:
        """DAQP's data for ``levels``: ``(A, bupper, blower, break_points)``
        (``stack_levels``)."""
        return stack_levels(levels, self.n)

    def solve(self, levels: Sequence[Level]) -> DaqpOutcome:
        """Solve ``levels`` with DAQP's hierarchical mode."""
        A, bu, bl, bp = self.stack(levels)
        if not bu.shape[0]:
            return DaqpOutcome(np.zeros(self.n), 1, 0)
        sense = np.zeros(bu.shape[0], dtype=np.intc)
        x, _, exitflag, info = self._daqp.solve(
            None, None, A, bu, bl, sense, break_points=bp, **self._settings
        )
        x = np.array(x, dtype=float)
        ok = exitflag in (1, 2) and bool(np.isfinite(x).all())
        return DaqpOutcome(x if ok else None, int(exitflag), int(info.get("iterations", 0)))
