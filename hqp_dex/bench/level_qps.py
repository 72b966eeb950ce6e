"""The level QPs of a hierarchy: one QP per priority level, in the original variables.

A hierarchy ``levels[0], levels[1], ...`` (:class:`hqp_dex.hqp.Level`, highest priority first)
means, level after level (README, "Hierarchical QPs"; :mod:`hqp_dex.hqp.level`),

.. code-block:: text

    level k:  min_{x, w_k}  ||A_k x - b_k||^2 + ||w_k||^2
              s.t. A_j x = b_j + r_j*                           (j < k, equality residuals kept)
                   lower_j + w_j* <= C_j x <= upper_j + w_j*    (j < k, slacks kept)
                   lower_k <= C_k x - w_k <= upper_k
    final:    min_x ||x||^2  s.t. every level kept,

with ``r_j*`` and ``w_j*`` the optimal residuals and slacks of level ``j``. A level with
Levenberg–Marquardt damping ``lambda_k > 0`` (:func:`reference_solve`'s ``damping=``, or the
level's own ``Level.damping``) adds ``lambda_k^2 ||x||^2`` to its objective, and the levels
below it keep, besides its rows and slacks, the inequality rows of the levels above that its
(unique) minimiser holds at a bound with a positive multiplier, as equalities at that bound
(rule B of the damped lexicographic problem, see :func:`reference_solve`; for an undamped
level this is implied: every optimum keeps such a row at its bound). This module solves
that definition literally, with nothing shared with the solvers of :mod:`hqp_dex.hqp` (no
null-space elimination, no active-set refinement): each level is one QP in ``(x, w_k)``
solved by a general QP solver (clarabel, an interior-point method, by default, then a
crossover to the exact vertex of its active set).

* :func:`reference_solve` solves the whole hierarchy so (the reference of the tests);
* :func:`level_problems` gives each level's QP as a :class:`qpsolvers.Problem`, the levels
  above it solved by :func:`reference_solve`'s formulation to a high accuracy, for solver
  benchmarks (:mod:`hqp_dex.bench.qpbenchmark_export`).

Keeping a higher level's optimal slack ``w_j*`` is imposed as ``C_i x = C_i x_j*`` on a
violated row (``w_ji* != 0``: on the optimal set the row sits at ``bound + w*``) and as
``lower_i <= C_i x <= upper_i`` on a satisfied one (bounds widened to the reference point
when it is outside them by less than the ``1e-9`` that counts as satisfied); its equality
residual ``r_j*`` as ``A_j x = b_j + r_j*``. (Imposing ``lower + w* <= C x <= upper + w*``
verbatim is the same set, but leaves implicit equalities an interior-point method cannot
converge on.) The equalities of all the levels above are reduced to independent rows (an
SVD, ``S_r^{-1} U_r^T``): the same set, without the duplicated and dependent rows that
stacked tasks have.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import lsq_linear

from hqp_dex.exceptions import SolverError
from hqp_dex.hqp import Level

FloatArray = NDArray[np.float64]

__all__ = [
    "REFERENCE_SETTINGS",
    "ReferenceSolution",
    "default_reference_solver",
    "level_problems",
    "problem_label",
    "reference_solve",
]

#: Settings of the reference solvers, with tolerances near the double precision (each solution
#: is then refined by a crossover to the exact vertex of its active set).
REFERENCE_SETTINGS: dict[str, dict[str, float]] = {
    "clarabel": {
        "tol_gap_abs": 1e-11,
        "tol_gap_rel": 1e-11,
        "tol_feas": 1e-11,
        "tol_ktratio": 1e-9,
        "max_iter": 400,
    },
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
    "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0},
}

#: Active-set corrections of the crossover with ``reference_solve(exact=True)``.
EXACT_POLISH = 50

#: Rule B: a kept inequality row active at a damped level's minimiser is held by the levels
#: below when its multiplier exceeds ``STRONG_MU * max(1, ||g||)`` (``g`` the gradient of the
#: level's objective there, ``_strongly_active``). The multipliers of these levels are
#: either round-off (at most ``1e-16`` relative at the exact vertex the crossover returns) or
#: genuine, down to ``1e-9`` relative and below: a small damping times a small distance
#: (the damped cases of ``tests/hqp/test_hqp_degenerate.py``: a few in a thousand hierarchies
#: between ``1e-9`` and ``1e-7``, none between ``1e-16`` and ``1e-9``). The threshold sits in
#: that gap; ``1e-7`` would leave such rows free, which the levels below may then move. A
#: genuinely positive multiplier below it counts as zero (the row weakly active, not held).
STRONG_MU = 1e-11
#: Rule B: the largest residual ``||g + E^T mu + S^T nu||`` of the multipliers' least
#: squares, relative to ``max(1, ||g||)``, accepted without a warning (at an exact vertex it
#: is below ``1e-12``; larger, the multipliers are not accurate to ``STRONG_MU``).
STRONG_KKT = 1e-11
#: Rule B: a kept inequality row is active at ``x`` when
#: ``|C_i x - bound| <= ACTIVE_TOL * (1 + |bound|)``.
ACTIVE_TOL = 1e-9


@dataclass
class ReferenceSolution:
    """Reference result: ``x`` ``(n,)`` and, per level, equality residuals ``(m_k,)`` and
    slacks ``(p_k,)`` at ``x``.

    Attributes:
        x: The solution (after the minimal-norm stage), shape ``(n,)``.
        residuals: Per level, ``A_k x - b_k``, shape ``(m_k,)``.
        slacks: Per level, the optimal slack ``w_k`` at ``x``, shape ``(p_k,)``.
        minimisers: Per level, the minimiser ``x_k*`` ``(n,)`` of the level's QP (before the
            levels below and the minimal-norm stage).
        dampings: Per level, the damping ``lambda_k`` used (0: undamped).
        damped_objectives: Per level, the optimal value of the level's (damped) objective,
            ``||A_k x_k* - b_k||^2 + ||w_k*||^2 + lambda_k^2 ||x_k*||^2``; for an undamped
            level, ``||r_k||^2 + ||w_k||^2``.
    """

    x: FloatArray
    residuals: list[FloatArray]
    slacks: list[FloatArray]
    minimisers: list[FloatArray] = field(default_factory=list)
    dampings: list[float] = field(default_factory=list)
    damped_objectives: list[float] = field(default_factory=list)

    @property
    def level_norms(self) -> FloatArray:
        """Per level, ``sqrt(||r_k||^2 + ||w_k||^2)``, shape ``(levels,)``."""
        return np.array(
            [np.sqrt(r @ r + w @ w) for r, w in zip(self.residuals, self.slacks, strict=True)]
        )

    @property
    def objectives(self) -> FloatArray:
        """Per level, the level objective ``||r_k||^2 + ||w_k||^2`` at ``x`` (the same as at
        the level's minimiser: the levels below keep it), shape ``(levels,)``."""
        return np.array(
            [float(r @ r + w @ w) for r, w in zip(self.residuals, self.slacks, strict=True)]
        )


def default_reference_solver() -> str:
    """The reference solver used when none is named: clarabel if installed, else piqp, else
    proxqp (a dependency of hqp_dex)."""
    installed = qpsolvers.available_solvers
    for name in ("clarabel", "piqp"):
        if name in installed:
            return name
    return "proxqp"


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
    polish: int = 0,
) -> FloatArray:
    """``min 1/2 v^T P v + q^T v  s.t.  G v <= h, Aeq v = beq``, ``v`` of shape ``(nv,)``;
    ``polish``: the crossover's active-set corrections (``_crossover``).

    Raises:
        RuntimeError: the solver failed.
    """
    nv = q.shape[0]
    if not G:  # equality-constrained QP: its KKT system, solved in the least-squares sense
        Am = np.vstack(Aeq) if Aeq else np.zeros((0, nv))
        bm = np.concatenate(beq) if beq else np.zeros(0)
        me = Am.shape[0]
        K = np.block([[P, Am.T], [Am, np.zeros((me, me))]])
        sol = np.linalg.lstsq(K, np.concatenate((-q, bm)), rcond=1e-13)[0]
        out: FloatArray = sol[:nv]
        return out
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
        settings: dict[str, Any] = REFERENCE_SETTINGS.get(solver, {})
        sol = qpsolvers.solve_problem(prob, solver=solver, **settings)
        if not sol.found or sol.x is None:
            raise RuntimeError(f"reference solver {solver} failed")
        v = np.asarray(sol.x, dtype=float)
    return _crossover(P, q, np.vstack(G), np.concatenate(h), Aeq, beq, v, polish)


