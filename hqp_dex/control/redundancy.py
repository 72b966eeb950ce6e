"""Redundancy resolution of the first stage: the complete law of section 4.2.

With the main task of eq. (15) on top, secondary tasks ``h = 1..m`` in priority order and the
overall constraint cost ``C_Sigma`` (eq. 19)::

    q~_dot = J~^+ G^T (v~_od + K_o e~_o)
             + sum_h rho_h N(J^A_h) J_h^+ K_h e_h
             - k_grad N(J^A_{m+1}) grad C_Sigma,

with the augmented Jacobians ``J^A_h = [J~; J_1; ...; J_{h-1}]`` of the tasks above ``h`` that are
in the stack (eq. 17 and its augmented projection method), ``N(J) = I - J^+ J``, the transition
gains ``rho_h`` of section 4.2 and a positive gain ``k_grad``. With every ``rho_h = 1``,
``k_grad = 0`` and no weighting this is eq. (17) exactly as printed; the tests check it against
:func:`hqp_dex.hqp.laws.augmented_projection_law`, written independently.

Weighting. The pseudo-inverse of eq. (15) is weighted, ``J^+ = W^-1 J^T (J W^-1 J^T)^+`` with
``W = diag(w_q, w_eta)``, and so are the projectors here (``N_W(J) = I - J^+ J``, the projection
onto ``null(J)`` nearest in the ``W`` metric). With a large weight on the passive joints, a task
that moves contact points (the equilibrium residuals) keeps its passive-joint motion and the
active joints follow to keep the grasp closed; unweighted, most of it would be projected away.

A task's projected command ``N(J^A_h) J_h^+ K_h e_h`` may be bounded in norm (``Task.max_rate``):
a far goal then moves the joints at a bounded rate, the direction unchanged.

The law applies the projectors to vectors, ``N(J) v = v - J^+ (J v)`` (:func:`project`), by one
Cholesky factorisation of ``J W^-1 J^T`` each: ``O(r^2 n)`` instead of forming the ``n x n``
projector (:func:`null_projector`, kept for callers that need the matrix).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from hqp_dex.hqp.laws import pinv
from hqp_dex.tasks.task import Task, TaskValue

FloatArray = NDArray[np.float64]

__all__ = [
    "StackTerm",
    "complete_law",
    "null_projector",
    "project",
    "task_command",
    "weighted_pinv",
    "weighted_pinv_apply",
]

RANK_TOL = 1e-9

_potrf, _potrs = lapack.dpotrf, lapack.dpotrs


def _gram_solve(J: FloatArray, JW: FloatArray, rhs: FloatArray) -> FloatArray | None:
    """``(J W^-1 J^T)^-1 rhs`` for a non-empty ``J`` ``(m, n)`` and ``JW = J W^-1``: one division
    for one row (``0`` for a row below ``RANK_TOL``), one LAPACK Cholesky solve for a
    well-conditioned Gram matrix, ``None`` when it is rank deficient or ill-conditioned (the
    truncated SVD of ``_svd_pinv`` then)."""
    A = JW @ J.T
    scale = float(np.trace(A))
    if A.shape[0] == 1:
        a = float(A[0, 0])
        if a > (RANK_TOL**2) * max(scale, 1e-300) and a > 0.0:
            return rhs / a
        return np.zeros_like(rhs)
    L, info = _potrf(A, lower=1, clean=1)
    if info == 0 and float(np.min(np.abs(np.diag(L)))) ** 2 > 1e-12 * max(scale, 1e-300):
        return _potrs(L, rhs, lower=1)[0]
    return None


def _svd_pinv(J: FloatArray, w_inv: FloatArray | None) -> FloatArray:
    """The (weighted) pseudo-inverse by the SVD truncated at ``RANK_TOL`` relative to ``J``."""
    tol = RANK_TOL * max(float(np.linalg.norm(J)), 1e-300)
    if w_inv is None:
        return pinv(J, tol)
    s = np.sqrt(w_inv)
    return s[:, None] * pinv(J * s, tol)


def weighted_pinv(J: FloatArray, w_inv: FloatArray | None = None) -> FloatArray:
    """``W^-1 J^T (J W^-1 J^T)^+`` (``(n, m)``), truncated at ``RANK_TOL`` relative to ``J``;
    ``w_inv`` is the diagonal of ``W^-1`` (``None``: the plain pseudo-inverse).

    A well-conditioned ``J W^-1 J^T`` (full row rank) is inverted by a Cholesky solve; a
    rank-deficient or ill-conditioned one by the truncated SVD."""
    if J.shape[0] == 0:
        return np.zeros((J.shape[1], 0))
    JW = J if w_inv is None else J * w_inv
    Y = _gram_solve(J, JW, JW)
    return _svd_pinv(J, w_inv) if Y is None else Y.T


def weighted_pinv_apply(
    J: FloatArray, x: FloatArray, w_inv: FloatArray | None = None
) -> FloatArray:
    """``J^+ x`` with the pseudo-inverse of :func:`weighted_pinv` (the same branches and
    tolerances), ``(n,)`` for ``x`` ``(m,)``, without forming ``J^+``."""
    if J.shape[0] == 0:
        return np.zeros(J.shape[1])
    JW = J if w_inv is None else J * w_inv
    y = _gram_solve(J, JW, x)
    return _svd_pinv(J, w_inv) @ x if y is None else JW.T @ y


def project(J: FloatArray, v: FloatArray, w_inv: FloatArray | None = None) -> FloatArray:
    """``N(J) v = v - J^+ J v`` with the (weighted) pseudo-inverse, ``(n,)``; ``v`` for an
    empty ``J``."""
    if J.shape[0] == 0:
        return v.copy()
    return v - weighted_pinv_apply(J, J @ v, w_inv)


def null_projector(J: FloatArray, n: int, w_inv: FloatArray | None = None) -> FloatArray:
    """``N(J) = I - J^+ J`` with the (weighted) pseudo-inverse, ``(n, n)``; the identity for an
    empty ``J``."""
    if J.shape[0] == 0:
        return np.eye(n)
    return np.eye(n) - weighted_pinv(J, w_inv) @ J


@dataclass(frozen=True)
class StackTerm:
    """One secondary task at one tick.

    Attributes:
        task: The task.
        value: Its value and Jacobian.
        rho: Its transition gain ``rho_h`` in ``[0, 1]``.
        in_stack: Whether it is in the stack (its Jacobian then enters the augmented
            Jacobians of the tasks below it).
    """

    task: Task
    value: TaskValue
    rho: float
    in_stack: bool


def task_command(term: StackTerm, w_inv: FloatArray | None = None) -> FloatArray:
    """``J_h^+ K_h e_h`` (weighted pseudo-inverse), ``(n,)``."""
    return weighted_pinv_apply(term.value.J, term.task.gain * term.task.error(term.value), w_inv)


def _bounded(v: FloatArray, limit: float | None) -> FloatArray:
    if limit is not None:
        norm = float(np.linalg.norm(v))
        if norm > limit:
            return v * (limit / norm)
    return v


def complete_law(
    J_main: FloatArray,
    main: FloatArray,
    terms: Sequence[StackTerm],
    grad_C: FloatArray,
    k_grad: float,
    w_inv: FloatArray | None = None,
    grad_max_rate: float | None = None,
    *,
    projector: bool = True,
) -> tuple[FloatArray, list[FloatArray], FloatArray | None]:
    """The first-stage velocity of section 4.2.

    Args:
        J_main: ``J~`` of the main task, ``(r, n)`` (``r = 0`` without a grasp).
        main: The main-task velocity ``J~^+ G^T (v~_od + K_o e~_o)``, ``(n,)``.
        terms: The secondary tasks in priority order (tasks out of the stack with ``rho > 0``
            still contribute while they fade out).
        grad_C: ``grad_q~ C_Sigma``, ``(n,)``.
        k_grad: ``k_grad`` of the constraint term.
        w_inv: Diagonal of ``W^-1`` of the weighted pseudo-inverses (``None``: unweighted).
        grad_max_rate: Optional bound on the norm of the constraint term
            ``k_grad N(J^A_{m+1}) grad C_Sigma`` (its direction unchanged), as ``max_rate``
            bounds a task's term: the gradients of eqs. (33)-(35) grow without bound (the
            collision cost as ``1 / d^3``), and unbounded the term commands whatever velocity
            they reach.
        projector: Also return the last projector as a matrix (``False``: ``None``, cheaper).

    Returns:
        ``q~_dot`` ``(n,)``, each task's contribution ``rho_h N(J^A_h) J_h^+ K_h e_h``, and the
        last null-space projector ``N(J^A_{m+1})`` ``(n, n)`` (``None`` unless ``projector``).
    """
    n = main.shape[0]
    qdot = main.copy()
    rows = [J_main] if J_main.shape[0] else []
    contributions: list[FloatArray] = []
    for term in terms:
        if not np.any(term.value.J):
            # an inactive task (e.g. manipulability above its threshold): no command and a
            # zero row, which changes no null space
            contributions.append(np.zeros(n))
            continue
        if term.rho <= 0.0:
            contributions.append(np.zeros(n))
        else:
            JA = np.vstack(rows) if rows else np.zeros((0, n))
            projected = project(JA, task_command(term, w_inv), w_inv)
            c = term.rho * _bounded(projected, term.task.max_rate)
            qdot += c
            contributions.append(c)
        if term.in_stack:
            rows.append(term.value.J)
    JA = np.vstack(rows) if rows else np.zeros((0, n))
    if k_grad and np.any(grad_C):
        qdot -= _bounded(k_grad * project(JA, grad_C, w_inv), grad_max_rate)
    return qdot, contributions, null_projector(JA, n, w_inv) if projector else None
