"""Active set over the whole hierarchy, on the stacked decomposition of the equality fast path.

When every inequality row holds at the solution (no level is left with a non-zero slack: the
case of the control loop, where limits are satisfiable and the tasks below are equalities),
the lexicographic optimum is the equality hierarchy in which the *active* inequality rows
``W`` are held at their bound, each right after the equality rows of its own level:

    ``[A_1; W_1; A_2; W_2; ...]``  solved by one orthogonal decomposition of the stacked rows
    (:func:`~hqp_dex.hqp.nullspace.solve_stacked`).

Given ``W``, the candidate ``x`` is optimal for every level iff (KKT, stage by stage, for the
convex problem of each level over the optimal set ``F`` of the levels above, whose
constraints are the equality rows above, at their optimal values, and the inequality rows
above, within their bounds):

* primal feasibility: every inequality row holds (to ``feas_tol``), those in ``W`` at their
  bound;
* dual feasibility: the gradient of each stage's objective (``A_k^T (A_k x - b_k)`` for level
  ``k``, whose own inequality rows contribute nothing where they hold; ``x`` for the final
  minimal-norm stage) is a combination of the rows of the levels above in which the held
  rows have the sign of an active inequality: ``<= 0`` at an upper bound, ``>= 0`` at a lower
  one (rows with ``lower = upper`` either sign).

The check (``_verify``) expands each gradient on the leading stacked rows of the levels
above (at most the first ``min(n, M)``, which are independent, so that the expansion is
unique); levels met exactly have a zero gradient. A sign check on those coefficients is
sufficient; it is also necessary while the levels above have independent rows. Once a
stage's rows span all ``n`` directions and every held row above it has a multiplier of strict
sign, the stage's optimal set is the single point ``x`` (a direction that kept the stage
optimal would have to release a held row with a non-zero multiplier), so the stages below
are met by ``x`` as well. Otherwise (a held row with a zero multiplier, then a stage whose
multipliers are not unique and do not verify), the hierarchy is left to the cascade.

``W`` is found by a primal active-set method in the spirit of Escande, Mansard & Wieber (2014):
from a feasible point (``x = 0`` or the previous solution), step towards the solution with the
current ``W``; stop at the first row that would be violated and add it; at a full step, drop
the row whose multiplier has the most wrong sign; stop when none has. The previous call's
``W`` is first tried (guess and verify), with the rows violated at its solution added up to
``warm_augment`` times, which settles a control tick in one or two decompositions when the
active set changed little. The result is exact (KKT-verified), or ``None`` when the conditions
of this path do not hold (no feasible start, dependent rows, a level left with a non-zero
slack, multipliers that cannot be verified, iteration limit): the cascade then solves the
hierarchy.

The search runs compiled (:mod:`~hqp_dex.hqp.stacked_kernel`, one call per solve) by default;
``compiled=False`` runs the same algorithm, step for step, in Python on LAPACK (the reference
the compiled path is tested against).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp import stacked_kernel
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.nullspace import StackedFactor, coefficients, solve_stacked

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["StackedActiveSet", "StackedOutcome"]

_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_UPS = np.zeros(0, dtype=np.bool_)
_VERIFIED = -1
_UNVERIFIABLE = -2
_warmed_up = False


class StackedOutcome(NamedTuple):
    """Result of :meth:`StackedActiveSet.solve`.

    Attributes:
        x: Solution, shape ``(n,)``.
        iterations: Number of stacked decompositions computed.
        rows: The inequality rows held at a bound, as indices into the inequality rows of all
            levels in level order, shape ``(w,)``.
        c_off: Level ``k`` owns the inequality rows ``c_off[k]:c_off[k + 1]``.
        ranks: The directions each level's rows took (the general path, whose rows may be
            dependent); ``None`` on the regular path, where they are its equality rows and
            held rows.
    """

    x: FloatArray
    iterations: int
    rows: IntArray
    c_off: tuple[int, ...]
    ranks: IntArray | None = None

    @property
    def held(self) -> tuple[tuple[int, int], ...]:
        """The inequality rows held at a bound, as ``(level, row of that level)``, sorted."""
        off = self.c_off
        out = []
        for r in self.rows.tolist():
            k = 0
            while off[k + 1] <= r:
                k += 1
            out.append((k, r - off[k]))
        return tuple(sorted(out))


class _Packed(NamedTuple):
    """A hierarchy's rows in the flat layout of :func:`stacked_kernel.stacked_active_set`."""

    A: FloatArray
    b: FloatArray
    a_off: IntArray
    C: FloatArray
    lo: FloatArray
    up: FloatArray
    c_off: IntArray
    c_off_t: tuple[int, ...]


