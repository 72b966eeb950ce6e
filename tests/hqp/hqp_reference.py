"""Independent formulations of the hierarchy, written for the tests only.

Nothing here is shared with :mod:`hqp_dex.hqp`: no null-space elimination, no active-set
refinement, no LAPACK shortcuts. Each level is one QP in the *original* variables ``(x, w_k)``
with the higher levels' optimal residuals and slacks imposed as constraints, exactly as the
issue states the semantics:

    level k:  min ||A_k x - b_k||^2 + ||w_k||^2
              s.t. A_j x = b_j + r_j*                      (j < k, equality residuals kept)
                   lower_j + w_j* <= C_j x <= upper_j + w_j*  (j < k, slacks kept)
                   lower_k <= C_k x - w_k <= upper_k
    final:    min ||x||^2 s.t. every level kept,

solved by a qpsolvers backend other than the one under test (an interior-point method,
clarabel, by default). The equality-only reference is the recursive null-space formula of
Siciliano & Slotine with SVD pseudo-inverses, and eq. (17) is written out as printed.
"""

from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np
import qpsolvers
import scipy.sparse as sp
from numpy.typing import NDArray

from hqp_dex.hqp import Level

FloatArray = NDArray[np.float64]

REFERENCE_SETTINGS: dict[str, dict[str, float]] = {
    "clarabel": {
        "tol_gap_abs": 1e-11,
        "tol_gap_rel": 1e-11,
        "tol_feas": 1e-11,
        "tol_ktratio": 1e-9,
        "max_iter": 400,
    },
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
}


@dataclass
class ReferenceSolution:
    """Reference result: ``x`` and, per level, equality residuals and slacks."""

    x: FloatArray
    residuals: list[FloatArray]
    slacks: list[FloatArray]

    @property
    def level_norms(self) -> FloatArray:
        return np.array(
            [np.sqrt(r @ r + w @ w) for r, w in zip(self.residuals, self.slacks, strict=True)]
        )


def _slack(lv: Level, x: FloatArray) -> FloatArray:
    cx = lv.C @ x
    return cx - np.clip(cx, lv.lower, lv.upper)


def _qp(
    P: FloatArray,
    q: FloatArray,
    G: list[FloatArray],
    h: list[FloatArray],
    Aeq: list[FloatArray],
    beq: list[FloatArray],
    solver: str,
) -> FloatArray:
    """``min 1/2 v^T P v + q^T v  s.t.  G v <= h, Aeq v = beq``."""
    nv = q.shape[0]
    if not G:  # equality-constrained QP: its KKT system, solved in the least-squares sense
        Am = np.vstack(Aeq) if Aeq else np.zeros((0, nv))
        bm = np.concatenate(beq) if beq else np.zeros(0)
        me = Am.shape[0]
        K = np.block([[P, Am.T], [Am, np.zeros((me, me))]])
        sol = np.linalg.lstsq(K, np.concatenate((-q, bm)), rcond=1e-13)[0]
        return sol[:nv]
    v = None
    if solver == "clarabel":
        try:
            v = _clarabel(P, q, G, h, Aeq, beq)
        except RuntimeError:  # rare numerical failure of the interior point: second opinion
            solver = "piqp"
    if v is None:
        prob = qpsolvers.Problem(
            P,
            q,
            np.vstack(G),
            np.concatenate(h),
            np.vstack(Aeq) if Aeq else None,
            np.concatenate(beq) if beq else None,
        )
        sol = qpsolvers.solve_problem(prob, solver=solver, **REFERENCE_SETTINGS.get(solver, {}))
        if not sol.found or sol.x is None:
            raise RuntimeError(f"reference solver {solver} failed")
        v = np.asarray(sol.x, dtype=float)
    return _crossover(P, q, np.vstack(G), np.concatenate(h), Aeq, beq, v)


