"""Closed-form prioritised inverse-kinematics laws with numpy pseudo-inverses (eq. (17)).

These are the analytical laws of section 3.1 written directly with :func:`numpy.linalg.svd`
based pseudo-inverses, one per task: the textbook formulas the equality fast path of
:mod:`hqp_dex.hqp.nullspace` reproduces (and the baseline of ``studies/bench_hqp.py``).

Two laws share the notation of eq. (17), tasks ``J_1`` (the main task ``J~``) to ``J_p`` with
targets ``v_h`` (``G^T(v_od + K_o e_o)`` and ``K_th e_th`` in the paper):

* :func:`augmented_projection_law`, eq. (17) as printed (Antonelli 2009's "augmented
  projection"): ``qdot = J_1^+ v_1 + sum_h N(J^A_h) J_h^+ v_h`` with ``J^A_h = [J_1; ...;
  J_{h-1}]`` and ``N(J) = I - J^+ J``. Each task's own pseudo-inverse solution is projected in
  the null space of all the tasks above. Higher tasks are never disturbed, but a lower task is
  met exactly only when its rows do not couple with those above
  (``J_h N(J^A_h) J_h^+ = I``, e.g. rows orthogonal to the rows above); in closed loop
  (``v_h = K_h e_h``) its error still converges under Antonelli's conditions.
* :func:`recursive_nullspace_law`, the recursive (successive) law of Siciliano & Slotine
  (1991): ``qdot_h = qdot_{h-1} + (J_h N_{h-1})^+ (v_h - J_h qdot_{h-1})``, ``N_h =
  N(J^A_{h+1})``; each task is met as well as possible given those above. It is the exact
  lexicographic least-squares solution (of minimal norm) that the hierarchical solver computes
  on equality-only stacks; it coincides with eq. (17) when the tasks are decoupled as above.

Pseudo-inverses truncate singular values ``<= rank_tol * ||J_h||_F`` (relative to the
*unprojected* task, so that a task lying numerically in the span of the tasks above counts as
dependent instead of producing an arbitrarily large step).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["augmented_projection_law", "pinv", "recursive_nullspace_law"]


def pinv(J: FloatArray, tol: float) -> FloatArray:
    """Moore–Penrose pseudo-inverse of ``J`` (shape ``(m, n)``) with singular values
    ``<= tol`` (absolute) treated as zero; shape ``(n, m)``."""
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    keep = s > tol
    return (Vt[keep].T / s[keep]) @ U[:, keep].T


def recursive_nullspace_law(
    tasks: Sequence[tuple[FloatArray, FloatArray]], n: int, *, rank_tol: float = 1e-10
) -> FloatArray:
    """Siciliano–Slotine recursive null-space law for tasks ``[(J_h, v_h), ...]`` (highest
    priority first), ``J_h`` of shape ``(m_h, n)``, ``v_h`` of shape ``(m_h,)``; returns
    ``qdot``, shape ``(n,)``."""
    q = np.zeros(n)
    P = np.eye(n)
    for J, v in tasks:
        M = J @ P
        Mp = pinv(M, rank_tol * float(np.linalg.norm(J)))
        q = q + Mp @ (v - J @ q)
        P = P - Mp @ M
    return q


def augmented_projection_law(
    tasks: Sequence[tuple[FloatArray, FloatArray]], n: int, *, rank_tol: float = 1e-10
) -> FloatArray:
    """Eq. (17) as printed: ``J_1^+ v_1 + sum_h N(J^A_h) J_h^+ v_h`` for tasks
    ``[(J_h, v_h), ...]`` (highest priority first); returns ``qdot``, shape ``(n,)``."""
    q = np.zeros(n)
    rows: list[FloatArray] = []
    for J, v in tasks:
        step = pinv(J, rank_tol * float(np.linalg.norm(J))) @ v
        if rows:
            JA = np.vstack(rows)
            step = step - pinv(JA, rank_tol * float(np.linalg.norm(JA))) @ (JA @ step)
        q = q + step
        rows.append(J)
    return q
