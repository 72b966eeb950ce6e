"""Compiled general stacked active set: rank-revealing per level, slacks, damping.

The regular stacked path (:mod:`~hqp_dex.hqp.stacked_kernel`) needs independent stacked rows
and a hierarchy at which every inequality row holds. The hierarchies of a control loop are
often degenerate: task rows written as two-sided inequalities with ``lower == upper``, the
same row in two levels, a lower level that asks more than the bounds held above allow (its
rows then depend on held rows), levels left with a non-zero slack, damped levels. This kernel
solves all of those in one stacked decomposition per working set, the hierarchical complete
orthogonal decomposition (HCOD) of Escande, Mansard & Wieber (2014, *Hierarchical quadratic
programming: fast online humanoid-robot motion generation*, IJRR 33(7)), with their primal
active set over the whole hierarchy.

Stack and decomposition
    The stack holds, level by level, the equality rows ``A_k`` (target ``b_k``) and the held
    inequality rows of the level (target: the bound they are held at); rows with
    ``lower == upper`` are always held (they are equalities). ``S`` (shape ``(M, n)``) is
    reduced by Householder reflections applied to its rows, ``S = L Q^T``, with *row pivoting
    within each level*: the next reflection is built on the level's row with the largest
    component outside the directions taken so far, until none is above tolerance (relative to
    the level's rows). Level ``k`` thus owns the directions ``[s_k, s_k + r_k)`` of ``y = Q^T
    x``; its pivot rows form a lower-triangular block on them, its other rows (dependent on
    the rows above or on its pivot rows) have no component beyond them. ``r_k = 0`` when the
    levels above have taken every direction.

Solution
    With ``y_{<s_k}`` fixed by the levels above, level ``k`` solves the small full-column-rank
    problem ``min ||B_k z - (t_k - L_{k,<s_k} y_{<s_k})||^2 + lambda_k^2 ||z||^2`` over its
    ``r_k`` coordinates (forward substitution when it has no dependent row and no damping,
    else a Householder least squares); ``x = Q y``. The residual of a held inequality row at
    its own level is its slack. Damping acts on the level's own coordinates only: since ``x =
    Q y`` and the levels above fix ``y_{<s_k}``, ``lambda^2 ||z||^2`` is ``lambda^2 ||x||^2``
    up to a constant over the optimal set of the levels above (restricted to the working
    set), the damped problem of :mod:`~hqp_dex.hqp.solver`.

KKT verification, stage by stage (each level, then the minimal-norm stage)
    * primal: every inequality row not held holds at ``x`` (and, for a damped level ``k``, at
      the level's own minimiser ``x_k = Q [y_{<s_k + r_k}, 0]``, which differs from ``x``);
    * the held rows of level ``k`` have a slack of the sign of a violation (``C x >= upper``
      at an upper bound): the multiplier of ``C x - w <= upper`` is the slack itself;
    * the gradient of the stage objective (``sum_c res_c s_c + lambda_k^2 x_k``, then ``x``),
      which lies in the span of the rows above by construction, is expanded on the pivot
      rows above (a triangular solve: the expansion is unique; dependent rows get a zero
      multiplier, which is a valid choice). Held rows at their bound with a zero slack must
      have the sign of an active inequality, except those that an earlier stage has already
      fixed at their bound (a strict multiplier there: every optimum of that convex stage
      keeps the row active; for a damped stage this is the definition of the damped problem,
      :mod:`~hqp_dex.hqp.solver`) and rows with a slack, which are equalities for the levels
      below (every optimum of their level has the same slack).

    Once the rows fixed so far span every direction, the stages below cannot move ``x``.

Rows held for the stages below a releasing one
    A damped level's minimiser is one point: holding for it a row that only a level below
    needs would move that point. A row that a stage ``k`` releases (a multiplier of the
    wrong sign, or, for a row of level ``k``, a slack of the wrong sign) and that the step then
    brings back to its bound while the stages down to
    ``k`` alone keep it inside is held from stage ``k + 1`` on: it is stacked in the group
    of rows held for that stage, between levels ``k`` and ``k + 1`` (the stack has ``2 L``
    groups: for each level, the rows held from it on, then its own rows). Such a row must be
    met exactly there; the stages above it do not see it (for a damped one, its minimiser
    must satisfy it, which the primal check verifies).

Search (primal active set on the problem with slacks)
    The first working set (the previous call's, or none) is solved; the rows violated at its
    solution join the working set with their slack, which makes that point feasible for the
    problem with slacks. Then: step towards the solution of the working set; stop at the
    first row not held that would be violated and add it; at a full step, verify; drop the
    worst-signed row of the first stage that fails; stop when verified. A damped level whose
    own minimiser leaves the working set, or the iteration limit, returns
    :data:`NOT_THIS_PATH`: the cascade then solves the hierarchy.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.stacked_kernel import apply_reflector

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["DONE", "NOT_THIS_PATH", "hcod_active_set", "warm_up"]

#: Status of :func:`hcod_active_set` when solved and KKT-verified.
DONE = 1
#: Status of :func:`hcod_active_set` when not solved here (iteration limit, a damped level
#: whose minimiser leaves the working set, multipliers that cannot be verified, non-finite
#: data).
NOT_THIS_PATH = 0

_VERIFIED = -1
_UNVERIFIABLE = -2
_DAMPED_OUT = -3

# hstate of an inequality row
_FREE = 0
_UP = 1
_LO = -1
_EQ = 2


@numba.njit(cache=True)
def _build(
    A: FloatArray,
    b: FloatArray,
    a_off: IntArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    c_off: IntArray,
    hstate: IntArray,
    astage: IntArray,
    level_of: IntArray,
    S: FloatArray,
    t: FloatArray,
    src: IntArray,
    g_off: IntArray,
) -> int:
    """Stack the rows in ``2 L`` groups; returns ``M``. Group ``2 k``: the rows of the levels
    above ``k`` held for the stages from ``k`` on only (``astage = k``); group ``2 k + 1``:
    level ``k``'s equality rows and its own held rows. ``src[c] >= 0`` is a row of ``A``,
    ``src[c] = -1 - r`` row ``r`` of ``C``."""
    n = A.shape[1]
    L = a_off.shape[0] - 1
    P = C.shape[0]
    M = 0
    for k in range(L):
        g_off[2 * k] = M
        for r in range(P):
            if hstate[r] != _FREE and astage[r] == k and level_of[r] < k:
                for j in range(n):
                    S[M, j] = C[r, j]
                t[M] = lo[r] if hstate[r] == _LO else up[r]
                src[M] = -1 - r
                M += 1
        g_off[2 * k + 1] = M
        for i in range(a_off[k], a_off[k + 1]):
            for j in range(n):
                S[M, j] = A[i, j]
            t[M] = b[i]
            src[M] = i
            M += 1
        for r in range(c_off[k], c_off[k + 1]):
            h = hstate[r]
            if h == _FREE or astage[r] != k:
                continue
            for j in range(n):
                S[M, j] = C[r, j]
            t[M] = lo[r] if h == _LO else up[r]
            src[M] = -1 - r
            M += 1
    g_off[2 * L] = M
    return M


@numba.njit(cache=True)
def _factor(
    S: FloatArray,
    t: FloatArray,
    src: IntArray,
    g_off: IntArray,
    L: int,
    n: int,
    rank_tol2: float,
    V: FloatArray,
    tau: FloatArray,
    s_k: IntArray,
    r_k: IntArray,
    rn2: FloatArray,
    rn2_0: FloatArray,
) -> int:
    """Householder reduction of the stacked rows with pivoting within each level (see the
    module docstring); returns the rank. Row ``c`` of ``S`` ends holding its coordinates in
    ``Q``; pivot rows are moved to the front of their level."""
    rank = 0
    for k in range(L):
        g0, g1 = g_off[k], g_off[k + 1]
        s_k[k] = rank
        scale2 = 0.0
        for c in range(g0, g1):
            for j in range(n):
                scale2 += S[c, j] * S[c, j]
        tol2 = rank_tol2 * max(scale2, 1e-300)
        # squared norms of the rows' components beyond the directions taken, downdated
        # after each reflection (recomputed where cancellation would spoil them)
        for c in range(g0, g1):
            v = 0.0
            for j in range(rank, n):
                v += S[c, j] * S[c, j]
            rn2[c] = v
            rn2_0[c] = v
        p = g0
        while p < g1 and rank < n:
            best = -1
            best_v = tol2
            for c in range(p, g1):
                v = rn2[c]
                if v <= 1e-4 * rn2_0[c] or v <= 100.0 * tol2:
                    v = 0.0
                    for j in range(rank, n):
                        v += S[c, j] * S[c, j]
                    rn2[c] = v
                    rn2_0[c] = v
                if v > best_v:
                    best_v = v
                    best = c
            if best < 0:
                break
            # the exact norm of the pivot
            v = 0.0
            for j in range(rank, n):
                v += S[best, j] * S[best, j]
            best_v = v
            if best != p:
                for j in range(n):
                    tmp = S[p, j]
                    S[p, j] = S[best, j]
                    S[best, j] = tmp
                tmp = t[p]
                t[p] = t[best]
                t[best] = tmp
                it = src[p]
                src[p] = src[best]
                src[best] = it
                tmp = rn2[p]
                rn2[p] = rn2[best]
                rn2[best] = tmp
                tmp = rn2_0[p]
                rn2_0[p] = rn2_0[best]
                rn2_0[best] = tmp
            # reflection on coordinates [rank, n) of row p (LAPACK's convention: v[rank] = 1)
            alpha = S[p, rank]
            xnorm2 = best_v - alpha * alpha
            V[rank, rank] = 1.0
            if xnorm2 <= 0.0:
                tau[rank] = 0.0
                beta = alpha
                for j in range(rank + 1, n):
                    V[rank, j] = 0.0
            else:
                beta = -math.copysign(math.sqrt(best_v), alpha)
                tau[rank] = (beta - alpha) / beta
                scale = 1.0 / (alpha - beta)
                for j in range(rank + 1, n):
                    V[rank, j] = S[p, j] * scale
                    S[p, j] = 0.0
            S[p, rank] = beta
            tr = tau[rank]
            M = g_off[L]
            if tr != 0.0:
                apply_reflector(S, V, rank, rank, p + 1, M, n, tr)
            for c in range(p + 1, g1):
                rn2[c] -= S[c, rank] * S[c, rank]
            rank += 1
            p += 1
        r_k[k] = rank - s_k[k]
    return rank


@numba.njit(cache=True)
def _small_lstsq(
    S: FloatArray,
    rows0: int,
    rows1: int,
    col0: int,
    r: int,
    rhs: FloatArray,
    lam: float,
    G: FloatArray,
    z: FloatArray,
) -> None:
    """``z[:r] = argmin ||S[rows0:rows1, col0:col0 + r] z - rhs||^2 + lam^2 ||z||^2``
    (Householder QR of the stacked ``[B; lam I]``, full column rank)."""
    m = rows1 - rows0
    mm = m + r if lam > 0.0 else m
    for i in range(m):
        for j in range(r):
            G[i, j] = S[rows0 + i, col0 + j]
        G[i, r] = rhs[i]
    if lam > 0.0:
        for i in range(r):
            for j in range(r + 1):
                G[m + i, j] = 0.0
            G[m + i, i] = lam
    for j in range(r):
        norm2 = 0.0
        for i in range(j, mm):
            norm2 += G[i, j] * G[i, j]
        norm = math.sqrt(norm2)
        if norm == 0.0:
            continue
        a0 = G[j, j]
        alpha = -norm if a0 >= 0.0 else norm
        v0 = a0 - alpha
        vv = v0 * v0 + norm2 - a0 * a0
        if vv <= 0.0:
            continue
        tr = 2.0 / vv
        for jj in range(j + 1, r + 1):
            w = v0 * G[j, jj]
            for i in range(j + 1, mm):
                w += G[i, j] * G[i, jj]
            w *= tr
            G[j, jj] -= w * v0
            for i in range(j + 1, mm):
                G[i, jj] -= w * G[i, j]
        G[j, j] = alpha
    for j in range(r - 1, -1, -1):
        v = G[j, r]
        for jj in range(j + 1, r):
            v -= G[j, jj] * z[jj]
        z[j] = v / G[j, j]


@numba.njit(cache=True)
def _solve(
    S: FloatArray,
    t: FloatArray,
    g_off: IntArray,
    L: int,
    n: int,
    lam: FloatArray,
    s_k: IntArray,
    r_k: IntArray,
    y: FloatArray,
    res: FloatArray,
    rhs: FloatArray,
    G: FloatArray,
    z: FloatArray,
) -> None:
    """Lexicographic (damped) least-squares coordinates ``y`` of the stack and the residual
    ``res[c] = S[c] y - t[c]`` of every stacked row."""
    for i in range(n):
        y[i] = 0.0
    for k in range(L):
        g0, g1 = g_off[k], g_off[k + 1]
        s, r = s_k[k], r_k[k]
        for c in range(g0, g1):
            v = t[c]
            for j in range(s):
                v -= S[c, j] * y[j]
            rhs[c - g0] = v
        if r > 0:
            if g1 - g0 == r and lam[k] == 0.0:
                for i in range(r):
                    v = rhs[i]
                    for j in range(i):
                        v -= S[g0 + i, s + j] * y[s + j]
                    y[s + i] = v / S[g0 + i, s + i]
            else:
                _small_lstsq(S, g0, g1, s, r, rhs, lam[k], G, z)
                for i in range(r):
                    y[s + i] = z[i]
        e = s + r
        for c in range(g0, g1):
            v = -t[c]
            for j in range(e):
                v += S[c, j] * y[j]
            res[c] = v


@numba.njit(cache=True)
def _apply_q(
    V: FloatArray, tau: FloatArray, rank: int, n: int, y: FloatArray, x: FloatArray
) -> None:
    """``x = Q y`` with ``Q = H_0 ... H_{rank-1}``."""
    for i in range(n):
        x[i] = y[i]
    for q in range(rank - 1, -1, -1):
        w = x[q]
        for j in range(q + 1, n):
            w += V[q, j] * x[j]
        w *= tau[q]
        if w != 0.0:
            x[q] -= w
            for j in range(q + 1, n):
                x[j] -= w * V[q, j]


@numba.njit(cache=True)
def _truncated(
    V: FloatArray,
    tau: FloatArray,
    rank: int,
    n: int,
    y: FloatArray,
    e: int,
    yk: FloatArray,
    xk: FloatArray,
) -> None:
    """``xk = Q [y[:e], 0]``: the point the stages that own the directions ``[0, e)`` reach."""
    for j in range(n):
        yk[j] = y[j] if j < e else 0.0
    _apply_q(V, tau, rank, n, yk, xk)


@numba.njit(cache=True)
def _holds_at_stage(
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    hstate: IntArray,
    astage: IntArray,
    k: int,
    r1: int,
    x: FloatArray,
    tol: float,
) -> bool:
    """Whether every inequality row ``< r1`` not held for stage ``k`` (free, or held from a
    later stage on) holds at ``x`` (with ``k = L``: every row not held)."""
    n = C.shape[1]
    for r in range(r1):
        if hstate[r] != _FREE and astage[r] <= k:
            continue
        v = 0.0
        for j in range(n):
            v += C[r, j] * x[j]
        if v > up[r] + tol or v < lo[r] - tol:
            return False
    return True


@numba.njit(cache=True)
def _verify(
    S: FloatArray,
    src: IntArray,
    g_off: IntArray,
    L: int,
    n: int,
    rank: int,
    lam: FloatArray,
    s_k: IntArray,
    r_k: IntArray,
    y: FloatArray,
    res: FloatArray,
    hstate: IntArray,
    astage: IntArray,
    c_off: IntArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    c_rn: FloatArray,
    V: FloatArray,
    tau: FloatArray,
    feas_tol: float,
    mu_tol: float,
    piv: IntArray,
    fixed: BoolArray,
    gy: FloatArray,
    mu: FloatArray,
    yk: FloatArray,
    xk: FloatArray,
    stage: IntArray,
) -> int:
    """KKT verification (module docstring): ``-1`` verified, ``-2`` unverifiable, ``-3`` a
    damped level's own minimiser violates a row not held for it, else the stacked position
    of the row to drop (``stage[0]``: the stage that asks for it, ``L`` the minimal-norm
    one; ``-1``: its own level, by the sign of its slack)."""
    G = 2 * L
    # pivot rows in direction order: direction q is owned by stacked row piv[q]
    for g in range(G):
        for i in range(r_k[g]):
            piv[s_k[g] + i] = g_off[g] + i
    M = g_off[G]
    for c in range(M):
        fixed[c] = False
    n_fixed = 0  # directions whose pivot row is fixed (equality, slack, or fixed at bound)
    for k in range(L + 1):
        stage[0] = k
        if k < L:
            ga = 2 * k  # rows held from this stage on: met exactly, or this is not the path
            for c in range(g_off[ga], g_off[ga + 1]):
                if abs(res[c]) > feas_tol:
                    return _UNVERIFIABLE
            g = 2 * k + 1
            g0, g1 = g_off[g], g_off[g + 1]
            s = s_k[g]
            # the level's own held rows: the slack has the sign of a violation
            worst = -1
            worst_v = feas_tol
            for c in range(g0, g1):
                sc = src[c]
                if sc >= 0:
                    continue
                r = -1 - sc
                h = hstate[r]
                if h == _EQ:
                    continue
                w = res[c]
                bad = -w if h == _UP else w
                if bad > worst_v:
                    worst_v = bad
                    worst = c
            if worst >= 0:
                stage[0] = -1
                return worst
            if lam[k] > 0.0 and c_off[k + 1] > 0:
                # the damped level's own minimiser must keep the rows not held for it
                _truncated(V, tau, rank, n, y, s + r_k[g], yk, xk)
                if not _holds_at_stage(C, lo, up, hstate, astage, k, c_off[k + 1], xk, feas_tol):
                    return _DAMPED_OUT
            # gradient of the stage objective in the coordinates y, on [0, s)
            any_res = lam[k] > 0.0
            for c in range(g0, g1):
                if abs(res[c]) > feas_tol:
                    any_res = True
            if any_res:
                for j in range(s):
                    gy[j] = lam[k] * lam[k] * y[j]
                for c in range(g0, g1):
                    w = res[c]
                    for j in range(s):
                        gy[j] += w * S[c, j]
            p = s
        else:
            p = rank
            any_res = True
            for j in range(p):
                gy[j] = y[j]
        if any_res and p > 0:
            # expansion gy = sum_q mu_q S[piv[q], :p]: back substitution, lower-triangular
            gn2 = 0.0
            for j in range(p):
                gn2 += gy[j] * gy[j]
            lim = mu_tol * max(math.sqrt(gn2), 1.0)
            for q in range(p - 1, -1, -1):
                v = gy[q]
                for q2 in range(q + 1, p):
                    v -= mu[q2] * S[piv[q2], q]
                mu[q] = v / S[piv[q], q]
            worst = -1
            worst_v = lim
            for q in range(p):
                c = piv[q]
                sc = src[c]
                if sc >= 0 or fixed[c]:
                    continue
                r = -1 - sc
                h = hstate[r]
                if h == _EQ:
                    continue
                v = mu[q] * c_rn[r]
                bad = v if h == _UP else -v
                if bad > worst_v:
                    worst_v = bad
                    worst = c
            if worst >= 0:
                return worst
            # a strict multiplier fixes its row for the stages below (on an undamped stage
            # every optimum keeps the row active; on a damped one, by definition)
            for q in range(p):
                c = piv[q]
                sc = src[c]
                if sc >= 0 or fixed[c]:
                    continue
                r = -1 - sc
                if hstate[r] == _EQ or abs(mu[q] * c_rn[r]) > lim:
                    fixed[c] = True
                    n_fixed += 1
        if k == L:
            break
        # the level's own rows: equalities, and held rows with a slack, are fixed below
        g = 2 * k + 1
        g0 = g_off[g]
        for i in range(r_k[g]):
            c = g0 + i
            sc = src[c]
            if sc >= 0:
                fixed[c] = True
                n_fixed += 1
            else:
                r = -1 - sc
                if hstate[r] == _EQ or abs(res[c]) > feas_tol:
                    fixed[c] = True
                    n_fixed += 1
        if n_fixed >= n:
            return _VERIFIED
    return _VERIFIED


@numba.njit(cache=True)
def hcod_active_set(
    A: FloatArray,
    b: FloatArray,
    a_off: IntArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    c_off: IntArray,
    lam: FloatArray,
    w_rows0: IntArray,
    w_up0: BoolArray,
    w_stage0: IntArray,
    max_iter: int,
    rank_tol: float,
    feas_tol: float,
    mu_tol: float,
) -> tuple[int, FloatArray, IntArray, BoolArray, IntArray, int, IntArray]:
    """Exact (damped) lexicographic solution of a hierarchy, any rank, with slacks.

    Args:
        A, b, a_off, C, lo, up, c_off: The hierarchy in the flat layout of
            :func:`~hqp_dex.hqp.stacked_kernel.stacked_active_set` (shapes ``(mA, n)``,
            ``(mA,)``, ``(L + 1,)``, ``(P, n)``, ``(P,)``, ``(P,)``, ``(L + 1,)``).
        lam: Damping of each level, shape ``(L,)`` (0: exact).
        w_rows0: First working set: rows of ``C`` held at a bound (e.g. the previous call's).
        w_up0: Whether each is held at its upper bound.
        w_stage0: The stage from which each is held (its own level, or a lower one: see
            the module docstring).
        max_iter: Maximum number of stacked decompositions.
        rank_tol: Relative tolerance under which a row counts as dependent on the rows above
            and before it (relative to the norm of its level's rows).
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.

    Returns:
        ``(status, x, held rows, held at upper?, their stages, decompositions, rank of each
        level)``.
    """
    n = A.shape[1]
    mA = A.shape[0]
    P = C.shape[0]
    L = a_off.shape[0] - 1
    Mmax = max(mA + P, 1)
    S = np.empty((Mmax, n))
    t = np.empty(Mmax)
    src = np.empty(Mmax, dtype=np.int64)
    G = 2 * L
    g_off = np.zeros(G + 1, dtype=np.int64)
    V = np.empty((n, n))
    tau = np.zeros(n)
    s_k = np.zeros(G, dtype=np.int64)
    r_k = np.zeros(G, dtype=np.int64)
    lam_g = np.zeros(G)
    for k in range(L):
        lam_g[2 * k + 1] = lam[k]
    level_of = np.zeros(P, dtype=np.int64)
    for k in range(L):
        for r in range(c_off[k], c_off[k + 1]):
            level_of[r] = k
    astage = level_of.copy()
    drop_stage = np.full(P, -1, dtype=np.int64)
    stage = np.zeros(1, dtype=np.int64)
    y = np.zeros(n)
    x = np.zeros(n)
    xs = np.zeros(n)
    step = np.zeros(n)
    res = np.zeros(Mmax)
    rn2 = np.zeros(Mmax)
    rn2_0 = np.zeros(Mmax)
    rhs = np.zeros(Mmax)
    Gm = np.empty((Mmax + n, n + 1))
    z = np.zeros(n)
    piv = np.zeros(n, dtype=np.int64)
    fixed = np.zeros(Mmax, dtype=np.bool_)
    gy = np.zeros(n)
    mu = np.zeros(n)
    yk = np.zeros(n)
    xk = np.zeros(n)
    c_rn = np.zeros(P)
    hstate = np.zeros(P, dtype=np.int64)
    for r in range(P):
        v = 0.0
        for j in range(n):
            v += C[r, j] * C[r, j]
        c_rn[r] = math.sqrt(v)
        if lo[r] == up[r]:
            hstate[r] = _EQ
    for j in range(w_rows0.shape[0]):
        r = w_rows0[j]
        if hstate[r] == _FREE:
            if w_up0[j] and math.isfinite(up[r]):
                hstate[r] = _UP
            elif not w_up0[j] and math.isfinite(lo[r]):
                hstate[r] = _LO
            if hstate[r] != _FREE and level_of[r] <= w_stage0[j] < L:
                astage[r] = w_stage0[j]
    rank_tol2 = rank_tol * rank_tol
    iterations = 0
    # start at x = 0, feasible for the problem with slacks once the rows violated there are
    # held (with their slack); any working set is feasible there, the first one included
    for r in range(P):
        if hstate[r] == _FREE:
            if up[r] < -feas_tol:
                hstate[r] = _UP
            elif lo[r] > feas_tol:
                hstate[r] = _LO
    rank = 0
    for _ in range(max_iter):
        _build(A, b, a_off, C, lo, up, c_off, hstate, astage, level_of, S, t, src, g_off)
        rank = _factor(S, t, src, g_off, G, n, rank_tol2, V, tau, s_k, r_k, rn2, rn2_0)
        _solve(S, t, g_off, G, n, lam_g, s_k, r_k, y, res, rhs, Gm, z)
        _apply_q(V, tau, rank, n, y, xs)
        iterations += 1
        finite = True
        for i in range(n):
            if not math.isfinite(xs[i]):
                finite = False
        if not finite:
            break
        # ratio test along x -> xs over the rows not held
        snorm2 = 0.0
        for i in range(n):
            step[i] = xs[i] - x[i]
            snorm2 += step[i] * step[i]
        eps = 1e-13 * math.sqrt(snorm2)
        best = 1.0
        block = -1
        at_up = False
        for r in range(P):
            if hstate[r] != _FREE:
                continue
            d = 0.0
            cr = 0.0
            for j in range(n):
                d += C[r, j] * step[j]
                cr += C[r, j] * x[j]
            e = eps * c_rn[r]
            if d > e and math.isfinite(up[r]):
                a = (up[r] - cr) / d
                if a < best:
                    best = a
                    block = r
                    at_up = True
            elif d < -e and math.isfinite(lo[r]):
                a = (lo[r] - cr) / d
                if a < best:
                    best = a
                    block = r
                    at_up = False
        if block >= 0:
            alpha = max(best, 0.0)
            for i in range(n):
                x[i] += alpha * step[i]
            hstate[block] = _UP if at_up else _LO
            # a row that a stage released and that the stages below that one bring back to
            # its bound (the stages down to the releasing one alone keep it) is held from the
            # next stage on, never for the stages that released it
            astage[block] = level_of[block]
            ds = drop_stage[block]
            if level_of[block] <= ds < L - 1:
                _truncated(V, tau, rank, n, y, s_k[2 * ds + 1] + r_k[2 * ds + 1], yk, xk)
                v = 0.0
                for i in range(n):
                    v += C[block, i] * xk[i]
                if lo[block] - feas_tol <= v <= up[block] + feas_tol:
                    astage[block] = ds + 1
            continue
        for i in range(n):
            x[i] = xs[i]
        if not _holds_at_stage(C, lo, up, hstate, astage, L, P, xs, feas_tol):
            break  # never expected (the ratio test keeps the rows not held): do not guess
        j = _verify(
            S, src, g_off, L, n, rank, lam, s_k, r_k, y, res, hstate, astage, c_off, C, lo,
            up, c_rn, V, tau, feas_tol, mu_tol, piv, fixed, gy, mu, yk, xk, stage,
        )  # fmt: skip
        if j == _VERIFIED:
            nw = 0
            for r in range(P):
                if hstate[r] != _FREE:
                    nw += 1
            w_rows = np.empty(nw, dtype=np.int64)
            w_up = np.zeros(nw, dtype=np.bool_)
            w_stage = np.zeros(nw, dtype=np.int64)
            q = 0
            for r in range(P):
                if hstate[r] != _FREE:
                    w_rows[q] = r
                    w_up[q] = hstate[r] != _LO
                    w_stage[q] = astage[r]
                    q += 1
            ranks = np.zeros(L, dtype=np.int64)
            for k in range(L):
                ranks[k] = r_k[2 * k] + r_k[2 * k + 1]
            return DONE, xs.copy(), w_rows, w_up, w_stage, iterations, ranks
        if j < 0:
            break
        r = -1 - src[j]
        if stage[0] >= 0:
            if drop_stage[r] >= stage[0] and astage[r] > level_of[r]:
                break  # released again by a stage it was already moved past: do not cycle
            drop_stage[r] = stage[0]
        else:  # released by its own level (its slack): the levels below may still hold it
            drop_stage[r] = level_of[r]
        # a held row whose slack has the wrong sign is released, unless it lies beyond its
        # other bound: it is then held there (the point stays feasible with slacks)
        v = 0.0
        for i in range(n):
            v += C[r, i] * x[i]
        if hstate[r] == _LO and v > up[r] + feas_tol:
            hstate[r] = _UP
        elif hstate[r] == _UP and v < lo[r] - feas_tol:
            hstate[r] = _LO
        else:
            hstate[r] = _FREE
            astage[r] = level_of[r]
    return (
        NOT_THIS_PATH, x, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.bool_),
        np.zeros(0, dtype=np.int64), iterations, np.zeros(L, dtype=np.int64),
    )  # fmt: skip


def warm_up() -> None:
    """Compile (or load from numba's cache) :func:`hcod_active_set` on a tiny hierarchy."""
    hcod_active_set(
        np.ones((1, 2)), np.ones(1), np.array([0, 0, 1], dtype=np.int64), np.eye(2),
        -np.ones(2), np.ones(2), np.array([0, 2, 2], dtype=np.int64), np.zeros(2),
        np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.bool_), np.zeros(0, dtype=np.int64),
        60, 1e-10, 1e-9, 1e-9,
    )  # fmt: skip