def _crossover(
    P: FloatArray,
    q: FloatArray,
    G: FloatArray,
    h: FloatArray,
    Aeq: list[FloatArray],
    beq: list[FloatArray],
    v: FloatArray,
    polish: int = 0,
) -> FloatArray:
    """Crossover from an interior-point solution to the exact vertex of its active set.

    The rows of ``G v <= h`` within ``1e-7`` of their bound are taken as active and the KKT
    system of the equality-constrained QP, in the full space,

        [[P, E^T, G_A^T], [E, 0, 0], [G_A, 0, 0]] [v; nu; mu] = [-q; e; h_A],

    is solved in the least-squares sense. The result replaces ``v`` if it is feasible and its
    multipliers ``mu`` are non-negative (then it satisfies the KKT conditions exactly); else
    ``v`` is kept as the interior point left it.

    With ``polish > 0``, an active set that fails these checks is corrected up to ``polish``
    times before giving up: the most violated row joins it, or, when none is violated, the
    row with the most negative multiplier leaves it. This is for levels whose multipliers are
    tiny (a small damping and a small optimal value): the interior point then stops, within
    its tolerances, with active rows still off their bounds by more than ``1e-7`` and its
    ``x`` inexact (the objective is flat along the directions the damping alone holds).
    Whatever the corrections, only a point that passes the KKT checks is taken."""
    nv = q.shape[0]
    E = np.vstack(Aeq) if Aeq else np.zeros((0, nv))
    e = np.concatenate(beq) if beq else np.zeros(0)
    act = h - G @ v <= 1e-7 * (1.0 + np.abs(h))
    for it in range(polish + 1):
        GA = G[act]
        me, ma = E.shape[0], GA.shape[0]
        K = np.zeros((nv + me + ma, nv + me + ma))
        K[:nv, :nv] = P
        K[:nv, nv : nv + me] = E.T
        K[:nv, nv + me :] = GA.T
        K[nv : nv + me, :nv] = E
        K[nv + me :, :nv] = GA
        rhs = np.concatenate((-q, e, h[act]))
        sol = np.linalg.lstsq(K, rhs, rcond=1e-12)[0].astype(np.float64, copy=False)
        w, mu = sol[:nv], sol[nv + me :]
        scale = 1.0 + float(np.max(np.abs(rhs)))
        kkt = float(np.max(np.abs(K @ sol - rhs))) if rhs.size else 0.0
        gw, hi = G @ w, h + 1e-9 * (1.0 + np.abs(h))
        feasible = bool(np.all(gw <= hi))
        signs = mu.size == 0 or bool(mu.min() >= -1e-9 * scale)
        if kkt <= 1e-9 * scale and feasible and signs:
            return w
        if it == polish or kkt > 1e-9 * scale:
            break
        if not feasible:
            act[int(np.argmax(gw - hi))] = True
        else:
            act[np.flatnonzero(act)[int(np.argmin(mu))]] = False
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
    import clarabel

    Am = np.vstack([*Aeq, *G])
    bm = np.concatenate([*beq, *h])
    meq = sum(a.shape[0] for a in Aeq)
    cones: list[Any] = []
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
    """``lo <= M v <= up`` as ``G v <= h`` blocks: the finite upper bounds, then the finite
    lower bounds (negated); rows with both bounds infinite are dropped."""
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


