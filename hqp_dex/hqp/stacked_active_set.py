"""Active set over the whole hierarchy, on the stacked decomposition of the equality fast path.

When every inequality row holds at the solution (no level is left with a non-zero slack: the
case of the control loop, where limits are satisfiable and the tasks below are equalities),
the lexicographic optimum is the equality hierarchy in which the *active* inequality rows
``W`` are held at their bound, each right after the equality rows of its own level:

    ``[A_1; W_1; A_2; W_2; ...]``  solved by :func:`~hqp_dex.hqp.nullspace.solve_stacked`.

Given ``W``, the candidate ``x`` is optimal for every level iff (KKT, level by level, for the
convex problem of each level over the optimal set of the levels above, with independent
active rows so that the multipliers are unique):

* primal feasibility: every inequality row holds (to ``feas_tol``), those in ``W`` at their
  bound;
* dual feasibility: the coefficients of the rows of ``W`` in the gradient of each level's
  objective (``A_k^T (A_k x - b_k)`` on the rows above level ``k``; ``x`` itself for the final
  minimal-norm stage) have the sign of an active inequality: ``<= 0`` at an upper bound,
  ``>= 0`` at a lower one. In the stacked decomposition every level that fits in the free
  directions is met exactly (zero gradient), so that only the level overflowing the directions
  left, or else the minimal-norm stage, has a non-zero gradient to check.

``W`` is found by a primal active-set method in the spirit of Escande, Mansard & Wieber (2014):
from a feasible point (``x = 0`` or the previous solution), step towards the solution with the
current ``W``; stop at the first row that would be violated and add it; at a full step, drop
the row whose multiplier has the most wrong sign; stop when none has. The previous call's
``W`` is first tried as it is (guess and verify), which settles a control tick in one
decomposition when the active set did not change. The result is exact (KKT-verified), or
``None`` when the conditions of this path do not hold (no feasible start, dependent rows, a
level left with a non-zero slack, iteration limit): the cascade then solves the hierarchy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.level import Level
from hqp_dex.hqp.nullspace import StackedFactor, coefficients, solve_stacked

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]
WorkingSet = dict[int, tuple[IntArray, BoolArray]]  # level -> (rows held, held at upper?)

__all__ = ["StackedActiveSet", "StackedOutcome"]


class StackedOutcome(NamedTuple):
    """Result of :meth:`StackedActiveSet.solve`.

    Attributes:
        x: Solution, shape ``(n,)``.
        iterations: Number of stacked decompositions computed.
        held: The inequality rows held at a bound, as ``(level, row of that level)``.
    """

    x: FloatArray
    iterations: int
    held: tuple[tuple[int, int], ...]


class _Evaluation(NamedTuple):
    """A stacked solve with a given working set."""

    x: FloatArray
    factor: StackedFactor | None
    w_start: int  # stacked position of the first held row (M when none)
    w_rows: list[int]  # global inequality rows held, in stacked order
    w_up: list[bool]  # held at the upper bound?
    w_free: list[bool]  # held rows with lower = upper (an equality: either sign)
    checks: list[tuple[int, int]]  # (level, first stacked row) of the groups after w_start


class _Data:
    """Per-solve data: every inequality row of every level in one matrix (so that a ratio
    test is one product); row norms and the like computed on first use."""

    __slots__ = (
        "C",
        "_C_rn",
        "_C_rn_list",
        "_bounds",
        "_free",
        "level_of",
        "lo",
        "n_ineq",
        "up",
    )

    def __init__(self, levels: Sequence[Level]) -> None:
        ineq = [k for k, lv in enumerate(levels) if lv.p]
        self.n_ineq = len(ineq)
        self._C_rn: FloatArray | None = None
        self._free: list[bool] | None = None
        self._bounds: tuple[list[float], list[float]] | None = None
        self._C_rn_list: list[float] | None = None
        if len(ineq) == 1:
            lv = levels[ineq[0]]
            self.C, self.lo, self.up = lv.C, lv.lower, lv.upper
            self.level_of = [ineq[0]] * lv.p
        elif ineq:
            self.C = np.concatenate([levels[k].C for k in ineq])
            self.lo = np.concatenate([levels[k].lower for k in ineq])
            self.up = np.concatenate([levels[k].upper for k in ineq])
            self.level_of = [k for k in ineq for _ in range(levels[k].p)]

    @property
    def C_rn(self) -> FloatArray:
        """Norms of the inequality rows."""
        if self._C_rn is None:
            self._C_rn = np.sqrt(np.einsum("ij,ij->i", self.C, self.C))
        return self._C_rn

    @property
    def C_rn_list(self) -> list[float]:
        """Norms of the inequality rows, as a list."""
        if self._C_rn_list is None:
            self._C_rn_list = self.C_rn.tolist()
        return self._C_rn_list

    @property
    def free(self) -> list[bool]:
        """Rows with ``lower = upper`` (equalities written as two bounds)."""
        if self._free is None:
            self._free = (self.lo == self.up).tolist()
        return self._free

    @property
    def bounds(self) -> tuple[list[float], list[float]]:
        """Lower and upper bounds as Python lists (for per-row look-ups)."""
        if self._bounds is None:
            self._bounds = (self.lo.tolist(), self.up.tolist())
        return self._bounds

    def zero_ok(self) -> bool:
        """Whether ``x = 0`` satisfies every inequality row."""
        return bool((self.lo <= 0.0).all() and (self.up >= 0.0).all())


class StackedActiveSet:
    """Whole-hierarchy active-set solver, warm-started across calls.

    Args:
        n: Number of variables.
        rank_tol: Relative tolerance under which a stacked row counts as dependent.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.
        max_iter: Maximum number of decompositions per solve.
    """

    def __init__(
        self,
        n: int,
        *,
        rank_tol: float = 1e-10,
        feas_tol: float = 1e-9,
        mu_tol: float = 1e-9,
        max_iter: int = 60,
    ) -> None:
        self.n = n
        self.rank_tol = rank_tol
        self.feas_tol = feas_tol
        self.mu_tol = mu_tol
        self.max_iter = max_iter
        self._signature: tuple[tuple[int, int], ...] = ()
        self._warm: tuple[list[int], list[bool]] = ([], [])
        self._x_prev: FloatArray | None = None

    def reset(self) -> None:
        """Forget the warm start (working set and previous solution)."""
        self._warm = ([], [])
        self._signature = ()
        self._x_prev = None

    def solve(
        self,
        levels: Sequence[Level],
        *,
        warm: bool = True,
        guess: Callable[[], FloatArray | None] | None = None,
        guess_tol: float = 1e-6,
    ) -> StackedOutcome | None:
        """Exact solution of ``levels`` if every inequality row can hold at it, else ``None``
        (also ``None`` when the stacked rows are dependent).

        Args:
            levels: The hierarchy.
            warm: Start from the working set of the previous call (same sizes).
            guess: Called, when the warm (or empty) working set does not verify, for an
                approximate solution (e.g. DAQP's hierarchical mode): the working set then
                starts from the inequality rows within ``guess_tol`` (relative) of a bound
                there. The result does not depend on it.
            guess_tol: Relative activity tolerance for ``guess``.
        """
        signature = tuple((lv.m, lv.p) for lv in levels)
        data = _Data(levels)
        rows: list[int] = []
        ups: list[bool] = []
        if warm and data.n_ineq and signature == self._signature:
            rows, ups = list(self._warm[0]), list(self._warm[1])
        # 1. the warm (or empty) working set, as it is
        ev = self._evaluate(levels, data, rows, ups)
        iterations = 1
        feasible = ev is not None and self._feasible(data, ev.x, rows)
        if feasible and ev is not None and self._wrong(levels, data, ev) == -1:
            return self._done(signature, levels, data, ev, iterations)
        if not data.n_ineq:
            return None  # equality only: dependent rows, the cascade handles them
        # 1b. the working set of an approximate solution, as it is
        x_guess = guess() if guess is not None else None
        if x_guess is not None:
            cx = data.C @ x_guess
            fin_up, fin_lo = np.isfinite(data.up), np.isfinite(data.lo)
            up_f, lo_f = np.where(fin_up, data.up, 0.0), np.where(fin_lo, data.lo, 0.0)
            near_up = fin_up & (np.abs(cx - up_f) <= guess_tol * (1.0 + np.abs(up_f)))
            near_lo = fin_lo & ~near_up & (np.abs(cx - lo_f) <= guess_tol * (1.0 + np.abs(lo_f)))
            g_rows = np.flatnonzero(near_up | near_lo).tolist()
            g_ups = near_up[g_rows].tolist()
            for _ in range(3):  # the guess, plus the rows it misses (up to twice)
                if g_rows == rows and g_ups == ups:
                    break
                g_ev = self._evaluate(levels, data, g_rows, g_ups)
                iterations += 1
                if g_ev is None:
                    break
                if self._feasible(data, g_ev.x, g_rows):
                    if self._wrong(levels, data, g_ev) == -1:
                        return self._done(signature, levels, data, g_ev, iterations)
                    rows, ups, ev, feasible = g_rows, g_ups, g_ev, True
                    break
                cx = data.C @ g_ev.x
                above = cx > data.up + self.feas_tol
                below = cx < data.lo - self.feas_tol
                above[g_rows] = below[g_rows] = False
                new = np.flatnonzero(above | below).tolist()
                g_rows = g_rows + new
                g_ups = g_ups + above[new].tolist()
        # 2. primal active set from a feasible point: that solution if it was feasible (its
        # working set is active there), else x = 0 or the previous solution, from scratch
        if feasible and ev is not None:
            x = ev.x
        else:
            x = np.zeros(self.n)
            if not data.zero_ok():
                prev = self._x_prev if warm else None
                if prev is None or prev.shape != x.shape or not self._feasible(data, prev, []):
                    return None
                x = prev.copy()
            if rows:
                rows, ups, ev = [], [], None
        cx = (data.C @ x).tolist()
        for _ in range(self.max_iter):
            if ev is None:
                ev = self._evaluate(levels, data, rows, ups)
                iterations += 1
                if ev is None:
                    return None
            step = ev.x - x
            alpha, block, up = self._ratio_test(data, cx, step, rows)
            if block >= 0:
                x = x + alpha * step
                cx = (data.C @ x).tolist()
                rows.append(block)
                ups.append(up)
                ev = None
                continue
            x = ev.x
            cx = (data.C @ x).tolist()
            j = self._wrong(levels, data, ev)
            if j == -1:
                return self._done(signature, levels, data, ev, iterations)
            if j < 0:
                return None  # multipliers not unique: cannot verify here
            drop = ev.w_rows[j]
            i = rows.index(drop)
            del rows[i], ups[i]
            ev = None
        return None

    # ------------------------------------------------------------------ pieces
    def _evaluate(
        self, levels: Sequence[Level], data: _Data, rows: list[int], ups: list[bool]
    ) -> _Evaluation | None:
        """Stacked solve with the inequality rows ``rows`` held at their bounds, each after
        the equality rows of its level (``None``: dependent rows, or held rows that do not
        fit in the free directions)."""
        blocks: list[FloatArray] = []
        targets: list[FloatArray] = []
        ends: list[int] = []
        starts: list[tuple[int, int]] = []
        order: list[int] = []
        order_up: list[bool] = []
        if rows:
            by_level: dict[int, list[int]] = {}
            for i, r in enumerate(rows):
                by_level.setdefault(data.level_of[r], []).append(i)
        pos = 0
        w_start = -1
        w_end = 0
        for k, lv in enumerate(levels):
            if lv.m:
                blocks.append(lv.A)
                targets.append(lv.b)
                starts.append((k, pos))
                pos += lv.m
                ends.append(pos)
            if rows and k in by_level:
                held = by_level[k]
                idx = [rows[i] for i in held]
                up = [ups[i] for i in held]
                lo_b, up_b = data.bounds
                blocks.append(data.C[idx])
                targets.append(
                    np.array([up_b[r] if u else lo_b[r] for r, u in zip(idx, up, strict=True)])
                )
                if w_start < 0:
                    w_start = pos
                order += idx
                order_up += up
                pos += len(idx)
                ends.append(pos)
                w_end = pos
        if w_start < 0:
            w_start = pos
        checks = [(k, s) for k, s in starts if s > w_start]
        if not pos:
            return _Evaluation(np.zeros(self.n), None, 0, [], [], [], checks)
        S = np.concatenate(blocks) if len(blocks) > 1 else blocks[0].copy()
        t = np.concatenate(targets) if len(targets) > 1 else targets[0]
        # one tolerance for all rows, relative to the whole stack (||S||_F^2 = sum of the
        # rows' squared norms): a row counts as dependent when its component orthogonal to
        # the rows above is below rank_tol times the stack's norm
        flat = S.ravel()
        f = solve_stacked(S, t, ends, self.rank_tol * self.rank_tol * float(flat @ flat))
        if f is None:
            return None
        if w_end > f.exact_rows and self._spill(data, f.x, order, order_up):
            return None  # held rows beyond the exactly-met part are not at their bound
        free = [data.free[r] for r in order]
        return _Evaluation(f.x, f, w_start, order, order_up, free, checks)

    def _spill(self, data: _Data, x: FloatArray, rows: list[int], ups: list[bool]) -> bool:
        """Whether some held row is not at its bound (it fell in the least-squares part)."""
        held = np.where(ups, data.up[rows], data.lo[rows])
        return bool((np.abs(data.C[rows] @ x - held) > self.feas_tol).any())

    def _feasible(self, data: _Data, x: FloatArray, rows: list[int]) -> bool:
        """Whether every inequality row outside ``rows`` holds at ``x``."""
        if not data.n_ineq:
            return True
        cx = data.C @ x
        tol = self.feas_tol
        bad = (cx > data.up + tol) | (cx < data.lo - tol)
        if rows:
            bad[rows] = False
        return not bad.any()

    def _ratio_test(
        self, data: _Data, cx: list[float], step: FloatArray, rows: list[int]
    ) -> tuple[float, int, bool]:
        """Largest ``alpha <= 1`` keeping the rows outside ``rows`` feasible along ``step``:
        ``(alpha, blocking row or -1, blocked at its upper bound)``."""
        dc = (data.C @ step).tolist()
        eps = 1e-13 * float(np.sqrt(step @ step))
        lo, up = data.bounds
        rn = data.C_rn_list
        held = set(rows)
        best, block, at_up = 1.0, -1, False
        for i, (c, d) in enumerate(zip(cx, dc, strict=True)):
            e = eps * rn[i]
            if d > e:
                a = (up[i] - c) / d
                if a < best and i not in held:
                    best, block, at_up = a, i, True
            elif d < -e:
                a = (lo[i] - c) / d
                if a < best and i not in held:
                    best, block, at_up = a, i, False
        return max(best, 0.0), block, at_up

    def _wrong(self, levels: Sequence[Level], data: _Data, ev: _Evaluation) -> int:
        """Position, in ``ev.w_rows``, of the held row whose multiplier has the most wrong
        sign; ``-1`` if every multiplier has the right sign, ``-2`` if they cannot be checked
        (the level to check lies below more than ``n`` stacked rows)."""
        f = ev.factor
        if not ev.w_rows or f is None:
            return -1
        x = ev.x
        # the gradient to check: the level that overflows the free directions (every level
        # before it is met exactly), or x itself for the minimal-norm stage
        # (groups inside the exactly-met rows have zero residual by construction: only the
        # group met in least squares, the one starting at exact_rows, can have one)
        col: FloatArray | None = None
        upto = 0
        n_rows = f.qr.shape[1]
        for k, start in ev.checks:
            if start < f.exact_rows:
                continue
            if start > f.exact_rows:
                break
            lv = levels[k]
            r = lv.A @ x - lv.b
            if float(r @ r) > self.feas_tol * self.feas_tol:
                col, upto = lv.A.T @ r, start
            break
        if col is None and f.exact_rows < n_rows:
            # met by accident, or the least-squares group is a held one: check the first
            # level below it that is not met (its multipliers may not be unique)
            for k, start in ev.checks:
                if start <= f.exact_rows:
                    continue
                lv = levels[k]
                r = lv.A @ x - lv.b
                if float(abs(r).max()) > self.feas_tol:
                    if start > f.kmax:
                        return -2
                    col, upto = lv.A.T @ r, start
                    break
        if col is None:
            if n_rows > self.n:
                return -1  # every level met, no direction left: x is determined
            col, upto = x, n_rows
        scale = max(math.sqrt(float(col @ col)), 1.0)
        c = coefficients(f, col[:, None], [upto])[0]
        seg = slice(ev.w_start, ev.w_start + len(ev.w_rows))
        v = (c[seg] * data.C_rn[ev.w_rows]).tolist()
        lim = self.mu_tol * scale
        worst, worst_v = -1, lim
        for j, (vj, up, free) in enumerate(zip(v, ev.w_up, ev.w_free, strict=True)):
            bad = vj if up else -vj  # > 0: wrong sign
            if bad > worst_v and not free:
                worst, worst_v = j, bad
        return worst

    def _done(
        self,
        signature: tuple[tuple[int, int], ...],
        levels: Sequence[Level],
        data: _Data,
        ev: _Evaluation,
        iterations: int,
    ) -> StackedOutcome:
        self._signature = signature
        self._warm = (list(ev.w_rows), list(ev.w_up))
        self._x_prev = ev.x
        held: list[tuple[int, int]] = []
        if ev.w_rows:
            offsets = {}
            pos = 0
            for k, lv in enumerate(levels):
                if lv.p:
                    offsets[k] = pos
                    pos += lv.p
            for r in ev.w_rows:
                k = data.level_of[r]
                held.append((k, r - offsets[k]))
        return StackedOutcome(ev.x, iterations, tuple(sorted(held)))