_EMPTY = np.zeros(0)
_offsets: dict[tuple[tuple[int, int], ...], tuple[IntArray, IntArray, tuple[int, ...]]] = {}


def _pack(levels: Sequence[Level], signature: tuple[tuple[int, int], ...], n: int) -> _Packed:
    """Stack the equality rows and the inequality rows of all levels (no copy when a single
    level holds them)."""
    offs = _offsets.get(signature)
    if offs is None:
        a, c = [0], [0]
        for m, p in signature:
            a.append(a[-1] + m)
            c.append(c[-1] + p)
        offs = (np.array(a, dtype=np.int64), np.array(c, dtype=np.int64), tuple(c))
        if len(_offsets) < 1024:
            _offsets[signature] = offs
    eq = [lv for lv in levels if lv.m]
    if len(eq) == 1:
        A, b = eq[0].A, eq[0].b
    elif eq:
        A = np.concatenate([lv.A for lv in eq])
        b = np.concatenate([lv.b for lv in eq])
    else:
        A, b = np.zeros((0, n)), _EMPTY
    ineq = [lv for lv in levels if lv.p]
    if len(ineq) == 1:
        C, lo, up = ineq[0].C, ineq[0].lower, ineq[0].upper
    elif ineq:
        C = np.concatenate([lv.C for lv in ineq])
        lo = np.concatenate([lv.lower for lv in ineq])
        up = np.concatenate([lv.upper for lv in ineq])
    else:
        C, lo, up = np.zeros((0, n)), _EMPTY, _EMPTY
    if not A.flags.c_contiguous:
        A = np.ascontiguousarray(A)
    if not C.flags.c_contiguous:
        C = np.ascontiguousarray(C)
    return _Packed(A, b, offs[0], C, lo, up, offs[1], offs[2])