@dataclass
class _Kept:
    """The optima of the levels solved so far, as constraints on ``x``: equalities
    ``eq_A x = eq_b`` and two-sided rows ``in_lo <= in_C x <= in_up`` (blocks per level)."""

    eq_A: list[FloatArray] = field(default_factory=list)
    eq_b: list[FloatArray] = field(default_factory=list)
    in_C: list[FloatArray] = field(default_factory=list)
    in_lo: list[FloatArray] = field(default_factory=list)
    in_up: list[FloatArray] = field(default_factory=list)

    def inequalities(self, p: int) -> tuple[list[FloatArray], list[FloatArray]]:
        """The kept two-sided rows as ``G v <= h`` blocks in ``v = (x, w)``, ``w`` of size
        ``p`` (zero columns)."""
        G: list[FloatArray] = []
        h: list[FloatArray] = []
        for C, lo, up in zip(self.in_C, self.in_lo, self.in_up, strict=True):
            g2, h2 = _two_sided(np.hstack((C, np.zeros((C.shape[0], p)))), lo, up)
            G += g2
            h += h2
        return G, h

    def keep(self, lv: Level, x: FloatArray) -> None:
        """Keep the optimum ``x`` ``(n,)`` of level ``lv``: its residual and its slacks."""
        r = lv.A @ x - lv.b
        w = _slack(lv, x)
        if lv.m:
            self.eq_A.append(lv.A)
            self.eq_b.append(lv.b + r)
        if lv.p:
            cx = lv.C @ x
            viol = np.abs(w) > 1e-9
            narrow = (lv.upper - lv.lower) <= 1e-12
            as_eq = viol | narrow
            if as_eq.any():
                self.eq_A.append(lv.C[as_eq])
                self.eq_b.append(np.where(viol, cx, lv.lower)[as_eq])
            sat = ~as_eq
            if sat.any():
                self.in_C.append(lv.C[sat])
                self.in_lo.append(np.minimum(lv.lower, cx)[sat])
                self.in_up.append(np.maximum(lv.upper, cx)[sat])

    def hold(self, held: Sequence[tuple[int, int, float]]) -> None:
        """Hold kept two-sided rows at a bound (rule B, (2)): each ``(block, row, bound)``
        becomes the equality ``in_C[block][row] x = bound`` and leaves its inequality block
        (the same set, without an implicit equality that an interior point converges on
        badly)."""
        if not held:
            return
        drop: dict[int, list[int]] = {}
        for blk, i, bound in held:
            self.eq_A.append(self.in_C[blk][i : i + 1])
            self.eq_b.append(np.array([bound]))
            drop.setdefault(blk, []).append(i)
        blocks = list(zip(self.in_C, self.in_lo, self.in_up, strict=True))
        self.in_C, self.in_lo, self.in_up = [], [], []
        for blk, (C, lo, up) in enumerate(blocks):
            keep = np.ones(C.shape[0], dtype=bool)
            keep[drop.get(blk, [])] = False
            if keep.any():
                self.in_C.append(C[keep])
                self.in_lo.append(lo[keep])
                self.in_up.append(up[keep])


