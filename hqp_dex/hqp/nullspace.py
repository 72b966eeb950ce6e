"""Equality fast path: the lexicographic least-squares solution of a stack of equality levels
from one orthogonal decomposition of the stacked rows.

For equality-only levels ``A_1 x = b_1`` (highest priority) ... ``A_p x = b_p`` the hierarchy
of section 3.1 has the closed form of the recursive null-space (Siciliano & Slotine 1991,
*A general framework for managing multiple tasks in highly redundant robotic systems*, ICAR)

.. math::

    x_k = x_{k-1} + (A_k P_{k-1})^\\dagger (b_k - A_k x_{k-1}), \\qquad
    P_k = P_{k-1} - (A_k P_{k-1})^\\dagger (A_k P_{k-1}),

with ``x_0 = 0`` and ``P_0 = I``: each task is solved, in the least-squares sense, within the
null space of all the tasks above it, the projector of the augmented Jacobian
``[A_1; ...; A_{k-1}]`` of eq. (17). It is the exact solution of the hierarchy of
:class:`~hqp_dex.hqp.Level` without inequality rows, and its ``x`` has minimal norm.

Instead of ``p`` pseudo-inverses, one Householder QR of the stacked rows,
``[A_1; ...; A_p]^T = Q R`` (rows in priority order, no pivoting), gives everything: with
``L = R^T`` lower trapezoidal and ``y = Q^T x``, the stack reads ``L y = b``; row ``i`` only
involves ``y_0 .. y_i``, so that the rows of the levels that fit in the ``n`` directions are met
exactly by forward substitution, and the one level that overflows the remaining directions
(if any) is a small full-column-rank least-squares problem on the last ``n - s`` coordinates;
levels after it have no direction left. ``x = Q y``. This is a complete orthogonal
decomposition of the stack, ordered by priority (the "HCOD" of Escande, Mansard & Wieber 2014,
*Hierarchical quadratic programming: fast online humanoid-robot motion generation*, IJRR
33(7)), specialised to the case where no row is dependent on the rows before it; when one is
(``|R_ii|`` below tolerance: rank-deficient or duplicated rows), :func:`solve_stacked` returns
``None`` and the caller uses the level-by-level SVD recursion of :mod:`hqp_dex.hqp.cascade`,
which handles any rank.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]

__all__ = ["StackedFactor", "coefficients", "solve_stacked"]

_geqrf = lapack.dgeqrf
_trtrs = lapack.dtrtrs
_ormqr = lapack.dormqr
_gels = lapack.dgels


class StackedFactor(NamedTuple):
    """Result of :func:`solve_stacked`.

    Attributes:
        x: Lexicographic minimal-norm solution, shape ``(n,)``.
        y: Its coordinates in the basis ``Q``: ``x = Q y``, shape ``(n,)``.
        qr: Householder factor of ``S^T`` as returned by LAPACK ``dgeqrf``, shape ``(n, M)``.
        tau: Householder scalars, shape ``(min(n, M),)``.
        kmax: ``min(n, M)``.
        exact_rows: The leading rows ``[0, exact_rows)`` are met exactly (the groups that fit
            in the free directions); the group after them, if any, is met in the
            least-squares sense and the groups after that one are determined.
    """

    x: FloatArray
    y: FloatArray
    qr: FloatArray
    tau: FloatArray
    kmax: int
    exact_rows: int


def solve_stacked(
    S: FloatArray,
    t: FloatArray,
    ends: Sequence[int],
    row_tol2: FloatArray | float,
) -> StackedFactor | None:
    """Lexicographic least-squares solution of the stacked groups of rows ``S x = t``.

    Args:
        S: Stacked rows, highest priority first, shape ``(M, n)``; a scratch array (it is
            overwritten).
        t: Stacked targets, shape ``(M,)``.
        ends: End row (exclusive) of each priority group, increasing, last one ``M``.
        row_tol2: Squared tolerance, per row (shape ``(M,)``) or one for all rows: a row
            whose component orthogonal to all rows before it has squared norm
            ``<= row_tol2`` counts as dependent.

    Returns:
        The factor and solution, or ``None`` when a row (among the first ``min(n, M)``) is
        dependent on the rows before it (or the solution is not finite).
    """
    rows, n = S.shape
    if rows == 0:
        z = np.zeros(n)
        return StackedFactor(z, z.copy(), np.zeros((n, 0), order="F"), np.zeros(0), 0, 0)
    qr, tau, _, _ = _geqrf(S.T, overwrite_a=1)
    kmax = min(n, rows)
    d = qr.diagonal()[:kmax]
    tol2 = row_tol2 if isinstance(row_tol2, float) else row_tol2[:kmax]
    if (d * d <= tol2).any():
        return None
    y = np.zeros(n)
    if rows <= n:
        y[:rows] = _trtrs(qr, t, trans=1)[0]
        exact_rows = rows
    else:
        start = 0
        for end in ends:
            if end >= n:
                break
            start = end
        if end == n:  # the groups fill the n directions exactly
            y[:] = _trtrs(qr[:, :n], t[:n], trans=1)[0]
            exact_rows = n
        else:
            if start:
                y[:start] = _trtrs(qr[:, :start], t[:start], trans=1)[0]
            # R of the group on the directions left: upper trapezoidal (the entries below its
            # diagonal hold Householder vectors and are masked out); B = R^T is
            # (m_g, n - start) of full column rank
            B = (qr[start:n, start:end] * _upper_mask(n - start, end - start)).T
            rhs = t[start:end] - qr[:start, start:end].T @ y[:start]
            y[start:] = _gels(B, rhs)[1][: n - start]
            exact_rows = start
    x = _ormqr("L", "N", qr[:, :kmax], tau, y[:, None].copy(), max(1, n))[0][:, 0]
    if not np.isfinite(x).all():  # overflow on extreme data: never pass a NaN on
        return None
    return StackedFactor(x, y, qr, tau, kmax, exact_rows)


_MASKS: dict[tuple[int, int], FloatArray] = {}


def _upper_mask(rows: int, cols: int) -> FloatArray:
    """Cached 0/1 mask of the upper-trapezoidal part of a ``(rows, cols)`` block."""
    mask = _MASKS.get((rows, cols))
    if mask is None:
        mask = np.triu(np.ones((rows, cols)))
        if len(_MASKS) < 4096:
            _MASKS[(rows, cols)] = mask
    return mask


def coefficients(f: StackedFactor, V: FloatArray, rows: Sequence[int]) -> list[FloatArray]:
    """Coefficients of vectors on the leading stacked rows.

    For column ``j`` of ``V`` (shape ``(n, L)``), lying in the span of the first
    ``rows[j]`` stacked rows (``rows[j] <= min(n, M)``), returns ``c_j`` (shape
    ``(rows[j],)``) with ``V[:, j] = S[:rows[j]]^T c_j``: ``c_j = R_jj^{-1} (Q^T V[:, j])``
    on the leading block. These are the Lagrange multipliers of the rows above a level (up to
    sign) in the KKT conditions of that level.
    """
    if not len(rows):
        return []
    W = _ormqr("L", "T", f.qr[:, : f.kmax], f.tau, V, max(1, V.shape[1]))[0]
    out = []
    for j, r in enumerate(rows):
        if r == 0:
            out.append(np.zeros(0))
        else:
            out.append(_trtrs(f.qr[:, :r], W[:r, j])[0])
    return out