def _crossover(
    P: FloatArray,
    q: FloatArray,
    G: FloatArray,
    h: FloatArray,
    Aeq: list[FloatArray],
    beq: list[FloatArray],
    v: FloatArray,
) -> FloatArray:
    """Crossover from an interior-point solution to the exact vertex of its active set.

    The rows of ``G v <= h`` within ``1e-7`` of their bound are taken as active and the KKT
    system of the equality-constrained QP, in the full space,

        [[P, E^T, G_A^T], [E, 0, 0], [G_A, 0, 0]] [v; nu; mu] = [-q; e; h_A],

    is solved in the least-squares sense. The result replaces ``v`` if it is feasible and its
    multipliers ``mu`` are non-negative (then it satisfies the KKT conditions exactly); else
    ``v`` is kept as the interior point left it."""
    nv = q.shape[0]
    E = np.vstack(Aeq) if Aeq else np.zeros((0, nv))
    e = np.concatenate(beq) if beq else np.zeros(0)
    slack = h - G @ v
    act = slack <= 1e-7 * (1.0 + np.abs(h))
    GA = G[act]
    me, ma = E.shape[0], GA.shape[0]
    K = np.zeros((nv + me + ma, nv + me + ma))
    K[:nv, :nv] = P
    K[:nv, nv : nv + me] = E.T
    K[:nv, nv + me :] = GA.T
    K[nv : nv + me, :nv] = E
    K[nv + me :, :nv] = GA
    rhs = np.concatenate((-q, e, h[act]))
    sol = np.linalg.lstsq(K, rhs, rcond=1e-12)[0]
    w, mu = sol[:nv], sol[nv + me :]
    scale = 1.0 + float(np.max(np.abs(rhs)))
    kkt = float(np.max(np.abs(K @ sol - rhs))) if rhs.size else 0.0
    feasible = bool(np.all(G @ w <= h + 1e-9 * (1.0 + np.abs(h))))
    if kkt <= 1e-9 * scale and feasible and (mu.size == 0 or mu.min() >= -1e-9 * scale):
        return w
    return v


def _clarabel(
    P: FloatArray,
    q: FloatArray,
    G: list[FloatArray],
    h: list[FloatArray],
    Aeq: list[FloatArray],
    beq: list[FloatArray],
) -> FloatArray:
    """Clarabel (interior point, homogeneous embedding) called directly."""
    Am = np.vstack([*Aeq, *G])
    bm = np.concatenate([*beq, *h])
    meq = sum(a.shape[0] for a in Aeq)
    cones = []
    if meq:
        cones.append(clarabel.ZeroConeT(meq))
    cones.append(clarabel.NonnegativeConeT(Am.shape[0] - meq))
    status = ""
    for loosen in (1.0, 100.0):  # retry once, looser, on a numerical failure
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in REFERENCE_SETTINGS["clarabel"].items():
            setattr(settings, key, value * loosen if key.startswith("tol") else value)
        solver = clarabel.DefaultSolver(
            sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(Am), bm, cones, settings
        )
        sol = solver.solve()
        status = str(sol.status)
        if status in ("Solved", "AlmostSolved"):
            return np.asarray(sol.x, dtype=float)
    raise RuntimeError(f"reference clarabel failed: {status}")


def _two_sided(
    M: FloatArray, lo: FloatArray, up: FloatArray
) -> tuple[list[FloatArray], list[FloatArray]]:
    G, h = [], []
    fu, fl = np.isfinite(up), np.isfinite(lo)
    if fu.any():
        G.append(M[fu])
        h.append(up[fu])
    if fl.any():
        G.append(-M[fl])
        h.append(-lo[fl])
    return G, h


def _independent(E: list[FloatArray], e: list[FloatArray], n: int) -> tuple[FloatArray, FloatArray]:
    """The equalities ``E x = e`` reduced to independent rows (``S_r^{-1} U_r^T`` of an SVD):
    constraint preprocessing, so that the interior-point reference does not see duplicated
    rows."""
    if not E:
        return np.zeros((0, n)), np.zeros(0)
    Em, em = np.vstack(E), np.concatenate(e)
    U, s, Vt = np.linalg.svd(Em, full_matrices=False)
    r = int(np.sum(s > 1e-10 * max(s[0], 1e-300))) if s.size else 0
    return Vt[:r], (U[:, :r].T @ em) / s[:r]