def _active_rows(kept: _Kept, x: FloatArray) -> tuple[list[tuple[int, int, float]], FloatArray]:
    """The kept two-sided rows active at ``x`` ``(n,)`` (within ``ACTIVE_TOL``): each as
    ``(block, row, bound)``, and the signed rows ``S`` ``(a, n)``, ``+row`` at the upper bound
    and ``-row`` at the lower (the outward normals, whose multipliers are ``>= 0``); a row at
    both bounds appears twice, once per sign."""
    where: list[tuple[int, int, float]] = []
    rows: list[FloatArray] = []
    for blk, (C, lo, up) in enumerate(zip(kept.in_C, kept.in_lo, kept.in_up, strict=True)):
        cx = C @ x
        for sign, bound in ((1.0, up), (-1.0, lo)):
            at = np.isfinite(bound) & (np.abs(cx - bound) <= ACTIVE_TOL * (1.0 + np.abs(bound)))
            for i in np.flatnonzero(at):
                where.append((blk, int(i), float(bound[i])))
                rows.append(sign * C[i])
    S = np.array(rows) if rows else np.zeros((0, x.shape[0]))
    return where, S


def _strongly_active(
    lv: Level, x: FloatArray, kept: _Kept, lam2: float
) -> list[tuple[int, int, float]]:
    """Rule B, (2): the kept inequality rows (of the levels above ``lv``) that the damped
    level ``lv`` (``lam2 = lambda^2 > 0``) holds at its minimiser ``x`` ``(n,)``, each as
    ``(block, row, bound)`` of ``kept``'s inequality blocks.

    ``g = 2 A^T (A x - b) + 2 C^T w(x) + 2 lam2 x`` is the gradient of the level's objective
    with its slacks ``w(x) = C x - clip(C x, lower, upper)`` eliminated (a ``C^1`` function of
    ``x``; the factor 2 of ``_level_qp``). The KKT conditions of the level over the kept
    set are ``g + E^T mu + S^T nu = 0``, ``mu`` free on the kept equalities ``E`` (reduced to
    independent rows), ``nu >= 0`` on the kept inequality rows active at ``x`` (``S``, the
    outward normals, ``_active_rows``), solved as the bounded least squares
    ``min ||g + E^T mu + S^T nu||^2, nu >= 0`` (:func:`scipy.optimize.lsq_linear`, BVLS: an
    active-set method, exact on these small problems). The rows with
    ``nu > STRONG_MU * max(1, ||g||)`` are held.

    Warns:
        RuntimeWarning: the residual of that least squares exceeds
            ``STRONG_KKT * max(1, ||g||)``: ``x`` is not the level's KKT point to that
            accuracy (the rows held may then be wrong).
    """
    n = x.shape[0]
    g = 2.0 * lv.A.T @ (lv.A @ x - lv.b) + 2.0 * lam2 * x
    if lv.p:
        g = g + 2.0 * lv.C.T @ _slack(lv, x)
    where, S = _active_rows(kept, x)
    E, _ = _independent(kept.eq_A, kept.eq_b, n)
    me = E.shape[0]
    M = np.vstack((E, S)).T
    scale = max(1.0, float(np.linalg.norm(g)))
    if M.shape[1]:
        lb = np.concatenate((np.full(me, -np.inf), np.zeros(S.shape[0])))
        ub = np.full(M.shape[1], np.inf)
        z = np.asarray(lsq_linear(M, -g, bounds=(lb, ub), method="bvls", tol=1e-15).x)
    else:
        z = np.zeros(0)
    resid = float(np.linalg.norm(g + M @ z))
    if resid > STRONG_KKT * scale:
        warnings.warn(
            f"reference_solve: damped level {lv.name!r}: the KKT multipliers leave a residual "
            f"{resid:.3g} (relative {resid / scale:.2e}); its minimiser is inexact",
            RuntimeWarning,
            stacklevel=3,
        )
    nu = z[me:]
    return [w for w, v in zip(where, nu, strict=True) if v > STRONG_MU * scale]