class StackedActiveSet:
    """Whole-hierarchy active-set solver, warm-started across calls.

    Args:
        n: Number of variables.
        rank_tol: Relative tolerance under which a stacked row counts as dependent.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.
        max_iter: Maximum number of decompositions of the primal active set per solve.
        warm_augment: Rounds of "add the rows violated at its solution" on the previous
            call's working set before the primal active set starts.
        compiled: Run the compiled search (:mod:`~hqp_dex.hqp.stacked_kernel`); ``False``
            runs the same algorithm in Python (the reference of the tests).
    """

    def __init__(
        self,
        n: int,
        *,
        rank_tol: float = 1e-10,
        feas_tol: float = 1e-9,
        mu_tol: float = 1e-9,
        max_iter: int = 60,
        warm_augment: int = 2,
        compiled: bool = True,
    ) -> None:
        self.n = n
        self.rank_tol = rank_tol
        self.feas_tol = feas_tol
        self.mu_tol = mu_tol
        self.max_iter = max_iter
        self.warm_augment = warm_augment
        self.compiled = compiled
        self._signature: tuple[tuple[int, int], ...] = ()
        self._warm: tuple[IntArray, BoolArray] = (_NO_ROWS, _NO_UPS)
        self._x_prev: FloatArray | None = None
        self._zeros = np.zeros(n)  # the unused x_prev of a compiled call
        if compiled:
            warm_up()

    def reset(self) -> None:
        """Forget the warm start (working set and previous solution)."""
        self._warm = (_NO_ROWS, _NO_UPS)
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
            warm: Start from the working set and solution of the previous call (same sizes).
            guess: Called, when the warm (or empty) working set does not verify as it is, for
                an approximate solution (e.g. DAQP's hierarchical mode): the search then
                starts from the inequality rows within ``guess_tol`` (relative) of a bound
                there. The result does not depend on it.
            guess_tol: Relative activity tolerance for ``guess``.
        """
        signature = tuple((lv.m, lv.p) for lv in levels)
        data = _pack(levels, signature, self.n)
        rows, ups = _NO_ROWS, _NO_UPS
        x_prev = self._x_prev
        if warm and signature == self._signature:
            rows, ups = self._warm
        if not warm or x_prev is None or x_prev.shape != (self.n,):
            x_prev = None
        run = self._run_compiled if self.compiled else self._run_python
        if guess is None:
            out = run(data, rows, ups, x_prev, self.warm_augment if rows.size else 0, True)
        else:
            out = run(data, rows, ups, x_prev, 0, False)
            if out is None and data.C.shape[0]:
                x_guess = guess()
                if x_guess is not None:
                    rows, ups = _near_bounds(data, x_guess, guess_tol)
                out = run(data, rows, ups, x_prev, 2 if rows.size else 0, True)
        if out is None:
            return None
        x, w_rows, w_ups, iterations = out
        self._signature = signature
        self._warm = (w_rows, w_ups)
        self._x_prev = x
        return StackedOutcome(x, iterations, w_rows, data.c_off_t)

    # ---------------------------------------------------------------- compiled
    def _run_compiled(
        self,
        d: _Packed,
        rows: IntArray,
        ups: BoolArray,
        x_prev: FloatArray | None,
        n_aug: int,
        search: bool,
    ) -> tuple[FloatArray, IntArray, BoolArray, int] | None:
        status, x, w_rows, w_ups, iterations = stacked_kernel.stacked_active_set(
            d.A, d.b, d.a_off, d.C, d.lo, d.up, d.c_off, rows, ups,
            self._zeros if x_prev is None else x_prev, x_prev is not None,
            n_aug, search, self.max_iter, self.rank_tol, self.feas_tol, self.mu_tol,
        )  # fmt: skip
        if status != stacked_kernel.DONE:
            return None
        return x, w_rows, w_ups, iterations

    # ------------------------------------------------------- Python reference
    def _run_python(
        self,
        d: _Packed,
        rows0: IntArray,
        ups0: BoolArray,
        x_prev: FloatArray | None,
        n_aug: int,
        search: bool,
    ) -> tuple[FloatArray, IntArray, BoolArray, int] | None:
        """:func:`stacked_kernel.stacked_active_set`, step for step, on LAPACK."""
        tol = self.feas_tol
        P = d.C.shape[0]
        c_rn = np.sqrt(np.einsum("ij,ij->i", d.C, d.C))
        free = d.lo == d.up
        rows, ups = rows0.tolist(), ups0.tolist()
        iterations = 0
        ev_free: _Evaluation | None = None
        drop = -1
        ev: _Evaluation | None = None
        # 1. the first working set, plus the rows violated at its solution
        for aug in range(n_aug + 1):
            ev = self._evaluate(d, rows, ups)
            iterations += 1
            if ev is None:
                break
            if not rows:
                ev_free = ev
            cx = d.C @ ev.x
            held = np.zeros(P, dtype=bool)
            held[rows] = True
            if self._feasible(d, cx, held):
                j = self._verify(d, ev, rows, ups, free, c_rn)
                if j == _VERIFIED:
                    return ev.x, np.array(rows, dtype=np.int64), np.array(ups), iterations
                if j >= 0:
                    drop = j
                break
            if aug == n_aug or not P:
                break
            above = (cx > d.up + tol) & ~held
            below = (cx < d.lo - tol) & ~held
            new = np.flatnonzero(above | below).tolist()
            rows = rows + new
            ups = ups + above[new].tolist()
        if not search or not P:
            return None
        # 2. primal active set from a feasible point
        if drop >= 0 and ev is not None:
            x = ev.x
        else:
            rows, ups = [], []
            ev = ev_free
            x = np.zeros(self.n)
            no_held = np.zeros(P, dtype=bool)
            if not self._feasible(d, d.C @ x, no_held):
                if x_prev is None or not self._feasible(d, d.C @ x_prev, no_held):
                    return None
                x = x_prev.copy()
        cx = d.C @ x
        for _ in range(self.max_iter):
            if drop >= 0:
                del rows[drop], ups[drop]
                drop = -1
                ev = None
            if ev is None:
                ev = self._evaluate(d, rows, ups)
                iterations += 1
                if ev is None:
                    return None
            step = ev.x - x
            alpha, block, up = self._ratio_test(d, cx, step, rows, c_rn)
            if block >= 0:
                x = x + alpha * step
                cx = d.C @ x
                rows.append(block)
                ups.append(up)
                ev = None
                continue
            x = ev.x
            cx = d.C @ x
            j = self._verify(d, ev, rows, ups, free, c_rn)
            if j == _VERIFIED:
                return ev.x, np.array(rows, dtype=np.int64), np.array(ups, dtype=bool), iterations
            if j < 0:
                return None
            drop = j
        return None

    def _evaluate(self, d: _Packed, rows: list[int], ups: list[bool]) -> _Evaluation | None:
        """Stacked solve with the inequality rows ``rows`` held at their bounds, each after
        the equality rows of its level (``None``: dependent rows, a non-finite solution, or
        held rows beyond the exactly-met part that are not at their bound)."""
        n = self.n
        L = d.a_off.shape[0] - 1
        a_off, c_off = d.a_off.tolist(), d.c_off_t
        blocks: list[FloatArray] = []
        targets: list[FloatArray] = []
        ends: list[int] = []
        lv_start: list[int] = []
        lv_end: list[int] = []
        w_pos = [0] * len(rows)
        pos = 0
        for k in range(L):
            lv_start.append(pos)
            if a_off[k + 1] > a_off[k]:
                blocks.append(d.A[a_off[k] : a_off[k + 1]])
                targets.append(d.b[a_off[k] : a_off[k + 1]])
                pos += a_off[k + 1] - a_off[k]
                ends.append(pos)
            lv_end.append(pos)
            idx = [j for j, r in enumerate(rows) if c_off[k] <= r < c_off[k + 1]]
            if idx:
                sel = [rows[j] for j in idx]
                blocks.append(d.C[sel])
                targets.append(np.where(np.array([ups[j] for j in idx]), d.up[sel], d.lo[sel]))
                for j in idx:
                    w_pos[j] = pos
                    pos += 1
                ends.append(pos)
        if not pos:
            return _Evaluation(np.zeros(n), None, 0, 0, w_pos, lv_start, lv_end)
        S = np.concatenate(blocks)
        t = np.concatenate(targets)
        flat = S.ravel()
        f = solve_stacked(S, t, ends, self.rank_tol * self.rank_tol * float(flat @ flat))
        if f is None:
            return None
        spill = [j for j in range(len(rows)) if w_pos[j] >= f.exact_rows]
        if spill:
            sel = [rows[j] for j in spill]
            bound = np.where(np.array([ups[j] for j in spill]), d.up[sel], d.lo[sel])
            if (np.abs(d.C[sel] @ f.x - bound) > self.feas_tol).any():
                return None
        return _Evaluation(f.x, f, pos, f.exact_rows, w_pos, lv_start, lv_end)

    def _feasible(self, d: _Packed, cx: FloatArray, held: BoolArray) -> bool:
        """Whether every inequality row not held holds (``cx = C x``)."""
        tol = self.feas_tol
        bad = ((cx > d.up + tol) | (cx < d.lo - tol)) & ~held
        return not bad.any()

    def _ratio_test(
        self, d: _Packed, cx: FloatArray, step: FloatArray, rows: list[int], c_rn: FloatArray
    ) -> tuple[float, int, bool]:
        """Largest ``alpha <= 1`` keeping the rows outside ``rows`` feasible along ``step``:
        ``(alpha, blocking row or -1, blocked at its upper bound)``."""
        dc = (d.C @ step).tolist()
        eps = 1e-13 * math.sqrt(float(step @ step))
        lo, up, rn, c = d.lo.tolist(), d.up.tolist(), c_rn.tolist(), cx.tolist()
        held = set(rows)
        best, block, at_up = 1.0, -1, False
        for i, di in enumerate(dc):
            if i in held:
                continue
            e = eps * rn[i]
            if di > e:
                a = (up[i] - c[i]) / di
                if a < best:
                    best, block, at_up = a, i, True
            elif di < -e:
                a = (lo[i] - c[i]) / di
                if a < best:
                    best, block, at_up = a, i, False
        return max(best, 0.0), block, at_up

    def _verify(
        self,
        d: _Packed,
        ev: _Evaluation,
        rows: list[int],
        ups: list[bool],
        free: BoolArray,
        c_rn: FloatArray,
    ) -> int:
        """KKT verification (see the module docstring): ``-1`` verified, ``-2`` not
        verifiable here, else the position in ``rows`` of the held row to drop."""
        f = ev.factor
        if not rows or f is None:
            return _VERIFIED
        n, M = self.n, ev.M
        K = min(n, M)
        a_off = d.a_off.tolist()
        x = ev.x
        for k in range(len(a_off) - 1):
            s0, s1 = ev.lv_start[k], ev.lv_end[k]
            if s1 == s0:
                continue
            p = min(s0, K)
            A_k = d.A[a_off[k] : a_off[k + 1]]
            # rows of the exactly-met part have a zero residual by construction
            res = A_k @ x - d.b[a_off[k] : a_off[k + 1]] if s1 > ev.exact else None
            if res is not None and float(np.abs(res).max()) > self.feas_tol:
                worst, weak = self._check_stage(f, A_k.T @ res, p, ev, rows, ups, free, c_rn)
                if worst >= 0:
                    return worst if s0 <= K else _UNVERIFIABLE
            else:  # the level is met: zero gradient, no multiplier has a strict sign
                weak = any(ev.w_pos[j] < p and not free[r] for j, r in enumerate(rows))
            if s1 >= n and not weak:
                return _VERIFIED  # the optimal set of this level is the single point x
        worst, _ = self._check_stage(f, x, K, ev, rows, ups, free, c_rn)
        if worst >= 0:
            return worst if M <= K else _UNVERIFIABLE
        return _VERIFIED

    def _check_stage(
        self,
        f: StackedFactor,
        g: FloatArray,
        p: int,
        ev: _Evaluation,
        rows: list[int],
        ups: list[bool],
        free: BoolArray,
        c_rn: FloatArray,
    ) -> tuple[int, bool]:
        """Held-row multipliers among the first ``p`` stacked rows in the expansion of
        ``g``: ``(position in rows of the most wrong one or -1, some non-free one within
        tolerance of zero)``."""
        scale = max(math.sqrt(float(g @ g)), 1.0)
        c = coefficients(f, g[:, None].copy(), [p])[0] if p else _EMPTY
        lim = self.mu_tol * scale
        worst, worst_v, weak = -1, lim, False
        for j, (r, up) in enumerate(zip(rows, ups, strict=True)):
            q = ev.w_pos[j]
            if q >= p or free[r]:
                continue
            v = float(c[q]) * float(c_rn[r])
            bad = v if up else -v
            if bad > worst_v:
                worst, worst_v = j, bad
            if abs(v) <= lim:
                weak = True
        return worst, weak


class _Evaluation(NamedTuple):
    """A stacked solve with a given working set (Python reference path)."""

    x: FloatArray
    factor: StackedFactor | None
    M: int  # stacked rows
    exact: int  # rows [0, exact) met exactly
    w_pos: list[int]  # stacked position of each held row
    lv_start: list[int]  # stacked position of each level's equality rows
    lv_end: list[int]


def _near_bounds(d: _Packed, x: FloatArray, tol: float) -> tuple[IntArray, BoolArray]:
    """Rows within ``tol`` (relative) of a bound at ``x``, and whether at the upper one."""
    cx = d.C @ x
    fin_up, fin_lo = np.isfinite(d.up), np.isfinite(d.lo)
    up_f, lo_f = np.where(fin_up, d.up, 0.0), np.where(fin_lo, d.lo, 0.0)
    near_up = fin_up & (np.abs(cx - up_f) <= tol * (1.0 + np.abs(up_f)))
    near_lo = fin_lo & ~near_up & (np.abs(cx - lo_f) <= tol * (1.0 + np.abs(lo_f)))
    rows = np.flatnonzero(near_up | near_lo)
    return rows.astype(np.int64), near_up[rows]


def warm_up() -> None:
    """Compile the search, or load it from numba's cache, once per process (at the first
    :class:`StackedActiveSet`): the first control tick pays no compilation."""
    global _warmed_up
    if not _warmed_up:
        stacked_kernel.warm_up()
        _warmed_up = True
