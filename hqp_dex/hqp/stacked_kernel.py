"""Compiled inner loop of the stacked active set (:mod:`~hqp_dex.hqp.stacked_active_set`).

The whole search, from the first working set to the KKT-verified solution, runs in one call
of :func:`stacked_active_set`, compiled by numba (``cache=True``: compiled once per machine,
then loaded from ``__pycache__``): at the sizes of a control tick (tens of rows and columns)
the Python-level overhead of one numpy/LAPACK call is larger than its flops, and a binding
case needs several decompositions. The algorithm is the one of the Python reference path
(``StackedActiveSet(compiled=False)``), step for step; the linear algebra differs:

* Stacked decomposition (see :mod:`~hqp_dex.hqp.nullspace`): the rows of the hierarchy in
  priority order, each level's equality rows ``A_k`` followed by its held inequality rows
  ``W_k``, form ``S`` (shape ``(M, n)``); ``S = L Q^T`` with ``L`` lower trapezoidal (row
  ``c`` of ``L`` holds the coordinates of stacked row ``c`` in the orthonormal basis ``Q``,
  zero after its own position). With ``y = Q^T x`` the stack reads ``L y = t``: the rows that
  fit in the ``n`` directions are met exactly by forward substitution, the one group
  overflowing the directions left in least squares (a small Householder QR), ``x = Q y``;
  rows after that group are determined and never enter the decomposition.
* ``Q = H_0 ... H_{K-1} G_1 ... G_g``: Householder reflections of a full factorization
  (written out here instead of LAPACK ``dgeqrf``) followed by the Givens rotations of the
  updates since. Adding one held row to the working set inserts a row in ``L`` (its
  coordinates ``Q^T s``, then rotations that restore the trapezoidal shape); dropping one
  removes a row (rotations that remove the bulge it leaves): ``O(n M)`` per change of the
  active set instead of the ``O(n^2 M)`` of a new factorization, which is done again only
  after ``8 n`` rotations have accumulated.

KKT verification (``_verify``) of a candidate at which every inequality row holds: for
each stage (each level with equality rows, then the minimal-norm stage) the gradient of the
stage objective (``A_k^T (A_k x - b_k)``, then ``x``) is expanded on the leading stacked rows
(those of the levels above, at most the first ``min(n, M)``, which are independent): the
coefficients of held rows must have the sign of an active inequality. Once a stage's rows
span every direction and every held row above it has a multiplier of strict sign, the
optimal set is the single point ``x`` and the stages below cannot move it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

__all__ = ["DONE", "NOT_THIS_PATH", "apply_reflector", "stacked_active_set", "warm_up"]

#: Status of :func:`stacked_active_set` when solved and KKT-verified.
DONE = 1
#: Status of :func:`stacked_active_set` when the conditions of the stacked path do not hold
#: (dependent rows, a level left with a non-zero slack, no feasible start, iteration limit).
NOT_THIS_PATH = 0

# result of _verify besides a position in the working set
_VERIFIED = -1
_UNVERIFIABLE = -2

# entries of the integer state of the decomposition (array `ist`)
_M = 0  # stacked rows
_VALID = 1  # rows [0, VALID) of L are up to date (the others are computed when needed)
_K0 = 2  # Householder reflections
_NG = 3  # Givens rotations since
_NORM2 = 0  # entry of the float state (array `fst`): squared Frobenius norm of the stack


# ------------------------------------------------------------------------ dense kernels
@numba.njit(cache=True, inline="always")
def apply_reflector(
    S: FloatArray, V: FloatArray, vrow: int, col: int, r0: int, M: int, n: int, tau: float
) -> None:
    """Rows ``r0 .. M - 1`` of ``S`` times the Householder reflection ``I - tau v v^T`` with
    ``v = (0, ..., 0, 1, V[vrow, col + 1:])`` (its 1 at ``col``, LAPACK's convention), in place.
    Four rows at a time: independent sums (the same result, more instruction-level
    parallelism). ``V`` may be ``S`` itself (the vector in a row before ``r0``)."""
    r = r0
    while r + 3 < M:
        w0 = S[r, col]
        w1 = S[r + 1, col]
        w2 = S[r + 2, col]
        w3 = S[r + 3, col]
        for i in range(col + 1, n):
            v = V[vrow, i]
            w0 += v * S[r, i]
            w1 += v * S[r + 1, i]
            w2 += v * S[r + 2, i]
            w3 += v * S[r + 3, i]
        w0 *= tau
        w1 *= tau
        w2 *= tau
        w3 *= tau
        S[r, col] -= w0
        S[r + 1, col] -= w1
        S[r + 2, col] -= w2
        S[r + 3, col] -= w3
        for i in range(col + 1, n):
            v = V[vrow, i]
            S[r, i] -= w0 * v
            S[r + 1, i] -= w1 * v
            S[r + 2, i] -= w2 * v
            S[r + 3, i] -= w3 * v
        r += 4
    while r < M:
        w = S[r, col]
        for i in range(col + 1, n):
            w += V[vrow, i] * S[r, i]
        w *= tau
        S[r, col] -= w
        for i in range(col + 1, n):
            S[r, i] -= w * V[vrow, i]
        r += 1


@numba.njit(cache=True)
def _factor(S: FloatArray, M: int, n: int, tol2: float, tau: FloatArray) -> bool:
    """Householder QR of ``S[:M]^T`` in place: row ``j`` keeps ``L[j, :j+1]`` in its first
    ``j + 1`` entries and the tail of the ``j``-th Householder vector after them; ``False``
    when one of the first ``min(n, M)`` rows is dependent on the rows before it (its
    component orthogonal to them has squared norm ``<= tol2``).

    (Plain 2-D indexing throughout the kernels: a slice would be a new array whose
    reference count costs two atomic operations, more than the arithmetic of a row here.)"""
    K = min(n, M)
    for j in range(K):
        alpha = S[j, j]
        xnorm2 = 0.0
        for i in range(j + 1, n):
            xnorm2 += S[j, i] * S[j, i]
        if xnorm2 == 0.0:
            tau[j] = 0.0
            beta = alpha
        else:
            beta = -math.copysign(math.sqrt(alpha * alpha + xnorm2), alpha)
            tau[j] = (beta - alpha) / beta
            scale = 1.0 / (alpha - beta)
            for i in range(j + 1, n):
                S[j, i] *= scale
            S[j, j] = beta
        if beta * beta <= tol2:
            return False
        tj = tau[j]
        if tj != 0.0:
            apply_reflector(S, S, j, j, j + 1, M, n, tj)
    return True


@numba.njit(cache=True, inline="always")
def _reflect(S: FloatArray, tau: FloatArray, j: int, n: int, v: FloatArray) -> None:
    """``v <- H_j v``, in place."""
    tj = tau[j]
    if tj != 0.0:
        w = v[j]
        w2 = 0.0
        i = j + 1
        while i + 1 < n:  # two independent sums
            w += S[j, i] * v[i]
            w2 += S[j, i + 1] * v[i + 1]
            i += 2
        if i < n:
            w += S[j, i] * v[i]
        w = (w + w2) * tj
        v[j] -= w
        for i in range(j + 1, n):
            v[i] -= w * S[j, i]


@numba.njit(cache=True)
def _qt(
    S: FloatArray,
    tau: FloatArray,
    ist: IntArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    v: FloatArray,
) -> None:
    """``v <- Q^T v``: the Householder reflections, then the Givens rotations, in order."""
    n = v.shape[0]
    for j in range(ist[_K0]):
        _reflect(S, tau, j, n, v)
    for k in range(ist[_NG]):
        i = gi[k]
        a = v[i]
        b = v[i + 1]
        v[i] = gc[k] * a + gs[k] * b
        v[i + 1] = gc[k] * b - gs[k] * a


@numba.njit(cache=True)
def _q(
    S: FloatArray,
    tau: FloatArray,
    ist: IntArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    v: FloatArray,
) -> None:
    """``v <- Q v``: the Givens rotations inverted in reverse order, then the reflections."""
    n = v.shape[0]
    for k in range(ist[_NG] - 1, -1, -1):
        i = gi[k]
        a = v[i]
        b = v[i + 1]
        v[i] = gc[k] * a - gs[k] * b
        v[i + 1] = gs[k] * a + gc[k] * b
    for j in range(ist[_K0] - 1, -1, -1):
        _reflect(S, tau, j, n, v)


@numba.njit(cache=True, inline="always")
def _rotate(
    Lm: FloatArray, c: int, gi: IntArray, gc: FloatArray, gs: FloatArray, k0: int, k1: int
) -> None:
    """Rotations ``k0 .. k1 - 1`` applied to row ``c`` of ``L``, in order."""
    for k in range(k0, k1):
        i = gi[k]
        a = Lm[c, i]
        b = Lm[c, i + 1]
        Lm[c, i] = gc[k] * a + gs[k] * b
        Lm[c, i + 1] = gc[k] * b - gs[k] * a


@numba.njit(cache=True)
def _rotate_rows(
    Lm: FloatArray,
    first: int,
    last: int,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    k0: int,
    k1: int,
) -> None:
    """Rotations ``k0 .. k1 - 1`` applied to the rows ``first .. last - 1`` of ``L``, four
    rows at a time (independent chains; rotations of zero entries leave zeros)."""
    c = first
    while c + 3 < last:
        for k in range(k0, k1):
            i = gi[k]
            cs = gc[k]
            sn = gs[k]
            a0 = Lm[c, i]
            b0 = Lm[c, i + 1]
            a1 = Lm[c + 1, i]
            b1 = Lm[c + 1, i + 1]
            a2 = Lm[c + 2, i]
            b2 = Lm[c + 2, i + 1]
            a3 = Lm[c + 3, i]
            b3 = Lm[c + 3, i + 1]
            Lm[c, i] = cs * a0 + sn * b0
            Lm[c, i + 1] = cs * b0 - sn * a0
            Lm[c + 1, i] = cs * a1 + sn * b1
            Lm[c + 1, i + 1] = cs * b1 - sn * a1
            Lm[c + 2, i] = cs * a2 + sn * b2
            Lm[c + 2, i + 1] = cs * b2 - sn * a2
            Lm[c + 3, i] = cs * a3 + sn * b3
            Lm[c + 3, i + 1] = cs * b3 - sn * a3
        c += 4
    while c < last:
        _rotate(Lm, c, gi, gc, gs, k0, k1)
        c += 1


@numba.njit(cache=True, inline="always")
def _givens(
    v: FloatArray, i: int, ist: IntArray, gi: IntArray, gc: FloatArray, gs: FloatArray
) -> bool:
    """Rotate coordinates ``(i, i + 1)`` of ``v`` so that ``v[i + 1] = 0``, and record the
    rotation (``False``: no room left for it)."""
    b = v[i + 1]
    if b == 0.0:
        return True
    k = ist[_NG]
    if k == gi.shape[0]:
        return False
    a = v[i]
    r = math.sqrt(a * a + b * b)
    if not 0.0 < r < math.inf:  # under/overflow of the squares
        r = math.hypot(a, b)
    gi[k] = i
    gc[k] = a / r
    gs[k] = b / r
    v[i] = r
    v[i + 1] = 0.0
    ist[_NG] = k + 1
    return True


@numba.njit(cache=True, inline="always")
def _givens_row(
    Lm: FloatArray, c: int, i: int, ist: IntArray, gi: IntArray, gc: FloatArray, gs: FloatArray
) -> bool:
    """``_givens`` on row ``c`` of ``L``."""
    b = Lm[c, i + 1]
    if b == 0.0:
        return True
    k = ist[_NG]
    if k == gi.shape[0]:
        return False
    a = Lm[c, i]
    r = math.sqrt(a * a + b * b)
    if not 0.0 < r < math.inf:
        r = math.hypot(a, b)
    gi[k] = i
    gc[k] = a / r
    gs[k] = b / r
    Lm[c, i] = r
    Lm[c, i + 1] = 0.0
    ist[_NG] = k + 1
    return True


@numba.njit(cache=True)
def _forward(Lm: FloatArray, t: FloatArray, rows: int, y: FloatArray) -> None:
    """``y[:rows]`` from ``L[:rows, :rows] y = t[:rows]`` (forward substitution)."""
    for i in range(rows):
        acc = t[i]
        acc2 = 0.0
        j = 0
        while j + 1 < i:  # two independent sums
            acc -= Lm[i, j] * y[j]
            acc2 += Lm[i, j + 1] * y[j + 1]
            j += 2
        if j < i:
            acc -= Lm[i, j] * y[j]
        y[i] = (acc - acc2) / Lm[i, i]


@numba.njit(cache=True)
def _lstsq_lower(Lm: FloatArray, t: FloatArray, y: FloatArray, start: int, end: int) -> None:
    """``y[start:n]`` = least-squares solution of the overflowing group ``[start, end)``:
    ``B z = t[start:end] - L[start:end, :start] y[:start]`` with ``B = L[start:end, start:n]``
    (lower trapezoidal, full column rank), by a Householder QR of ``B``."""
    n = y.shape[0]
    d = n - start
    mg = end - start
    Bt = np.zeros((d, mg))  # column c of B, contiguous
    rhs = np.empty(mg)
    for r in range(mg):
        row = start + r
        acc = t[row]
        for j in range(start):
            acc -= Lm[row, j] * y[j]
        rhs[r] = acc
        for c in range(min(r + 1, d)):
            Bt[c, r] = Lm[row, start + c]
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
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for i in range(n):
            v = x[i]
            a0 += C[r, i] * v
            a1 += C[r + 1, i] * v
            a2 += C[r + 2, i] * v
            a3 += C[r + 3, i] * v
        out[r] = a0
        out[r + 1] = a1
        out[r + 2] = a2
        out[r + 3] = a3
        r += 4
    while r < P:
        acc = 0.0
        for i in range(n):
            acc += C[r, i] * x[i]
        out[r] = acc
        r += 1


# ------------------------------------------------------------ the stacked decomposition
@numba.njit(cache=True, inline="always")
def _load(A: FloatArray, C: FloatArray, src: int, v: FloatArray) -> None:
    """``v`` = stacked row ``src``: row ``src`` of ``A``, or row ``src - mA`` of ``C``."""
    mA = A.shape[0]
    if src < mA:
        for i in range(v.shape[0]):
            v[i] = A[src, i]
    else:
        for i in range(v.shape[0]):
            v[i] = C[src - mA, i]


@numba.njit(cache=True)
def _full(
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
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    t: FloatArray,
    src: IntArray,
    w_pos: IntArray,
    lv_start: IntArray,
    lv_end: IntArray,
    lv_hend: IntArray,
    ist: IntArray,
    fst: FloatArray,
) -> bool:
    """Stack and factorize anew with the rows ``w_rows[:nw]`` held at their bounds (``w_up``:
    upper), each after the equality rows of its level. Sets the stacked sources ``src`` and
    targets ``t``, the stacked position of each held row (``w_pos``) and of each level's
    equality rows (``lv_start``, ``lv_end``) and held rows (``lv_end``, ``lv_hend``), ``L`` and
    the state; ``False`` when the rows are dependent."""
    n = A.shape[1]
    mA = A.shape[0]
    L = a_off.shape[0] - 1
    pos = 0
    norm2 = 0.0
    # the group that overflows the n directions ends at `overflow_end`: rows after it are
    # determined and take no part in the decomposition (they are not copied)
    overflow_end = -1
    for k in range(L):
        lv_start[k] = pos
        for r in range(a_off[k], a_off[k + 1]):
            norm2 += a_rn2[r]
            if overflow_end < 0:
                for i in range(n):
                    S[pos, i] = A[r, i]
            src[pos] = r
            t[pos] = b[r]
            pos += 1
        lv_end[k] = pos
        if pos > lv_start[k] and overflow_end < 0 and pos >= n:
            overflow_end = pos
        for j in range(nw):
            r = w_rows[j]
            if c_off[k] <= r < c_off[k + 1]:
                norm2 += c_rn2[r]
                if overflow_end < 0:
                    for i in range(n):
                        S[pos, i] = C[r, i]
                src[pos] = mA + r
                t[pos] = up[r] if w_up[j] else lo[r]
                w_pos[j] = pos
                pos += 1
        lv_hend[k] = pos
        if pos > lv_end[k] and overflow_end < 0 and pos >= n:
            overflow_end = pos
    M = pos
    Mf = M if n >= M else overflow_end
    ist[_M] = M
    ist[_VALID] = 0
    ist[_K0] = 0
    ist[_NG] = 0
    fst[_NORM2] = norm2
    if M == 0:
        return True
    if not _factor(S, Mf, n, rank_tol * rank_tol * norm2, tau):
        return False
    for c in range(Mf):
        last = min(c + 1, n)
        for i in range(last):
            Lm[c, i] = S[c, i]
        for i in range(last, n):
            Lm[c, i] = 0.0
    ist[_VALID] = Mf
    ist[_K0] = min(n, Mf)
    return True


@numba.njit(cache=True)
def _rank_ok(Lm: FloatArray, first: int, last: int, tol2: float) -> bool:
    """Whether the diagonal entries ``first .. last - 1`` of ``L`` are above tolerance."""
    ok = True
    for j in range(first, last):
        if Lm[j, j] * Lm[j, j] <= tol2:
            ok = False
            break
    return ok


@numba.njit(cache=True)
def _make_valid(
    A: FloatArray,
    C: FloatArray,
    upto: int,
    rank_tol: float,
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    src: IntArray,
    ist: IntArray,
    fst: FloatArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    tmp: FloatArray,
) -> bool:
    """Compute the rows ``[VALID, upto)`` of ``L`` (each appended after the valid ones:
    its coordinates, then rotations that zero them after its position)."""
    n = A.shape[1]
    tol2 = rank_tol * rank_tol * fst[_NORM2]
    while ist[_VALID] < upto:
        c = ist[_VALID]
        _load(A, C, src[c], tmp)
        _qt(S, tau, ist, gi, gc, gs, tmp)
        if c < n:
            for i in range(n - 2, c - 1, -1):
                if not _givens(tmp, i, ist, gi, gc, gs):
                    return False
            if tmp[c] * tmp[c] <= tol2:
                return False
        for i in range(n):
            Lm[c, i] = tmp[i]
        ist[_VALID] = c + 1
    return True


@numba.njit(cache=True)
def _insert(
    A: FloatArray,
    C: FloatArray,
    q: int,
    src_q: int,
    t_q: float,
    rn2: float,
    rank_tol: float,
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    t: FloatArray,
    src: IntArray,
    ist: IntArray,
    fst: FloatArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    tmp: FloatArray,
) -> bool:
    """Insert stacked row ``src_q`` (target ``t_q``, squared norm ``rn2``) at position
    ``q``; ``False`` when it is dependent on the rows before it (or no room is left for the
    rotations)."""
    n = A.shape[1]
    M = ist[_M]
    Mv = ist[_VALID]
    for c in range(M - 1, q - 1, -1):
        src[c + 1] = src[c]
        t[c + 1] = t[c]
    src[q] = src_q
    t[q] = t_q
    ist[_M] = M + 1
    fst[_NORM2] += rn2
    if q >= Mv:
        return True  # beyond the rows in use
    for c in range(Mv - 1, q - 1, -1):
        for i in range(n):
            Lm[c + 1, i] = Lm[c, i]
    _load(A, C, src_q, tmp)
    _qt(S, tau, ist, gi, gc, gs, tmp)
    k0 = ist[_NG]
    for i in range(n - 2, q - 1, -1):  # zero coordinates q+1 .. n-1 of the new row
        if not _givens(tmp, i, ist, gi, gc, gs):
            return False
    for i in range(n):
        Lm[q, i] = tmp[i]
    # the rows after it, one coordinate longer each (the diagonal they gain)
    _rotate_rows(Lm, q + 1, Mv + 1, gi, gc, gs, k0, ist[_NG])
    ist[_VALID] = Mv + 1
    return _rank_ok(Lm, q, min(n, Mv + 1), rank_tol * rank_tol * fst[_NORM2])


@numba.njit(cache=True)
def _remove(
    A: FloatArray,
    q: int,
    rn2: float,
    rank_tol: float,
    Lm: FloatArray,
    t: FloatArray,
    src: IntArray,
    ist: IntArray,
    fst: FloatArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
) -> bool:
    """Remove the stacked row at position ``q`` (squared norm ``rn2``); ``False`` when no
    room is left for the rotations (or rounding made a row dependent)."""
    n = A.shape[1]
    M = ist[_M]
    Mv = ist[_VALID]
    for c in range(q, M - 1):
        src[c] = src[c + 1]
        t[c] = t[c + 1]
    ist[_M] = M - 1
    fst[_NORM2] -= rn2
    if q >= Mv:
        return True
    for c in range(q, Mv - 1):
        for i in range(n):
            Lm[c, i] = Lm[c + 1, i]
    Mv -= 1
    k0 = ist[_NG]
    tri = min(Mv, n - 1)
    for c in range(q, tri):  # each row has one coordinate too many: rotate it away
        _rotate(Lm, c, gi, gc, gs, k0, ist[_NG])
        if not _givens_row(Lm, c, c, ist, gi, gc, gs):
            return False
    _rotate_rows(Lm, max(q, tri), Mv, gi, gc, gs, k0, ist[_NG])
    ist[_VALID] = Mv
    return _rank_ok(Lm, q, min(n, Mv), rank_tol * rank_tol * fst[_NORM2])


@numba.njit(cache=True)
def _solve(
    A: FloatArray,
    C: FloatArray,
    lo: FloatArray,
    up: FloatArray,
    w_rows: IntArray,
    w_up: BoolArray,
    nw: int,
    w_pos: IntArray,
    lv_start: IntArray,
    lv_end: IntArray,
    lv_hend: IntArray,
    rank_tol: float,
    feas_tol: float,
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    t: FloatArray,
    src: IntArray,
    ist: IntArray,
    fst: FloatArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    tmp: FloatArray,
    x: FloatArray,
) -> tuple[bool, int]:
    """The lexicographic solution ``x`` of the current stack: ``(ok, exact)``, the rows
    ``[0, exact)`` being met exactly; not ok: a non-finite solution, or held rows beyond the
    exactly-met part that are not at their bound (or a row made dependent)."""
    n = A.shape[1]
    M = ist[_M]
    for i in range(n):
        x[i] = 0.0
    if M == 0:
        return True, 0
    # the group that overflows the n directions
    start = 0
    end = -1
    for k in range(lv_start.shape[0]):
        for g_end, g_start in ((lv_end[k], lv_start[k]), (lv_hend[k], lv_end[k])):
            if g_end > g_start and end < 0:
                if g_end >= n:
                    end = g_end
                else:
                    start = g_end
    upto = M if n >= M else end
    if not _make_valid(A, C, upto, rank_tol, S, tau, Lm, src, ist, fst, gi, gc, gs, tmp):
        return False, 0
    if n >= M or end == n:
        exact = min(n, M)
        _forward(Lm, t, exact, x)
    else:
        exact = start
        _forward(Lm, t, exact, x)
        _lstsq_lower(Lm, t, x, start, end)
    _q(S, tau, ist, gi, gc, gs, x)
    for i in range(n):
        if not math.isfinite(x[i]):
            return False, exact
    for j in range(nw):
        if w_pos[j] >= exact:
            r = w_rows[j]
            acc = 0.0
            for i in range(n):
                acc += C[r, i] * x[i]
            bound = up[r] if w_up[j] else lo[r]
            if abs(acc - bound) > feas_tol:
                return False, exact
    return True, exact


# ------------------------------------------------------------------- KKT verification
@numba.njit(cache=True)
def _check_stage(
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    ist: IntArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    g: FloatArray,
    p: int,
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
    n = g.shape[0]
    gnorm2 = 0.0
    for i in range(n):
        gnorm2 += g[i] * g[i]
    scale = max(math.sqrt(gnorm2), 1.0)
    _qt(S, tau, ist, gi, gc, gs, g)
    for j in range(p - 1, -1, -1):  # R[:p, :p] c = (Q^T g)[:p] with R = L^T
        cj = g[j] / Lm[j, j]
        c[j] = cj
        for i in range(j):
            g[i] -= cj * Lm[j, i]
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
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    ist: IntArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    g: FloatArray,
    c: FloatArray,
) -> int:
    """KKT verification of the solved working set (see the module docstring): ``-1``
    verified, ``-2`` not verifiable here (multipliers not unique), else the position in the
    working set of the held row to drop (its multiplier has the most wrong sign)."""
    if nw == 0:
        return _VERIFIED
    n = A.shape[1]
    M = ist[_M]
    K = min(n, M)
    for k in range(a_off.shape[0] - 1):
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
                S, tau, Lm, ist, gi, gc, gs, g, p, w_rows, w_up, nw, w_pos, free, c_rn,
                mu_tol, c,
            )  # fmt: skip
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
    worst, _ = _check_stage(
        S, tau, Lm, ist, gi, gc, gs, g, K, w_rows, w_up, nw, w_pos, free, c_rn, mu_tol, c
    )
    if worst >= 0:
        return worst if n >= M else _UNVERIFIABLE
    return _VERIFIED


# --------------------------------------------------------------------------- the search
@numba.njit(cache=True, inline="always")
def _copy(src: FloatArray, dst: FloatArray) -> None:
    """``dst[:] = src``."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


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
def _refactor_and_solve(
    ok: bool,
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
    w_pos: IntArray,
    a_rn2: FloatArray,
    c_rn2: FloatArray,
    rank_tol: float,
    feas_tol: float,
    S: FloatArray,
    tau: FloatArray,
    Lm: FloatArray,
    t: FloatArray,
    src: IntArray,
    lv_start: IntArray,
    lv_end: IntArray,
    lv_hend: IntArray,
    ist: IntArray,
    fst: FloatArray,
    gi: IntArray,
    gc: FloatArray,
    gs: FloatArray,
    tmp: FloatArray,
    xw: FloatArray,
) -> tuple[bool, int]:
    """After a change of the working set whose update gave ``ok``: a full factorization of
    the stack when the update failed, then ``_solve``; ``(ok, exact)``."""
    if not ok:
        ok = _full(
            A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, a_rn2, c_rn2, rank_tol, S, tau,
            Lm, t, src, w_pos, lv_start, lv_end, lv_hend, ist, fst,
        )  # fmt: skip
    if not ok:
        return False, 0
    return _solve(
        A, C, lo, up, w_rows, w_up, nw, w_pos, lv_start, lv_end, lv_hend, rank_tol, feas_tol,
        S, tau, Lm, t, src, ist, fst, gi, gc, gs, tmp, xw,
    )  # fmt: skip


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
        a_off: Level ``k`` owns the rows ``a_off[k]:a_off[k + 1]`` of ``A``, shape
            ``(L + 1,)``.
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
        max_iter: Maximum number of stacked solves in the primal active set.
        rank_tol: Relative tolerance under which a stacked row counts as dependent.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on the sign of multipliers.

    Returns:
        ``(status, x, held rows, held at upper?, stacked solves)``; ``status`` is
        :data:`DONE` or :data:`NOT_THIS_PATH` (then the other fields are meaningless).
    """
    n = A.shape[1]
    mA = A.shape[0]
    P = C.shape[0]
    L = a_off.shape[0] - 1
    Mmax = max(mA + P, 1)
    g_max = 8 * n  # rotations after which the next change of the active set refactorizes
    S = np.empty((Mmax, n))
    Lm = np.empty((Mmax + 1, n))
    t = np.empty(Mmax + 1)
    src = np.empty(Mmax + 1, dtype=np.int64)
    tau = np.zeros(n)
    gi = np.empty(g_max + 3 * n, dtype=np.int64)
    gc = np.empty(g_max + 3 * n)
    gs = np.empty(g_max + 3 * n)
    ist = np.zeros(4, dtype=np.int64)
    fst = np.zeros(1)
    x = np.zeros(n)
    xw = np.zeros(n)
    x_free = np.zeros(n)
    step = np.zeros(n)
    g = np.zeros(n)
    c = np.zeros(n)
    tmp = np.zeros(n)
    cx = np.zeros(P)
    dc = np.zeros(P)
    w_rows = np.empty(P, dtype=np.int64)
    w_up = np.zeros(P, dtype=np.bool_)
    w_pos = np.zeros(P, dtype=np.int64)
    held = np.zeros(P, dtype=np.bool_)
    level_of = np.zeros(P, dtype=np.int64)
    lv_start = np.zeros(L, dtype=np.int64)
    lv_end = np.zeros(L, dtype=np.int64)
    lv_hend = np.zeros(L, dtype=np.int64)
    free = np.zeros(P, dtype=np.bool_)
    c_rn = np.zeros(P)
    c_rn2 = np.zeros(P)
    _row_norms2(C, c_rn2)
    for k in range(L):
        for r in range(c_off[k], c_off[k + 1]):
            level_of[r] = k
    for r in range(P):
        free[r] = lo[r] == up[r]
        c_rn[r] = math.sqrt(c_rn2[r])
    a_rn2 = np.zeros(mA)
    _row_norms2(A, a_rn2)
    nw = w_rows0.shape[0]
    for j in range(nw):
        w_rows[j] = w_rows0[j]
        w_up[j] = w_up0[j]
        held[w_rows0[j]] = True
    iterations = 0
    exact = 0
    have_free = False  # x_free holds the solution with no held row
    factored_free = False  # the decomposition is that of no held row
    # 1. the first working set, plus the rows violated at its solution (n_aug rounds)
    drop = -1
    for aug in range(n_aug + 1):
        iterations += 1
        ok = _full(
            A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, a_rn2, c_rn2, rank_tol,
            S, tau, Lm, t, src, w_pos, lv_start, lv_end, lv_hend, ist, fst,
        )  # fmt: skip
        if ok:
            ok, exact = _solve(
                A, C, lo, up, w_rows, w_up, nw, w_pos, lv_start, lv_end, lv_hend, rank_tol,
                feas_tol, S, tau, Lm, t, src, ist, fst, gi, gc, gs, tmp, xw,
            )  # fmt: skip
        factored_free = ok and nw == 0
        if not ok:
            break
        if nw == 0:
            _copy(xw, x_free)
            have_free = True
        if _feasible(C, lo, up, xw, held, feas_tol, cx):
            j = _verify(
                A, b, a_off, xw, exact, w_rows, w_up, nw, w_pos, lv_start, lv_end, free,
                c_rn, feas_tol, mu_tol, S, tau, Lm, ist, gi, gc, gs, g, c,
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
    # set if it was feasible, else x = 0 or x_prev with no held row
    if drop >= 0:
        _copy(xw, x)
    else:
        for j in range(nw):
            held[w_rows[j]] = False
        nw = 0
        for i in range(n):
            x[i] = 0.0
        if not _feasible(C, lo, up, x, held, feas_tol, cx):
            if not has_prev or not _feasible(C, lo, up, x_prev, held, feas_tol, cx):
                return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
            _copy(x_prev, x)
        ok = factored_free or _full(
            A, b, a_off, C, lo, up, c_off, w_rows, w_up, 0, a_rn2, c_rn2, rank_tol,
            S, tau, Lm, t, src, w_pos, lv_start, lv_end, lv_hend, ist, fst,
        )  # fmt: skip
        if ok and have_free:
            _copy(x_free, xw)
        elif ok:
            iterations += 1
            ok, exact = _solve(
                A, C, lo, up, w_rows, w_up, nw, w_pos, lv_start, lv_end, lv_hend, rank_tol,
                feas_tol, S, tau, Lm, t, src, ist, fst, gi, gc, gs, tmp, xw,
            )  # fmt: skip
        if not ok:
            return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
    _cx(C, x, cx)
    for _ in range(max_iter):
        if drop >= 0:  # drop a held row: remove it from the stack, solve again
            r = w_rows[drop]
            q = w_pos[drop]
            k = level_of[r]
            held[r] = False
            for j in range(drop, nw - 1):
                w_rows[j] = w_rows[j + 1]
                w_up[j] = w_up[j + 1]
                w_pos[j] = w_pos[j + 1]
            nw -= 1
            drop = -1
            for j in range(nw):
                if w_pos[j] > q:
                    w_pos[j] -= 1
            lv_hend[k] -= 1
            for k2 in range(k + 1, L):
                lv_start[k2] -= 1
                lv_end[k2] -= 1
                lv_hend[k2] -= 1
            ok = ist[_NG] <= g_max and _remove(
                A, q, c_rn2[r], rank_tol, Lm, t, src, ist, fst, gi, gc, gs
            )
            # the update failed (rotations exhausted, rounding, a dependent row): factorize
            # the stack anew to know; then the solution of the new stack
            iterations += 1
            ok, exact = _refactor_and_solve(
                ok, A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, w_pos, a_rn2, c_rn2,
                rank_tol, feas_tol, S, tau, Lm, t, src, lv_start, lv_end, lv_hend, ist, fst,
                gi, gc, gs, tmp, xw,
            )  # fmt: skip
            if not ok:
                return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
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
        if block >= 0:  # add the blocking row after its level's held rows, solve again
            alpha = max(best, 0.0)
            for i in range(n):
                x[i] += alpha * step[i]
            _cx(C, x, cx)
            k = level_of[block]
            q = lv_hend[k]
            for j in range(nw):
                if w_pos[j] >= q:
                    w_pos[j] += 1
            w_rows[nw] = block
            w_up[nw] = at_up
            w_pos[nw] = q
            held[block] = True
            nw += 1
            lv_hend[k] += 1
            for k2 in range(k + 1, L):
                lv_start[k2] += 1
                lv_end[k2] += 1
                lv_hend[k2] += 1
            bound = up[block] if at_up else lo[block]
            ok = ist[_NG] <= g_max and _insert(
                A, C, q, mA + block, bound, c_rn2[block], rank_tol, S, tau, Lm, t, src, ist,
                fst, gi, gc, gs, tmp,
            )  # fmt: skip
            # the update failed (rotations exhausted, rounding, a dependent row): factorize
            # the stack anew to know; then the solution of the new stack
            iterations += 1
            ok, exact = _refactor_and_solve(
                ok, A, b, a_off, C, lo, up, c_off, w_rows, w_up, nw, w_pos, a_rn2, c_rn2,
                rank_tol, feas_tol, S, tau, Lm, t, src, lv_start, lv_end, lv_hend, ist, fst,
                gi, gc, gs, tmp, xw,
            )  # fmt: skip
            if not ok:
                return NOT_THIS_PATH, x, w_rows[:0].copy(), w_up[:0].copy(), iterations
            continue
        _copy(xw, x)
        _cx(C, x, cx)
        j = _verify(
            A, b, a_off, xw, exact, w_rows, w_up, nw, w_pos, lv_start, lv_end, free, c_rn,
            feas_tol, mu_tol, S, tau, Lm, ist, gi, gc, gs, g, c,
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