def _level_qp(
    lv: Level, n: int, kept: _Kept, lam2: float = 0.0, equal_rows: bool = False
) -> tuple[FloatArray, FloatArray, list[FloatArray], list[FloatArray], FloatArray, FloatArray]:
    """Level ``lv``'s QP in ``v = (x, w)`` under the optima ``kept``: ``P, q, G, h, E, e`` of
    ``min 1/2 v^T P v + q^T v  s.t.  G v <= h (blocks), E v = e``; ``lam2 = lambda^2`` adds
    the damping term ``lambda^2 ||x||^2`` to the objective. With ``equal_rows``, the level's
    rows with ``lower == upper`` are the equalities ``C_i x - w_i = lower_i`` rather than two
    opposite inequalities (the same set, without the pair of opposite active rows whose
    multipliers a least-squares crossover cannot sign)."""
    p = lv.p
    nv = n + p
    P = np.zeros((nv, nv))
    P[:n, :n] = 2.0 * lv.A.T @ lv.A
    if lam2:
        P[np.arange(n), np.arange(n)] += 2.0 * lam2
    P[n:, n:] = 2.0 * np.eye(p)
    q = np.zeros(nv)
    q[:n] = -2.0 * lv.A.T @ lv.b
    G, h = kept.inequalities(p)
    E, e = _independent(kept.eq_A, kept.eq_b, n)
    E = np.hstack((E, np.zeros((E.shape[0], p))))
    if p:
        Cw = np.hstack((lv.C, -np.eye(p)))
        eq = lv.lower == lv.upper if equal_rows else np.zeros(p, dtype=bool)
        g2, h2 = _two_sided(Cw[~eq], lv.lower[~eq], lv.upper[~eq])
        G += g2
        h += h2
        if eq.any():
            E = np.vstack((E, Cw[eq]))
            e = np.concatenate((e, lv.lower[eq]))
    return P, q, G, h, E, e