def reference_solve(levels: list[Level], n: int, *, solver: str = "clarabel") -> ReferenceSolution:
    """Level-by-level QPs in ``(x, w)`` with the higher optima as constraints, then the
    minimal-norm QP, solved with ``solver`` (clarabel directly, or through qpsolvers).

    Keeping a higher level's optimal slack ``w_j*`` is imposed as ``C_i x = C_i x_j*`` on a
    violated row (``w_ji* != 0``: on the optimal set the row sits at ``bound + w*``) and as
    ``lower_i <= C_i x <= upper_i`` on a satisfied one; its equality residual ``r_j*`` as
    ``A_j x = b_j + r_j*``. (Imposing ``lower + w* <= C x <= upper + w*`` verbatim is the same
    set, but leaves implicit equalities an interior-point method cannot converge on.)"""
    eq_A: list[FloatArray] = []
    eq_b: list[FloatArray] = []
    in_C: list[FloatArray] = []
    in_lo: list[FloatArray] = []
    in_up: list[FloatArray] = []
    residuals: list[FloatArray] = []
    slacks: list[FloatArray] = []
    for lv in levels:
        p = lv.p
        nv = n + p
        P = np.zeros((nv, nv))
        P[:n, :n] = 2.0 * lv.A.T @ lv.A
        P[n:, n:] = 2.0 * np.eye(p)
        q = np.zeros(nv)
        q[:n] = -2.0 * lv.A.T @ lv.b
        G: list[FloatArray] = []
        h: list[FloatArray] = []
        for C, lo, up in zip(in_C, in_lo, in_up, strict=True):
            g2, h2 = _two_sided(np.hstack((C, np.zeros((C.shape[0], p)))), lo, up)
            G += g2
            h += h2
        if p:
            g2, h2 = _two_sided(np.hstack((lv.C, -np.eye(p))), lv.lower, lv.upper)
            G += g2
            h += h2
        E, e = _independent(eq_A, eq_b, n)
        X = _qp(P, q, G, h, [np.hstack((E, np.zeros((E.shape[0], p))))], [e], solver)
        x = X[:n]
        r = lv.A @ x - lv.b
        w = _slack(lv, x)
        residuals.append(r)
        slacks.append(w)
        if lv.m:
            eq_A.append(lv.A)
            eq_b.append(lv.b + r)
        if p:
            cx = lv.C @ x
            viol = np.abs(w) > 1e-9
            narrow = (lv.upper - lv.lower) <= 1e-12
            as_eq = viol | narrow
            if as_eq.any():
                eq_A.append(lv.C[as_eq])
                eq_b.append(np.where(viol, cx, lv.lower)[as_eq])
            sat = ~as_eq
            if sat.any():
                in_C.append(lv.C[sat])
                in_lo.append(np.minimum(lv.lower, cx)[sat])
                in_up.append(np.maximum(lv.upper, cx)[sat])
    G = []
    h = []
    for C, lo, up in zip(in_C, in_lo, in_up, strict=True):
        g2, h2 = _two_sided(C, lo, up)
        G += g2
        h += h2
    E, e = _independent(eq_A, eq_b, n)
    x = _qp(2.0 * np.eye(n), np.zeros(n), G, h, [E], [e], solver)
    return ReferenceSolution(
        x, [lv.A @ x - lv.b for lv in levels], [_slack(lv, x) for lv in levels]
    )


def svd_pinv(M: FloatArray, tol: float) -> FloatArray:
    """Pseudo-inverse with an absolute singular-value cut-off."""
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    k = s > tol
    return (Vt[k].T / s[k]) @ U[:, k].T


