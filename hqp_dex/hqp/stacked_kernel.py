"""Compiled inner loop of the stacked active set (:mod:`~hqp_dex.hqp.stacked_active_set`).

The whole search, from the first working set to the KKT-verified solution, runs in one call
of :func:`stacked_active_set`, compiled by numba (``cache=True``: compiled once per machine,
then loaded from ``__pycache__``): at the sizes of a control tick (tens of rows and columns)
the Python-level overhead of one numpy/LAPACK call is larger than its flops, and a binding
case needs several decompositions. The algorithm is the one of the Python implementation,
:meth:`StackedActiveSet.solve_python <hqp_dex.hqp.stacked_active_set.StackedActiveSet>`, step
for step; only the Householder QR is written out here instead of calling LAPACK ``dgeqrf``.

Stacked decomposition (see :mod:`~hqp_dex.hqp.nullspace`): the rows of the hierarchy in
priority order, each level's equality rows ``A_k`` followed by its held inequality rows
``W_k``, form ``S`` (shape ``(M, n)``); ``S^T = Q R`` by Householder reflections
``Q = H_0 ... H_{K-1}``, ``K = min(n, M)``, stored in place: row ``j`` of the work array holds
``R[:j+1, j]`` in its first ``j + 1`` entries and the tail of the ``j``-th Householder vector
after them. With ``L = R^T`` and ``y = Q^T x`` the stack reads ``L y = t``: rows met exactly by
forward substitution, the one group overflowing the directions left in least squares, ``x =
Q y``.

KKT verification (:func:`_verify`) of a candidate at which every inequality row holds: for
each stage (each level with equality rows, then the minimal-norm stage) the gradient of the
stage objective (``A_k^T (A_k x - b_k)``, then ``x``) is expanded on the leading stacked rows
(those of the levels above, at most the first ``K``, which are independent): the coefficients
of held rows must have the sign of an active inequality. Once a stage's rows span every
direction and every held row above it has a multiplier of strict sign, the optimal set is the
single point ``x`` and the stages below cannot move it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["DONE", "NOT_THIS_PATH", "stacked_active_set", "warm_up"]

#: Status of :func:`stacked_active_set`: solved and KKT-verified.
DONE = 1
#: Status of :func:`stacked_active_set`: the conditions of the stacked path do not hold
#: (dependent rows, a level left with a non-zero slack, no feasible start, iteration limit).
NOT_THIS_PATH = 0

# result of _verify besides a position in the working set
_VERIFIED = -1
_UNVERIFIABLE = -2


@numba.njit(cache=True)
def _factor(S: FloatArray, M: int, n: int, tol2: float, tau: FloatArray) -> bool:
    """Householder QR of ``S[:M]^T`` in place (see the module docstring); ``False`` when one
    of the first ``min(n, M)`` rows is dependent on the rows before it (its component
    orthogonal to them has squared norm ``<= tol2``)."""
    K = min(n, M)
    for j in range(K):
        vj = S[j, j + 1 : n]  # views: contiguous inner loops that LLVM vectorises
        alpha = S[j, j]
        xnorm2 = 0.0
        for i in range(vj.shape[0]):
            xnorm2 += vj[i] * vj[i]
        if xnorm2 == 0.0:
            tau[j] = 0.0
            beta = alpha
        else:
            beta = -math.copysign(math.sqrt(alpha * alpha + xnorm2), alpha)
            tau[j] = (beta - alpha) / beta
            scale = 1.0 / (alpha - beta)
            for i in range(vj.shape[0]):
                vj[i] *= scale
            S[j, j] = beta
        if beta * beta <= tol2:
            return False
        tj = tau[j]
        if tj == 0.0:
            continue
        m = vj.shape[0]
        r = j + 1
        while r + 3 < M:  # four rows at a time: independent sums (same result, more ILP)
            s0 = S[r, j + 1 : n]
            s1 = S[r + 1, j + 1 : n]
            s2 = S[r + 2, j + 1 : n]
            s3 = S[r + 3, j + 1 : n]
            w0 = S[r, j]
            w1 = S[r + 1, j]
            w2 = S[r + 2, j]
            w3 = S[r + 3, j]
            for i in range(m):
                v = vj[i]
                w0 += v * s0[i]
                w1 += v * s1[i]
                w2 += v * s2[i]
                w3 += v * s3[i]
            w0 *= tj
            w1 *= tj
            w2 *= tj
            w3 *= tj
            S[r, j] -= w0
            S[r + 1, j] -= w1
            S[r + 2, j] -= w2
            S[r + 3, j] -= w3
            for i in range(m):
                v = vj[i]
                s0[i] -= w0 * v
                s1[i] -= w1 * v
                s2[i] -= w2 * v
                s3[i] -= w3 * v
            r += 4
        while r < M:
            sr = S[r, j + 1 : n]
            w = S[r, j]
            for i in range(m):
                w += vj[i] * sr[i]
            w *= tj
            S[r, j] -= w
            for i in range(m):
                sr[i] -= w * vj[i]
            r += 1
    return True


@numba.njit(cache=True)
def _reflect(S: FloatArray, tau: FloatArray, j: int, n: int, v: FloatArray) -> None:
    """``v <- H_j v``, in place."""
    tj = tau[j]
    if tj != 0.0:
        vj = S[j, j + 1 : n]
        vt = v[j + 1 : n]
        w = v[j]
        for i in range(vj.shape[0]):
            w += vj[i] * vt[i]
        w *= tj
        v[j] -= w
        for i in range(vj.shape[0]):
            vt[i] -= w * vj[i]


@numba.njit(cache=True)
def _apply_q(S: FloatArray, tau: FloatArray, K: int, n: int, v: FloatArray) -> None:
    """``v <- Q v`` with ``Q = H_0 ... H_{K-1}``, in place."""
    for j in range(K - 1, -1, -1):
        _reflect(S, tau, j, n, v)


@numba.njit(cache=True)
def _apply_qt(S: FloatArray, tau: FloatArray, p: int, n: int, v: FloatArray) -> None:
    """``v <- H_{p-1} ... H_0 v``, in place: the first ``p`` entries of ``Q^T v``."""
    for j in range(p):
        _reflect(S, tau, j, n, v)


@numba.njit(cache=True)
def _forward(S: FloatArray, t: FloatArray, rows: int, y: FloatArray) -> None:
    """``y[:rows]`` from ``L[:rows, :rows] y = t[:rows]`` (forward substitution)."""
    for i in range(rows):
        si = S[i, :i]
        acc = t[i]
        for j in range(i):
            acc -= si[j] * y[j]
        y[i] = acc / S[i, i]


@numba.njit(cache=True)
def _lstsq_lower(S: FloatArray, t: FloatArray, y: FloatArray, start: int, end: int, n: int) -> None:
    """``y[start:n]`` = least-squares solution of the overflowing group ``[start, end)``:
    ``B z = t[start:end] - L[start:end, :start] y[:start]`` with ``B = L[start:end, start:n]``
    (lower trapezoidal, full column rank), by a Householder QR of ``B``."""
    d = n - start
    mg = end - start
    Bt = np.zeros((d, mg))  # column c of B, contiguous
    rhs = np.empty(mg)
    for r in range(mg):
        row = start + r
        acc = t[row]
        for j in range(start):
            acc -= S[row, j] * y[j]
        rhs[r] = acc
        for c in range(min(r + 1, d)):
            Bt[c, r] = S[row, start + c]
    for c in range(d):
        alpha = Bt[c, c]
        xnorm2 = 0.0
        for r in range(c + 1, mg):
            xnorm2 += Bt[c, r] * Bt[c, r]
        if xnorm2 == 0.0:
            continue
        beta = -math.copysign(math.sqrt(alpha * alpha + xnorm2), alpha)
        tc = (beta - alpha) / beta
        scale = 1.0 / (alpha - beta)
        for r in range(c + 1, mg):
            Bt[c, r] *= scale
        Bt[c, c] = beta
        for c2 in range(c + 1, d):
            w = Bt[c2, c]
            for r in range(c + 1, mg):
                w += Bt[c, r] * Bt[c2, r]
            w *= tc
            Bt[c2, c] -= w
            for r in range(c + 1, mg):
                Bt[c2, r] -= w * Bt[c, r]
        w = rhs[c]
        for r in range(c + 1, mg):
            w += Bt[c, r] * rhs[r]
        w *= tc
        rhs[c] -= w
        for r in range(c + 1, mg):
            rhs[r] -= w * Bt[c, r]
    for c in range(d - 1, -1, -1):
        acc = rhs[c]
        for c2 in range(c + 1, d):
            acc -= Bt[c2, c] * y[start + c2]
        y[start + c] = acc / Bt[c, c]


@numba.njit(cache=True)
def _evaluate(
    A: FloatArray,
    b: FloatArray,
    a_off: IntArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    c_off: IntArray,
    w_rows: IntArray,
    w_up: BoolArray,
    nw: int,
    a_rn2: FloatArray,
    c_rn2: FloatArray,
    rank_tol: float,
    feas_tol: float,
    S: FloatArray,
    t: FloatArray,
    tau: FloatArray,
    x: FloatArray,
    w_pos: IntArray,
    lv_start: IntArray,
    lv_end: IntArray,
) -> tuple[bool, int, int]:
    """Stacked solve with the rows ``w_rows[:nw]`` held at their bounds (``w_up``: upper),
    each after the equality rows of its level; ``x`` receives the solution, ``w_pos`` the
    stacked position of each held row, ``lv_start``/``lv_end`` those of each level's equality
    rows. Returns ``(ok, M, exact_rows)``; not ok: dependent rows, a non-finite solution, or
    held rows beyond the exactly-met part that are not at their bound."""
    n = A.shape[1]
    L = a_off.shape[0] - 1
    pos = 0
    norm2 = 0.0  # squared Frobenius norm of the whole stack
    # the group that overflows the n directions, [overflow_start, overflow_end): rows after
    # it are determined and take no part in the decomposition (they are not copied)
    overflow_start = 0
    overflow_end = -1
    for k in range(L):
        lv_start[k] = pos
        for r in range(a_off[k], a_off[k + 1]):
            norm2 += a_rn2[r]
            if overflow_end < 0:
                S[pos, :] = A[r]
                t[pos] = b[r]
            pos += 1
        lv_end[k] = pos
        if pos > lv_start[k] and overflow_end < 0:
            if pos >= n:
                overflow_end = pos
            else:
                overflow_start = pos
        held_start = pos
        for j in range(nw):
            r = w_rows[j]
            if c_off[k] <= r < c_off[k + 1]:
                norm2 += c_rn2[r]
                if overflow_end < 0:
                    S[pos, :] = C[r]
                    t[pos] = up[r] if w_up[j] else lo[r]
                w_pos[j] = pos
                pos += 1
        if pos > held_start and overflow_end < 0:
            if pos >= n:
                overflow_end = pos
            else:
                overflow_start = pos
    M = pos
    for i in range(n):
        x[i] = 0.0
    if M == 0:
        return True, 0, 0
    if not _factor(S, M if n >= M else overflow_end, n, rank_tol * rank_tol * norm2, tau):
        return False, M, 0
    K = min(n, M)
    # y, in x
    if n >= M or overflow_end == n:
        exact = K
        _forward(S, t, exact, x)
    else:
        exact = overflow_start
        _forward(S, t, exact, x)
        _lstsq_lower(S, t, x, overflow_start, overflow_end, n)
    _apply_q(S, tau, K, n, x)
    for i in range(n):
        if not math.isfinite(x[i]):
            return False, M, exact
    for j in range(nw):
        if w_pos[j] >= exact:
            r = w_rows[j]
            acc = 0.0
            for i in range(n):
                acc += C[r, i] * x[i]
            bound = up[r] if w_up[j] else lo[r]
            if abs(acc - bound) > feas_tol:
                return False, M, exact
    return True, M, exact


@numba.njit(cache=True)
def _row_norms2(M: FloatArray, out: FloatArray) -> None:
    """Squared norms of the rows of ``M``."""
    for r in range(M.shape[0]):
        mr = M[r]
        acc = 0.0
        for i in range(mr.shape[0]):
            acc += mr[i] * mr[i]
        out[r] = acc


@numba.njit(cache=True)
def _cx(C: FloatArray, x: FloatArray, out: FloatArray) -> None:
    """``out = C x``."""
    n = C.shape[1]
    P = C.shape[0]
    r = 0
    while r + 3 < P:  # four rows at a time (independent sums)
        c0 = C[r]
        c1 = C[r + 1]
        c2 = C[r + 2]
        c3 = C[r + 3]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for i in range(n):
            v = x[i]
            a0 += c0[i] * v
            a1 += c1[i] * v
            a2 += c2[i] * v
            a3 += c3[i] * v
        out[r] = a0
        out[r + 1] = a1
        out[r + 2] = a2
        out[r + 3] = a3
        r += 4
    while r < P:
        cr = C[r]
        acc = 0.0
        for i in range(n):
            acc += cr[i] * x[i]
        out[r] = acc
        r += 1


@numba.njit(cache=True)
def _feasible(
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    x: FloatArray,
    held: BoolArray,
    feas_tol: float,
    cx: FloatArray,
) -> bool:
    """Whether every inequality row not held holds at ``x`` (``cx`` receives ``C x``)."""
    _cx(C, x, cx)
    for r in range(C.shape[0]):
        if not held[r] and (cx[r] > up[r] + feas_tol or cx[r] < lo[r] - feas_tol):
            return False
    return True


@numba.njit(cache=True)
def _check_stage(
    S: FloatArray,
    tau: FloatArray,
    g: FloatArray,
    p: int,
    n: int,
    w_rows: IntArray,
    w_up: BoolArray,
    nw: int,
    w_pos: IntArray,
    free: BoolArray,
    c_rn: FloatArray,
    mu_tol: float,
    c: FloatArray,
) -> tuple[int, bool]:
    """Multipliers of the held rows among the first ``p`` stacked rows in the expansion of
    ``g`` (overwritten) on those rows: ``(position in the working set of the most wrong one
    or -1, whether some non-free held row among them has a multiplier within tolerance of
    zero)``."""
    gnorm2 = 0.0
    for i in range(n):
        gnorm2 += g[i] * g[i]
    scale = max(math.sqrt(gnorm2), 1.0)
    _apply_qt(S, tau, p, n, g)
    for i in range(p - 1, -1, -1):
        acc = g[i]
        for j in range(i + 1, p):
            acc -= S[j, i] * c[j]
        c[i] = acc / S[i, i]
    lim = mu_tol * scale
    worst = -1
    worst_v = lim
    weak = False
    for j in range(nw):
        q = w_pos[j]
        r = w_rows[j]
        if q >= p or free[r]:
            continue
        v = c[q] * c_rn[r]
        bad = v if w_up[j] else -v
        if bad > worst_v:
            worst = j
            worst_v = bad
        if abs(v) <= lim:
            weak = True
    return worst, weak


@numba.njit(cache=True)
def _verify(
    A: FloatArray,
    b: FloatArray,
    a_off: IntArray,
    x: FloatArray,
    S: FloatArray,
    tau: FloatArray,
    M: int,
    exact: int,
    w_rows: IntArray,
    w_up: BoolArray,
    nw: int,
    w_pos: IntArray,
    lv_start: IntArray,
    lv_end: IntArray,
    free: BoolArray,
    c_rn: FloatArray,
    feas_tol: float,
    mu_tol: float,
    g: FloatArray,
    c: FloatArray,
) -> int:
    """KKT verification of an evaluated working set (see the module docstring): ``-1``
    verified, ``-2`` not verifiable here (multipliers not unique), else the position in the
    working set of the held row to drop (its multiplier has the most wrong sign)."""
    if nw == 0:
        return _VERIFIED
    n = A.shape[1]
    K = min(n, M)
    L = a_off.shape[0] - 1
    for k in range(L):
        s0 = lv_start[k]
        s1 = lv_end[k]
        if s1 == s0:
            continue
        p = min(s0, K)
        rmax = 0.0
        for i in range(n):
            g[i] = 0.0
        # rows of the exactly-met part have a zero residual by construction
        first = a_off[k + 1] if s1 <= exact else a_off[k]
        for q in range(first, a_off[k + 1]):
            acc = -b[q]
            for i in range(n):
                acc += A[q, i] * x[i]
            rmax = max(rmax, abs(acc))
            for i in range(n):
                g[i] += A[q, i] * acc
        if rmax > feas_tol:
            worst, weak = _check_stage(
                S, tau, g, p, n, w_rows, w_up, nw, w_pos, free, c_rn, mu_tol, c
            )
            if worst >= 0:
                return worst if s0 <= K else _UNVERIFIABLE
        else:  # the level is met: zero gradient, no multiplier has a strict sign
            weak = False
            for j in range(nw):
                if w_pos[j] < p and not free[w_rows[j]]:
                    weak = True
                    break
        if s1 >= n and not weak:
            return _VERIFIED  # the optimal set of this level is the single point x
    for i in range(n):
        g[i] = x[i]
    worst, _ = _check_stage(S, tau, g, K, n, w_rows, w_up, nw, w_pos, free, c_rn, mu_tol, c)
    if worst >= 0:
        return worst if M <= K else _UNVERIFIABLE
    return _VERIFIED


@numba.njit(cache=True)
def stacked_active_set(
    A: FloatArray,
    b: FloatArray,
    a_off: IntArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    c_off: IntArray,
    w_rows0: IntArray,
    w_up0: BoolArray,
    x_prev: FloatArray,
    has_prev: bool,
    n_aug: int,
    search: bool,
    max_iter: int,
    rank_tol: float,
    feas_tol: float,
    mu_tol: float,
) -> tuple[int, FloatArray, IntArray, BoolArray, int]:
    """Exact solution of a hierarchy at which every inequality row holds.

    Args:
        A: Equality rows of every level, in level order, shape ``(mA, n)``.
        b: Their targets, shape ``(mA,)``.
        a_off: Level ``k`` owns the rows ``a_off[k]:a_off[k + 1]`` of ``A``, shape ``(L + 1,)``.
        C: Inequality rows of every level, in level order, shape ``(P, n)``.
        lo: Their lower bounds (may be ``-inf``), shape ``(P,)``.
        up: Their upper bounds (may be ``+inf``), shape ``(P,)``.
        c_off: Level ``k`` owns the rows ``c_off[k]:c_off[k + 1]`` of ``C``.
        w_rows0: First working set: rows of ``C`` held at a bound (no repetition).
        w_up0: Whether each is held at its upper bound.
        x_prev: Start of the primal active set (e.g. the previous solution) when the first
            working set (with up to ``n_aug`` rounds of added violated rows) gives no
            verified solution and ``x = 0`` is not feasible; shape ``(n,)``.
        has_prev: Whether ``x_prev`` may be used.
        n_aug: Rounds of "add the rows violated at the solution" on the first working set.
        search: Whether to run the primal active set after the first working set.
        max_iter: Maximum number of stacked decompositions in the primal active set.
        rank_tol: Relative tolerance under which a stacked row counts as dependent.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.

    Returns:
        ``(status, x, held rows, held at upper?, decompositions)``; ``status`` is
        :data:`DONE` or :data:`NOT_THIS_PATH` (then the other fields are meaningless).
    """
    n = A.shape[1]
    P = C.shape[0]
    L = a_off.shape[0] - 1
    Mmax = A.shape[0] + P
    S = np.empty((max(Mmax, 1), n))
    t = np.empty(max(Mmax, 1))
    tau = np.zeros(n)
    x = np.zeros(n)
    xw = np.zeros(n)
    x_free = np.zeros(n)
    step = np.zeros(n)
    g = np.zeros(n)
    c = np.zeros(max(Mmax, 1))
    cx = np.zeros(P)
    dc = np.zeros(P)
    w_rows = np.empty(P, dtype=np.int64)
    w_up = np.zeros(P, dtype=np.bool_)
    w_pos = np.zeros(P, dtype=np.int64)
    held = np.zeros(P, dtype=np.bool_)
    lv_start = np.zeros(L, dtype=np.int64)
    lv_end = np.zeros(L, dtype=np.int64)
    free = np.zeros(P, dtype=np.bool_)
    c_rn = np.zeros(P)
    c_rn2 = np.zeros(P)
    _row_norms2(C, c_rn2)
    for r in range(P):
        free[r] = lo[r] == up[r]
        c_rn[r] = math.sqrt(c_rn2[r])
    a_rn2 = np.zeros(A.shape[0])
    _row_norms2(A, a_rn2)
    nw = w_rows0.shape[0]
    for j in range(nw):
        w_rows[j] = w_rows0[j]
        w_up[j] = w_up0[j]
        held[w_rows0[j]] = True
    iterations = 0
    M = 0
    exact = 0
    have_free = False  # x_free holds the solution with no held row
    # 1. the first working set, plus the rows violated at its solution (n_aug rounds)
    drop = -1
    for aug in range(n_aug + 1):
        ok, M, exact = _evaluate(
            A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, a_rn2, c_rn2, rank_tol, feas_tol,
            S, t, tau, xw, w_pos, lv_start, lv_end,
        )  # fmt: skip
        iterations += 1
        if not ok:
            break
        if nw == 0:
            x_free[:] = xw
            have_free = True
        if _feasible(C, lo, up, xw, held, feas_tol, cx):
            j = _verify(
                A, b, a_off, xw, S, tau, M, exact, w_rows, w_up, nw, w_pos, lv_start, lv_end,
                free, c_rn, feas_tol, mu_tol, g, c,
            )  # fmt: skip
            if j == _VERIFIED:
                return DONE, xw.copy(), w_rows[:nw].copy(), w_up[:nw].copy(), iterations
            if j >= 0:
                drop = j
            break
        if aug == n_aug or P == 0:
            break
        for r in range(P):
            if not held[r]:
                if cx[r] > up[r] + feas_tol:
                    w_rows[nw] = r
                    w_up[nw] = True
                    held[r] = True
                    nw += 1
                elif cx[r] < lo[r] - feas_tol:
                    w_rows[nw] = r
                    w_up[nw] = False
                    held[r] = True
                    nw += 1
    if not search or P == 0:
        return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
    # 2. primal active set from a feasible point: the solution of step 1 with its working
    # set if it was feasible, else x_start with no held row
    need_eval = True
    if drop >= 0:
        x[:] = xw
    else:
        for j in range(nw):
            held[w_rows[j]] = False
        nw = 0
        x[:] = 0.0
        if not _feasible(C, lo, up, x, held, feas_tol, cx):
            if not has_prev or not _feasible(C, lo, up, x_prev, held, feas_tol, cx):
                return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
            x[:] = x_prev
        if have_free:
            xw[:] = x_free
            need_eval = False
    _cx(C, x, cx)
    for _ in range(max_iter):
        if drop >= 0:
            r = w_rows[drop]
            held[r] = False
            for j in range(drop, nw - 1):
                w_rows[j] = w_rows[j + 1]
                w_up[j] = w_up[j + 1]
            nw -= 1
            drop = -1
            need_eval = True
        if need_eval:
            ok, M, exact = _evaluate(
                A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, a_rn2, c_rn2, rank_tol, feas_tol,
                S, t, tau, xw, w_pos, lv_start, lv_end,
            )  # fmt: skip
            iterations += 1
            if not ok:
                return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
            need_eval = False
        # ratio test along x -> xw over the rows not held
        snorm2 = 0.0
        for i in range(n):
            step[i] = xw[i] - x[i]
            snorm2 += step[i] * step[i]
        _cx(C, step, dc)
        eps = 1e-13 * math.sqrt(snorm2)
        best = 1.0
        block = -1
        at_up = False
        for r in range(P):
            if held[r]:
                continue
            e = eps * c_rn[r]
            d = dc[r]
            if d > e:
                a = (up[r] - cx[r]) / d
                if a < best:
                    best = a
                    block = r
                    at_up = True
            elif d < -e:
                a = (lo[r] - cx[r]) / d
                if a < best:
                    best = a
                    block = r
                    at_up = False
        if block >= 0:
            alpha = max(best, 0.0)
            for i in range(n):
                x[i] += alpha * step[i]
            _cx(C, x, cx)
            w_rows[nw] = block
            w_up[nw] = at_up
            held[block] = True
            nw += 1
            need_eval = True
            continue
        x[:] = xw
        _cx(C, x, cx)
        j = _verify(
            A, b, a_off, xw, S, tau, M, exact, w_rows, w_up, nw, w_pos, lv_start, lv_end,
            free, c_rn, feas_tol, mu_tol, g, c,
        )  # fmt: skip
        if j == _VERIFIED:
            return DONE, xw.copy(), w_rows[:nw].copy(), w_up[:nw].copy(), iterations
        if j < 0:
            return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
        drop = j
    return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations


def warm_up() -> None:
    """Compile (or load from the cache) :func:`stacked_active_set` for the argument types it
    is called with, on a tiny hierarchy: the first control tick then pays no compilation."""
    A = np.ones((1, 2))
    C = np.eye(2)
    stacked_active_set(
        A, np.ones(1), np.array([0, 0, 1], dtype=np.int64), C, -np.ones(2), np.ones(2),
        np.array([0, 2, 2], dtype=np.int64), np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.bool_), np.zeros(2), False, 2, True, 60, 1e-10, 1e-9, 1e-9,
    )  # fmt: skip