def reference_solve(
    levels: Sequence[Level],
    n: int,
    *,
    solver: str = "clarabel",
    damping: float = 0.0,
    exact: bool = False,
) -> ReferenceSolution:
    """Level-by-level QPs in ``(x, w)`` with the higher optima as constraints, then the
    minimal-norm QP, solved with ``solver`` (clarabel directly, or through qpsolvers).

    Damping (Levenberg–Marquardt, per level): level ``k`` with damping ``lambda_k > 0``
    minimises

    .. code-block:: text

        ||A_k x - b_k||^2 + ||w_k||^2 + lambda_k^2 ||x||^2

    over the optimal set ``F_{k-1}`` of the levels above (strictly convex: one minimiser
    ``x_k*``). The levels below keep (rule B)

    1. level ``k``'s rows ``A_k x`` and its slacks ``w_k`` at the values of that minimiser:
       the same kept-residual constraints as for an undamped level (``A_k x = A_k x_k*``,
       violated rows at ``C_i x = C_i x_k*``, satisfied rows within their bounds), computed
       at the damped minimiser;
    2. every inequality row of the levels above that is active at ``x_k*`` with a strictly
       positive KKT multiplier in level ``k``'s problem, at that bound (an equality for the
       levels below).

    For an undamped level, (2) is implied by convexity (every optimum keeps a row with a
    positive multiplier at its bound) and is not imposed; for a damped level it is part of
    the definition (otherwise the levels below could move a row that the damped level holds,
    and no single working set would represent the solution). The multipliers are computed
    here, independently of the level's QP solver, by ``_strongly_active``: the gradient
    ``g`` of the level's objective at ``x_k*`` (its slacks ``w_k(x)`` eliminated,
    ``g = 2 A_k^T (A_k x - b_k) + 2 C_k^T w_k(x) + 2 lambda_k^2 x``, the factor convention of
    ``_level_qp``) is balanced by the kept equalities (free multipliers) and the kept
    inequality rows active at ``x_k*`` (non-negative multipliers) in a bounded least squares;
    the rows whose multiplier exceeds ``STRONG_MU * max(1, ||g||)`` are held. (When the
    multipliers are not unique, the set held does not depend on the multiplier vector:
    holding the rows with a positive multiplier of any KKT vector gives the same face
    ``{x in F_{k-1}: g^T (x - x_k*) = 0}`` of ``F_{k-1}``.) ``lambda_k = 0`` is the undamped
    level; the final minimal-norm stage is the same either way. (``x_k*`` is then the
    minimal-norm point of the set the levels below start from, a subset of ``F_{k-1}`` on
    which the level's objective is constant: the hierarchy cut after level ``k`` has the
    solution ``x_k*``.)

    Args:
        levels: The hierarchy, highest priority first.
        n: Number of variables.
        solver: ``"clarabel"`` (called directly; piqp through qpsolvers when it fails) or a
            qpsolvers backend name.
        damping: Default damping ``lambda >= 0`` of the levels; a level's own
            ``Level.damping`` (when not ``None``) overrides it. 0: undamped.
        exact: Make the reference exact on more levels: the crossover after each
            interior-point solve may correct its active set up to ``EXACT_POLISH`` times
            (``_crossover``), and a level's rows with ``lower == upper`` are posed as
            equalities ``C_i x - w_i = lower_i`` rather than two opposite inequalities.
            Without it, the crossover fails on many levels (a non-unique minimiser, rows
            with equal bounds, tiny multipliers) and the interior point's solution is kept,
            accurate to its tolerances (an absolute ``1e-11`` on the objective): enough for
            undamped levels, not for damped ones with a small ``lambda``, whose minimiser it
            leaves ``1e-5`` to ``1e-4`` off (relative) at ``lambda = 1e-3``, and the levels
            below, which keep its slacks, further off. The default (``False``) is the
            formulation the benchmarks use, unchanged.

    Returns:
        ``x`` ``(n,)`` and, per level, its residuals ``(m_k,)`` and slacks ``(p_k,)`` at ``x``,
        its minimiser, damping and optimal (damped) objective.

    Raises:
        ValueError: negative or non-finite ``damping``.
        RuntimeError: a solver failed.

    Warns:
        RuntimeWarning: at a damped level, the multipliers of (2) do not balance the gradient
            (residual above ``STRONG_KKT * max(1, ||g||)``): the level's minimiser is not its
            KKT point to that accuracy (an inexact interior-point solution; common without
            ``exact``, on about one damped hierarchy in seven of the degenerate tests).
    """
    if not (np.isfinite(damping) and damping >= 0.0):
        raise ValueError(f"damping should be finite and >= 0 but got {damping!r}")
    polish = EXACT_POLISH if exact else 0
    kept = _Kept()
    minimisers: list[FloatArray] = []
    dampings: list[float] = []
    damped: list[float] = []
    for lv in levels:
        lam = float(damping if lv.damping is None else lv.damping)
        P, q, G, h, E, e = _level_qp(lv, n, kept, lam * lam, equal_rows=exact)
        X = _qp(P, q, G, h, [E], [e], solver, polish)
        xk = X[:n]
        held = _strongly_active(lv, xk, kept, lam * lam) if lam else []
        kept.keep(lv, xk)
        kept.hold(held)
        minimisers.append(xk)
        dampings.append(lam)
        damped.append(lv.cost(xk) + lam * lam * float(xk @ xk))
    G, h = kept.inequalities(0)
    E, e = _independent(kept.eq_A, kept.eq_b, n)
    x = _qp(2.0 * np.eye(n), np.zeros(n), G, h, [E], [e], solver, polish)
    return ReferenceSolution(
        x,
        [lv.A @ x - lv.b for lv in levels],
        [_slack(lv, x) for lv in levels],
        minimisers,
        dampings,
        damped,
    )


