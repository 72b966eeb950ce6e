"""Active-set refinement of one level: the exact optimum of a level QP from a guess of which
rows are violated and which constraints are active, with its KKT conditions checked.

The level problem, in the reduced coordinates ``z`` of :mod:`hqp_dex.hqp.problem` with the
slacks eliminated, is the convex piecewise quadratic

.. math::

    f(z) = \\tfrac12 \\|K_0 z - t_0\\|^2
         + \\tfrac12 \\sum_i \\operatorname{dist}(c_i^T z, [c^-_i, c^+_i])^2
         + \\tfrac12 \\lambda^2 \\|z\\|^2
    \\quad \\text{s.t.} \\quad g^-_j \\le g_j^T z \\le g^+_j ,

(``K_0 = A Z``, ``t_0 = b - A x_0``; rows ``c_i`` are the level's inequality rows, rows ``g_j``
the higher levels' satisfied ones). Given the set ``V`` of own rows taken as violated (each
adds the term ``(c_i^T z - c^\\pm_i)^2``) and the set ``W`` of constraints taken as active
(held as equalities), the optimum is an equality-constrained least-squares problem
(:func:`~hqp_dex.hqp.linalg.solve_eqp`). The guess is then corrected as in a primal-dual
active-set method (Hintermüller, Ito & Kunisch 2002, SIAM J. Optim. 13(3)): rows found
violated join ``V``/``W``, rows strictly back inside their bounds leave ``V``, constraints
whose multiplier has the wrong sign leave ``W``. When nothing changes, ``z`` satisfies the
KKT conditions of the convex problem (primal feasibility, consistent slacks, multipliers of the
right sign) and is therefore *the* optimum, to rounding error, whatever solver produced the
guess.
The method is not guaranteed to converge from any guess; after ``max_iter`` changes it gives
up and the caller solves the level QP with a QP backend (and refines from its solution).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.linalg import solve_eqp

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["Refined", "refine_level"]


class Refined(NamedTuple):
    """Exact optimum of a level found by :func:`refine_level`.

    Attributes:
        z: Optimal reduced coordinates, shape ``(d,)``.
        v_up: Own rows violated above their upper bound, shape ``(p,)``.
        v_lo: Own rows violated below their lower bound, shape ``(p,)``.
        w_up: Constraint rows active at their upper bound, shape ``(q,)``.
        w_lo: Constraint rows active at their lower bound, shape ``(q,)``.
        strong: Constraint rows with a non-zero multiplier (strongly active: active at every
            optimum of the level, so that lower levels may hold them as equalities),
            shape ``(q,)``.
        iterations: Number of equality-constrained solves.
    """

    z: FloatArray
    v_up: BoolArray
    v_lo: BoolArray
    w_up: BoolArray
    w_lo: BoolArray
    strong: BoolArray
    iterations: int


def refine_level(
    K0: FloatArray,
    t0: FloatArray,
    damping2: float,
    Cz: FloatArray,
    cl: FloatArray,
    cu: FloatArray,
    Gz: FloatArray,
    gl: FloatArray,
    gu: FloatArray,
    v_up: BoolArray,
    v_lo: BoolArray,
    w_up: BoolArray,
    w_lo: BoolArray,
    *,
    tol_K: float,
    tol_G: float,
    feas_tol: float,
    mu_tol: float,
    max_iter: int,
) -> Refined | None:
    """Exact optimum of a level from an active-set guess, or ``None`` if not found.

    Args:
        K0: Task rows in reduced coordinates, shape ``(m, d)``.
        t0: Task targets, shape ``(m,)``.
        damping2: Squared Levenberg–Marquardt damping.
        Cz: Own inequality rows, shape ``(p, d)``.
        cl: Their lower bounds (may be ``-inf``), shape ``(p,)``.
        cu: Their upper bounds (may be ``+inf``), shape ``(p,)``.
        Gz: Constraint rows of higher levels, shape ``(q, d)``; ``z = 0`` must satisfy them.
        gl: Their lower bounds, shape ``(q,)``.
        gu: Their upper bounds, shape ``(q,)``.
        v_up: Initial guess of own rows violated above, shape ``(p,)``.
        v_lo: Initial guess of own rows violated below, shape ``(p,)``.
        w_up: Initial guess of constraints active at the upper bound, shape ``(q,)``.
        w_lo: Initial guess of constraints active at the lower bound, shape ``(q,)``.
        tol_K: Singular-value tolerance of the least-squares rows.
        tol_G: Singular-value tolerance of the active constraint rows.
        feas_tol: Feasibility tolerance, in the units of the rows.
        mu_tol: Relative tolerance on the sign of multipliers.
        max_iter: Maximum number of equality-constrained solves.
    """
    v_up, v_lo, w_up, w_lo = v_up.copy(), v_lo.copy(), w_up.copy(), w_lo.copy()
    m = K0.shape[0]
    q = Gz.shape[0]
    # equality written as two (nearly) equal bounds: its multiplier may have either sign
    both = (gu - gl) <= 2.0 * feas_tol
    # the working set before the last additions, to back off when they are incompatible
    prev_up, prev_lo = np.zeros(q, dtype=bool), np.zeros(q, dtype=bool)
    added: NDArray[np.intp] = np.flatnonzero(w_up | w_lo)
    added_viol = np.zeros(added.size)
    for it in range(1, max_iter + 1):
        vi = np.flatnonzero(v_up | v_lo)
        if vi.size:
            K = np.vstack((K0, Cz[vi])) if m else Cz[vi]
            t = np.concatenate((t0, np.where(v_up[vi], cu[vi], cl[vi])))
        else:
            K, t = K0, t0
        wi = np.flatnonzero(w_up | w_lo)
        hW = np.where(w_up[wi], gu[wi], gl[wi])
        sol = solve_eqp(K, t, damping2, Gz[wi], hW, tol_K, tol_G)
        z = sol.z
        strong = np.zeros(q, dtype=bool)
        g = Gz @ z if q else np.zeros(0)
        if wi.size and (np.abs(g[wi] - hW) > feas_tol).any():
            # the rows held are incompatible (dependent rows, bounds that cannot all be
            # attained): back off to the previous working set plus the most violated row
            if added.size <= 1:
                return None
            j = added[int(np.argmax(added_viol))]
            up_j = bool(w_up[j])
            w_up, w_lo = prev_up.copy(), prev_lo.copy()
            w_up[j], w_lo[j] = up_j, not up_j
            added, added_viol = np.array([j]), np.zeros(1)
            continue
        changed = False
        if Cz.shape[0]:
            c = Cz @ z
            # a row taken as violated stays so while it sits at its bound: its term
            # (c - bound)^2 is then zero and flat, and dropping it would make the next
            # solve cross the bound again (degenerate rows, e.g. lower = upper)
            new_up = (c > cu + feas_tol) | (v_up & (c >= cu - feas_tol))
            new_lo = (c < cl - feas_tol) | (v_lo & (c <= cl + feas_tol))
            if (new_up != v_up).any() or (new_lo != v_lo).any():
                changed = True
                v_up, v_lo = new_up, new_lo
        if q:
            above = (g > gu + feas_tol) & ~w_up
            below = (g < gl - feas_tol) & ~w_lo
            if above.any() or below.any():
                changed = True
                prev_up, prev_lo = w_up.copy(), w_lo.copy()
                added = np.flatnonzero(above | below)
                added_viol = np.maximum(g - gu, gl - g)[added]
                w_up = (w_up | above) & ~below
                w_lo = (w_lo | below) & ~above
            if wi.size:
                mu = sol.mu
                scale = mu_tol * max(1.0, float(np.max(np.abs(mu))))
                wrong = ((w_up[wi] & (mu < -scale)) | (w_lo[wi] & (mu > scale))) & ~both[wi]
                if wrong.any() and not changed:
                    changed = True
                    drop = wi[wrong]
                    w_up[drop] = False
                    w_lo[drop] = False
                    added = np.zeros(0, dtype=np.intp)
                strong[wi] = np.abs(mu) > scale
        if not changed:
            return Refined(z, v_up, v_lo, w_up, w_lo, strong, it)
    return None
