"""Dense linear algebra of the hierarchy: rank-revealing SVDs, damped least squares and the
equality-constrained least-squares problem (EQP) solved by the null-space method.

Everything here works on small dense matrices (tens of rows and columns) and calls LAPACK
directly through :mod:`scipy.linalg.lapack`, which costs a few microseconds per call where the
:mod:`numpy.linalg` wrappers cost ten or more: at the sizes of a control tick the Python-level
overhead, not the flops, is what is paid.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

FloatArray = NDArray[np.float64]

__all__ = ["EqpSolution", "Svd", "damped_lstsq", "null_basis", "rank_of", "solve_eqp", "svd"]

_gesdd = lapack.dgesdd


class Svd(NamedTuple):
    """Full singular value decomposition ``M = U diag(s) Vt`` of an ``(m, d)`` matrix.

    Attributes:
        U: Left singular vectors, shape ``(m, m)``.
        s: Singular values in decreasing order, shape ``(min(m, d),)``.
        Vt: Right singular vectors as rows, shape ``(d, d)``; rows ``rank:`` span the null
            space of ``M``.
        rank: Number of singular values above the tolerance given to :func:`svd`.
    """

    U: FloatArray
    s: FloatArray
    Vt: FloatArray
    rank: int


def rank_of(s: FloatArray, tol: float) -> int:
    """Number of singular values ``s`` (decreasing) strictly above ``tol``."""
    if s.shape[0] == 0 or s[0] <= tol:
        return 0
    return int(np.count_nonzero(s > tol))


def svd(M: FloatArray, tol: float) -> Svd:
    """Full SVD of ``M`` (shape ``(m, d)``) with its numerical rank at absolute tolerance
    ``tol`` (singular values ``<= tol`` count as zero).

    Empty matrices are handled (rank 0, ``Vt`` the identity).
    """
    m, d = M.shape
    if m == 0 or d == 0:
        return Svd(np.eye(m), np.zeros(0), np.eye(d), 0)
    U, s, Vt, info = _gesdd(M)
    if info != 0:  # pragma: no cover - LAPACK convergence failure, essentially never seen
        U, s, Vt = np.linalg.svd(M)
    return Svd(U, s, Vt, rank_of(s, tol))


def damped_lstsq(f: Svd, rhs: FloatArray, damping2: float) -> FloatArray:
    """Minimal-norm (damped) least-squares solution of ``M z = rhs`` from the SVD of ``M``.

    Returns ``z = V_r diag(s_r / (s_r^2 + damping2)) U_r^T rhs`` over the ``rank`` leading
    singular triplets: with ``damping2 = 0`` this is ``pinv(M) rhs`` truncated at the rank
    tolerance; with ``damping2 = lambda^2 > 0`` it is the Levenberg–Marquardt (damped least
    squares) step ``argmin ||M z - rhs||^2 + lambda^2 ||z||^2`` restricted to the row space.
    Shape ``(d,)``.
    """
    r = f.rank
    if r == 0:
        return np.zeros(f.Vt.shape[0])
    s = f.s[:r]
    coef = f.U[:, :r].T @ rhs
    coef *= (s / (s * s + damping2)) if damping2 else (1.0 / s)
    return f.Vt[:r].T @ coef


def null_basis(f: Svd) -> FloatArray:
    """Orthonormal basis of the null space of ``M`` from its SVD, shape ``(d, d - rank)``."""
    return f.Vt[f.rank :].T


class EqpSolution(NamedTuple):
    """Solution of the equality-constrained least-squares problem of :func:`solve_eqp`.

    Attributes:
        z: Minimiser, shape ``(d,)``.
        mu: Multipliers of the constraint rows, shape ``(w,)``, with the convention
            ``grad f(z) + G^T mu = 0`` (``mu >= 0`` on a row held at its upper bound,
            ``<= 0`` on a row held at its lower bound).

    ``G z = h`` holds only if the rows are compatible (else ``z`` meets them in the
    least-squares sense): callers check it.
    """

    z: FloatArray
    mu: FloatArray


def solve_eqp(
    K: FloatArray,
    t: FloatArray,
    damping2: float,
    G: FloatArray,
    h: FloatArray,
    tol_K: float,
    tol_G: float,
) -> EqpSolution:
    """Solve ``min_z 1/2 ||K z - t||^2 + 1/2 damping2 ||z||^2  s.t.  G z = h`` (null-space
    method).

    With ``G = U S Vt`` (SVD, rank ``r``): ``z = z_p + N y`` where ``z_p = pinv(G) h`` and
    ``N = V[:, r:]`` spans ``null(G)``; ``y`` is the minimal-norm (damped) least-squares
    solution of ``(K N) y = t - K z_p``. The multipliers are the minimal-norm solution of
    ``G^T mu = -grad``, ``grad = K^T (K z - t) + damping2 z``.

    Args:
        K: Least-squares rows, shape ``(k, d)``.
        t: Least-squares targets, shape ``(k,)``.
        damping2: Squared damping ``lambda^2 >= 0``.
        G: Rows held as equalities, shape ``(w, d)`` (``w`` may be 0).
        h: Their targets, shape ``(w,)``.
        tol_K: Absolute singular-value tolerance for ``K N``.
        tol_G: Absolute singular-value tolerance for ``G``.
    """
    d = K.shape[1]
    if G.shape[0]:
        fg = svd(G, tol_G)
        r = fg.rank
        z_p = damped_lstsq(fg, h, 0.0)
        N = fg.Vt[r:].T
        KN = K @ N
        rhs = t - K @ z_p
        fk = svd(KN, tol_K)
        z = z_p + N @ damped_lstsq(fk, rhs, damping2)
        grad = K.T @ (K @ z - t)
        if damping2:
            grad += damping2 * z
        mu = -(fg.U[:, :r] @ ((fg.Vt[:r] @ grad) / fg.s[:r])) if r else np.zeros(G.shape[0])
        return EqpSolution(z, mu)
    fk = svd(K, tol_K) if K.shape[0] else Svd(np.eye(0), np.zeros(0), np.eye(d), 0)
    return EqpSolution(damped_lstsq(fk, t, damping2), np.zeros(0))