def problem_label(text: str) -> str:
    """``text`` as a part of a problem name: runs of characters other than letters, digits,
    ``.``, ``+`` and ``-`` become ``_`` (``"free tips"`` -> ``"free_tips"``)."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text).strip("_")


def level_problems(
    levels: Sequence[Level],
    n: int,
    *,
    name: str,
    solver: str | None = None,
    optimum: FloatArray | None = None,
) -> list[tuple[str, qpsolvers.Problem]]:
    """The QP of each level of a hierarchy, in its own variables ``y = (x, w_k)``.

    Level ``k`` (``m_k`` equality rows ``A_k x = b_k``, ``p_k`` inequality rows
    ``lower_k <= C_k x <= upper_k``) becomes, with ``y = (x, w_k)`` of size ``n + p_k``,

    .. code-block:: text

        min_y  1/2 y^T P y + q^T y  =  ||A_k x - b_k||^2 + ||w_k||^2 - ||b_k||^2
        s.t.   G y <= h,  A y = b

    * ``P = 2 blockdiag(A_k^T A_k, I_{p_k})`` ``(n + p_k, n + p_k)``,
      ``q = (-2 A_k^T b_k, 0)`` ``(n + p_k,)`` (the constant ``||b_k||^2`` is left out: the
      QP's optimum plus ``||b_k||^2`` is the level's optimal objective);
    * ``G`` ``(r, n + p_k)``, ``h`` ``(r,)``: the level's own rows
      ``lower_k <= C_k x - w_k <= upper_k`` and the inequality rows the levels above left
      satisfied, ``lower_j <= C_j x <= upper_j``, each two-sided row as up to two rows of
      ``G y <= h`` (an infinite bound gives none); ``None`` when ``r = 0``;
    * ``A`` ``(s, n + p_k)``, ``b`` ``(s,)``: the levels above kept at their optimum, each
      equality row at its optimal residual (``A_j x = b_j + r_j*``) and each violated
      inequality row at its optimal slack (``C_i x = C_i x_j*``), reduced to ``s``
      independent rows; ``None`` when ``s = 0``.

    The optima of the levels above come from :func:`reference_solve`'s formulation: each
    level above is solved as such a QP (``solver``, tolerances near the double precision,
    then a crossover to the exact vertex of its active set). ``lb`` and ``ub`` are not used.

    Args:
        levels: The hierarchy, highest priority first (``n`` columns each).
        n: Number of variables ``x``.
        name: Prefix of the problem names (e.g. ``"exchange_t1.234_tick617"``).
        solver: The reference solver of the levels above (:func:`default_reference_solver`
            when ``None``).
        optimum: A lexicographic optimum of the hierarchy ``(n,)`` known to be exact (e.g. a
            recorded, KKT-verified solution): the levels above are kept at its residuals and
            slacks instead of being solved.

    Returns:
        One ``(name, problem)`` per level, in order, named ``{name}_L{k}_{level name}`` (the
        level's name through :func:`problem_label`, e.g. ``exchange_t1.234_tick617_L2_eps_f``).

    Raises:
        SolverError: the reference solve of a level above failed.
    """
    ref = default_reference_solver() if solver is None else solver
    kept = _Kept()
    out: list[tuple[str, qpsolvers.Problem]] = []
    for k, lv in enumerate(levels):
        P, q, G, h, E, e = _level_qp(lv, n, kept)
        label = problem_label(lv.name)
        qp_name = f"{name}_L{k}_{label}" if label else f"{name}_L{k}"
        problem = qpsolvers.Problem(
            P,
            q,
            np.vstack(G) if G else None,
            np.concatenate(h) if G else None,
            E if E.shape[0] else None,
            e if E.shape[0] else None,
        )
        out.append((qp_name, problem))
        if k + 1 < len(levels) and optimum is not None:
            kept.keep(lv, np.asarray(optimum, dtype=float))
        elif k + 1 < len(levels):  # the next level needs this one's optimum
            try:
                X = _qp(P, q, G, h, [E], [e], ref)
            except (RuntimeError, qpsolvers.QPError) as exc:
                raise SolverError(
                    ref, f"reference solve of {qp_name} ({type(exc).__name__}: {exc})"
                ) from exc
            kept.keep(lv, X[:n])
    return out