def siciliano_slotine(tasks: list[tuple[FloatArray, FloatArray]], n: int) -> FloatArray:
    """``x_k = x_{k-1} + (A_k P_{k-1})^+ (b_k - A_k x_{k-1})``,
    ``P_k = P_{k-1} - (A_k P_{k-1})^+ A_k P_{k-1}``, ``x_0 = 0``, ``P_0 = I``."""
    x = np.zeros(n)
    P = np.eye(n)
    for A, b in tasks:
        M = A @ P
        Mp = svd_pinv(M, 1e-9 * max(np.linalg.norm(A), 1e-300))
        x = x + Mp @ (b - A @ x)
        P = P - Mp @ M
    return x


def eq17_as_printed(tasks: list[tuple[FloatArray, FloatArray]], n: int) -> FloatArray:
    """``J_1^+ v_1 + sum_h (I - J^A_h^+ J^A_h) J_h^+ v_h`` with ``J^A_h`` the stacked tasks
    above ``h`` (eq. (17) of the paper)."""
    x = svd_pinv(tasks[0][0], 1e-9) @ tasks[0][1]
    for h in range(1, len(tasks)):
        JA = np.vstack([t[0] for t in tasks[:h]])
        N = np.eye(n) - svd_pinv(JA, 1e-9) @ JA
        x = x + N @ svd_pinv(tasks[h][0], 1e-9) @ tasks[h][1]
    return x


# ---------------------------------------------------------------------------- generators


def random_hierarchy(
    rng: np.random.Generator,
    n: int,
    n_levels: int,
    *,
    max_eq: int = 4,
    max_in: int = 4,
    equality_only: bool = False,
) -> list[Level]:
    """A random hierarchy with rank-deficient, duplicated and conflicting rows (within and
    across levels), one-sided, two-sided and infinite bounds."""
    levels: list[Level] = []
    pool: list[FloatArray] = []  # rows of the levels above, for cross-level duplicates
    for k in range(n_levels):
        m = int(rng.integers(0, max_eq + 1))
        p = 0 if equality_only else int(rng.integers(0, max_in + 1))
        if m == 0 and p == 0:
            m = 1
        A = _rows(rng, m, n, pool)
        b = rng.standard_normal(m) * rng.choice([0.1, 1.0, 3.0])
        if m >= 2 and rng.random() < 0.3:  # duplicated row, conflicting target
            i, j = rng.choice(m, size=2, replace=False)
            A[j] = A[i] * rng.choice([1.0, -2.0, 0.5])
            b[j] = rng.standard_normal()
        C = _rows(rng, p, n, pool)
        lo = np.full(p, -np.inf)
        up = np.full(p, np.inf)
        for i in range(p):
            kind = rng.random()
            centre = rng.standard_normal() * 0.5
            width = rng.uniform(0.0, 1.5)
            if kind < 0.35:
                lo[i], up[i] = centre - width, centre + width
            elif kind < 0.6:
                up[i] = centre
            elif kind < 0.85:
                lo[i] = centre
            elif kind < 0.92:
                lo[i] = up[i] = centre  # an equality written as two bounds
            # else: a free row (both infinite)
        if p >= 2 and rng.random() < 0.3:  # conflicting inequality rows
            i, j = rng.choice(p, size=2, replace=False)
            C[j] = C[i]
            lo[i], up[i] = -np.inf, -0.5
            lo[j], up[j] = 0.5, np.inf
        levels.append(Level(A=A, b=b, C=C, lower=lo, upper=up, name=f"L{k}", n=n))
        pool.extend(list(A))
        pool.extend(list(C))
    return levels


def _rows(rng: np.random.Generator, m: int, n: int, pool: list[FloatArray]) -> FloatArray:
    if m == 0:
        return np.zeros((0, n))
    kind = rng.random()
    if kind < 0.25 and m >= 2:  # rank-deficient block
        r = int(rng.integers(1, m))
        M = rng.standard_normal((m, r)) @ rng.standard_normal((r, n))
    else:
        M = rng.standard_normal((m, n))
    if pool and rng.random() < 0.3:  # a row copied (scaled) from a level above
        M[int(rng.integers(m))] = pool[int(rng.integers(len(pool)))] * rng.choice([1.0, -1.5])
    return M * rng.uniform(0.3, 3.0, size=(m, 1))
