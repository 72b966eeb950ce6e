"""The cascade of QPs (Kanoun, Lamiraux & Wieber 2011): one level at a time, in the null space
of what the levels above have fixed.

Level ``k`` is solved over the set ``F_{k-1}`` left optimal by the levels above. Its optimum
fixes, on the whole optimal set (the optimal residuals and slacks of a level are unique, the
level objective being strictly convex in them):

* the level's equality residual ``A_k x - b_k``: lower levels move only in ``null(A_k)``;
* each violated inequality row (``w_i != 0``): ``C_i x = bound_i + w_i``, a new equality;
* each higher-level constraint with a non-zero multiplier: by complementarity it is active at
  every optimum, so it becomes an equality as well;

while its satisfied inequality rows (``w_i = 0``) are passed down as plain constraints
``lower_i <= C_i x <= upper_i``. Eliminating the equalities by an orthonormal null-space basis
``Z`` (``x = x_k + Z z``) shrinks the QPs of the lower levels and makes every one of them
feasible at ``z = 0`` by construction. After the last level, ``x`` is replaced by the
minimal-norm point of the final optimal set: ``min ||x_p + Z z||^2`` over the constraints
left.

Each level is solved, in order of cost, by

1. the damped least-squares step in the null space (``pinv(A_k Z)`` from one SVD), accepted if
   it violates nothing (then it is the optimum: the constraints are not binding);
2. an active-set refinement (:func:`~hqp_dex.hqp.refine.refine_level`) started from the rows
   that step violates;
3. the level QP (:class:`~hqp_dex.hqp.problem.LevelQP`) on a QP backend (proxsuite by default;
   on failure the next backend of the fallback list), refined from the backend's solution to
   the exact optimum (KKT-checked). If the refinement does not converge, the backend's
   solution is used as it is (``exact=False`` in the level's report).

With ``strategy="qp"`` steps 1–2 are skipped: every level goes through a QP backend, which is
the plain cascade of the paper.

A damped level (Levenberg–Marquardt ``lambda``, the damped problem of
:mod:`~hqp_dex.hqp.solver`) adds ``lambda^2 ||x||^2`` to its objective: its point is re-based
on the minimal-norm point of ``x_k + range(Z)``, where the constraints above may not hold, so
their reduced bounds are widened to contain the previous point (where they do) rather than
``z = 0``. The constraints with a non-zero multiplier at its optimum become equalities for the
levels below, as for any level, which is the damped problem's rule.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import SolverError
from hqp_dex.hqp.backends import BackendResult, LevelBackend
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.linalg import damped_lstsq, svd
from hqp_dex.hqp.problem import LevelQP
from hqp_dex.hqp.refine import Refined, refine_level

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["Cascade", "CascadeResult", "CascadeSettings", "LevelRecord"]

_perf = time.perf_counter


@dataclass(frozen=True, slots=True)
class CascadeSettings:
    """Tolerances and options of the cascade.

    Attributes:
        rank_tol: Relative singular-value tolerance: a direction whose singular value is
            ``<= rank_tol * ||rows||_F`` counts as dependent.
        feas_tol: Feasibility tolerance of inequality rows, in their units.
        mu_tol: Relative tolerance on multipliers (sign tests, strong activity).
        max_refine: Maximum equality-constrained solves per active-set refinement.
        strategy: ``"auto"`` (least-squares step and active-set refinement before any QP) or
            ``"qp"`` (a QP backend on every level).
        keep_problems: Whether to build and keep every level's :class:`LevelQP`.
    """

    rank_tol: float = 1e-10
    feas_tol: float = 1e-9
    mu_tol: float = 1e-9
    max_refine: int = 8
    strategy: str = "auto"
    keep_problems: bool = False


class LevelRecord(NamedTuple):
    """How one level was solved (diagnostics).

    Attributes:
        strategy: ``"least-squares"``, ``"active-set"``, ``"qp"``, ``"determined"`` (no free
            direction left), or the name of a whole-hierarchy path (``"equality"``,
            ``"stacked-active-set"``, ``"daqp-hierarchical"``) when levels were solved
            together.
        backend: QP backend used (``""`` when none).
        time: Time spent on the level [s]; levels solved together share their step's time.
        iterations: Backend iterations plus equality-constrained solves.
        fallback: Whether the primary backend failed and another one was used.
        exact: Whether the optimum was verified by its KKT conditions (else it is accurate to
            the backend's tolerance).
        dof: Free directions left after the level (``-1`` when the path does not track them:
            DAQP's hierarchical mode).
    """

    strategy: str
    backend: str
    time: float
    iterations: int
    fallback: bool
    exact: bool
    dof: int


class CascadeResult(NamedTuple):
    """Outcome of :meth:`Cascade.run`.

    Attributes:
        x: Solution, shape ``(n,)``.
        records: One :class:`LevelRecord` per level.
        final: Record of the minimal-norm stage.
        problems: The levels' QPs when ``keep_problems`` (the final stage's last), else
            ``None``.
    """

    x: FloatArray
    records: list[LevelRecord]
    final: LevelRecord
    problems: list[LevelQP] | None


class _Hard:
    """Inequality rows of the levels above, kept as constraints ``lo <= G x <= hi``."""

    __slots__ = ("G", "hi", "lo", "norms")

    def __init__(self, n: int) -> None:
        self.G = np.zeros((0, n))
        self.lo = np.zeros(0)
        self.hi = np.zeros(0)
        self.norms = np.zeros(0)

    def add(self, C: FloatArray, lo: FloatArray, hi: FloatArray) -> None:
        self.G = np.vstack((self.G, C))
        self.lo = np.concatenate((self.lo, lo))
        self.hi = np.concatenate((self.hi, hi))
        self.norms = np.concatenate((self.norms, np.sqrt(np.einsum("ij,ij->i", C, C))))

    def holds(self, x: FloatArray, tol: float) -> bool:
        if not self.lo.shape[0]:
            return True
        gx = self.G @ x
        return bool((gx >= self.lo - tol).all() and (gx <= self.hi + tol).all())


class Cascade:
    """The cascade engine used by :class:`~hqp_dex.hqp.HierarchicalSolver`.

    Args:
        n: Number of variables.
        backends: QP backends, primary first, then the fallbacks in order.
        damping: Default Levenberg–Marquardt damping of the levels.
        settings: Tolerances and options.
    """

    def __init__(
        self,
        n: int,
        backends: Sequence[LevelBackend],
        damping: float,
        settings: CascadeSettings,
    ) -> None:
        self.n = n
        self.backends = list(backends)
        self.damping = damping
        self.s = settings

    # ------------------------------------------------------------------ backends
    def _qp(
        self, qp: LevelQP, key: int, y0: FloatArray
    ) -> tuple[FloatArray, FloatArray, int, str, bool]:
        """Solve ``qp`` on the first backend that succeeds: ``(y, duals, iterations, backend
        name, whether it was a fallback)``."""
        last: BackendResult | None = None
        for i, be in enumerate(self.backends):
            res = be.solve(qp, key, y0)
            if res.ok and res.y is not None:
                duals = res.duals if res.duals is not None else np.zeros(qp.C.shape[0])
                return res.y, duals, res.iterations, be.name, i > 0
            last = res
        raise SolverError(
            self.backends[0].name,
            f"every backend failed on level {qp.index} ({qp.name!r}); last status: "
            f"{last.message if last else 'none'}",
            problem=qp,
            result=last,
        )

    # ------------------------------------------------------------------ main loop
    def run(self, levels: Sequence[Level]) -> CascadeResult:
        """Solve the hierarchy ``levels`` (highest priority first)."""
        s = self.s
        n = self.n
        x = np.zeros(n)
        Z: FloatArray | None = None  # None stands for the identity (nothing fixed yet)
        d = n
        hard = _Hard(n)
        records: list[LevelRecord] = []
        problems: list[LevelQP] | None = [] if s.keep_problems else None
        tol = s.feas_tol
        for k, lv in enumerate(levels):
            t0 = _perf()
            if d == 0:
                records.append(LevelRecord("determined", "", _perf() - t0, 0, False, True, 0))
                continue
            lam = self.damping if lv.damping is None else lv.damping
            lam2 = lam * lam
            A, C = lv.A, lv.C
            m, p = lv.m, lv.p
            scale_A = float(np.sqrt(np.einsum("ij,ij->", A, A))) if m else 0.0
            tol_A = s.rank_tol * scale_A
            x_held = x  # a point of the optimal set above (the constraints above hold there)
            if lam:
                # damping is lambda^2 ||x||^2 over the optimal set of the levels above
                # (within x + range Z): re-base x on the point of minimal norm of x + range Z
                # (the constraints above may not hold there: they are widened to x_held)
                x = np.zeros(n) if Z is None else x - Z @ (Z.T @ x)
            Az = A if Z is None else A @ Z
            e = lv.b - A @ x
            fA = svd(Az, tol_A)
            qp: LevelQP | None = None
            if problems is not None:
                qp = self._build(k, lv, x, Z, hard, Az, e, lam2, x_held)
                problems.append(qp)
            strategy, backend, iters, fallback, exact = "least-squares", "", 1, False, True
            refined: Refined | None = None
            z: FloatArray | None = None
            if s.strategy == "auto":
                z = damped_lstsq(fA, e, lam2)
                xn = x + (z if Z is None else Z @ z)
                ok = hard.holds(xn, tol)
                if ok and p:
                    cx = C @ xn
                    ok = bool((cx >= lv.lower - tol).all() and (cx <= lv.upper + tol).all())
                if not ok:
                    z = None
            if z is None:
                # reduced data of the level and of the constraints above
                Cz = C if Z is None else C @ Z
                cx0 = C @ x
                cl, cu = lv.lower - cx0, lv.upper - cx0
                Gz, gl, gu, keep = self._reduced_hard(hard, x, Z, x_held)
                tol_K = s.rank_tol * max(scale_A, float(np.sqrt(np.einsum("ij,ij->", C, C))))
                tol_G = s.rank_tol * (float(np.max(hard.norms)) if hard.norms.size else 1.0)
                if s.strategy == "auto":
                    z0 = damped_lstsq(fA, e, lam2)
                    c0 = Cz @ z0
                    g0 = Gz @ z0
                    refined = refine_level(
                        Az,
                        e,
                        lam2,
                        Cz,
                        cl,
                        cu,
                        Gz,
                        gl,
                        gu,
                        c0 > cu + tol,
                        c0 < cl - tol,
                        g0 > gu + tol,
                        g0 < gl - tol,
                        tol_K=tol_K,
                        tol_G=tol_G,
                        feas_tol=tol,
                        mu_tol=s.mu_tol,
                        max_iter=s.max_refine,
                    )
                    strategy = "active-set"
                    iters = refined.iterations if refined is not None else s.max_refine
                if refined is None:
                    if qp is None:
                        qp = self._assemble(
                            k, lv.name, x, Z, Az, e, lam2, Cz, cl, cu, Gz, gl, gu, keep
                        )
                    y0 = np.concatenate(
                        (np.zeros(Az.shape[1]), -np.minimum(cu, 0.0) - np.maximum(cl, 0.0))
                    )
                    yq, duals, qit, backend, fallback = self._qp(qp, k, y0)
                    strategy = "qp"
                    iters += qit
                    zq = yq[: Az.shape[1]]
                    hd = duals[p:]
                    td = 1e-8 * max(1.0, float(np.max(np.abs(hd)))) if hd.size else 0.0
                    c0 = Cz @ zq
                    refined = refine_level(
                        Az,
                        e,
                        lam2,
                        Cz,
                        cl,
                        cu,
                        Gz,
                        gl,
                        gu,
                        c0 > cu + tol,
                        c0 < cl - tol,
                        hd > td,
                        hd < -td,
                        tol_K=tol_K,
                        tol_G=tol_G,
                        feas_tol=tol,
                        mu_tol=s.mu_tol,
                        max_iter=s.max_refine,
                    )
                    if refined is None:
                        exact = False
                        z = zq
                    else:
                        iters += refined.iterations
                        z = refined.z
                else:
                    z = refined.z
                # what the level fixes for the levels below
                # (rows at their bound with a zero slack stay inequalities: lower levels may
                # move back inside them)
                cz = Cz @ z
                slack_tol = tol if exact else 10 * tol
                viol = (cz > cu + slack_tol) | (cz < cl - slack_tol)
                strong = keep[refined.strong] if refined is not None else keep[:0]
                # (tolerance relative to the rows *before* projection: a row that lies in the
                # span of the rows above projects to rounding noise and must count as zero)
                F = Az
                scale2 = scale_A * scale_A
                if viol.any():
                    F = np.vstack((F, Cz[viol]))
                    scale2 += float(np.einsum("ij,ij->", C[viol], C[viol]))
                if strong.size:
                    Gs = hard.G[strong] if Z is None else hard.G[strong] @ Z
                    F = np.vstack((F, Gs))
                    scale2 += float(hard.norms[strong] @ hard.norms[strong])
                if F is not Az:
                    fA = svd(F, s.rank_tol * float(np.sqrt(scale2)))
                x = x + (z if Z is None else Z @ z)
                if p:
                    sat = ~viol
                    if sat.any():
                        cx = C[sat] @ x
                        hard.add(
                            C[sat], np.minimum(lv.lower[sat], cx), np.maximum(lv.upper[sat], cx)
                        )
            else:
                x = xn
                if p:
                    cx = C @ x
                    hard.add(C, np.minimum(lv.lower, cx), np.maximum(lv.upper, cx))
            if fA.rank:
                N = fA.Vt[fA.rank :].T
                Z = N if Z is None else Z @ N
                d = Z.shape[1]
            records.append(LevelRecord(strategy, backend, _perf() - t0, iters, fallback, exact, d))
        x, final = self._minimal_norm(x, Z, hard, problems)
        return CascadeResult(x, records, final, problems)

    # ------------------------------------------------------------------ helpers
    def _reduced_hard(
        self,
        hard: _Hard,
        x: FloatArray,
        Z: FloatArray | None,
        x_held: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.intp]]:
        """Constraint rows of the levels above in reduced coordinates ``x + Z z``, without the
        rows that no free direction moves; bounds widened (by rounding) so that the point
        ``x_held`` (default ``x``, ``z = 0``), where they hold, is feasible."""
        if not hard.lo.shape[0]:
            d = self.n if Z is None else Z.shape[1]
            return np.zeros((0, d)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.intp)
        Gz = hard.G if Z is None else hard.G @ Z
        gx = hard.G @ x
        if Z is None:
            keep = np.arange(hard.lo.shape[0])
        else:
            rn = np.sqrt(np.einsum("ij,ij->i", Gz, Gz))
            keep = np.flatnonzero(rn > self.s.rank_tol * hard.norms)
            Gz, gx = Gz[keep], gx[keep]
        if x_held is None or x_held is x:
            gl = np.minimum(hard.lo[keep] - gx, 0.0)
            gu = np.maximum(hard.hi[keep] - gx, 0.0)
        else:
            dh = hard.G[keep] @ x_held - gx
            gl = np.minimum(hard.lo[keep] - gx, dh)
            gu = np.maximum(hard.hi[keep] - gx, dh)
        return Gz, gl, gu, keep

    def _assemble(
        self,
        k: int,
        name: str,
        x: FloatArray,
        Z: FloatArray | None,
        Az: FloatArray,
        e: FloatArray,
        lam2: float,
        Cz: FloatArray,
        cl: FloatArray,
        cu: FloatArray,
        Gz: FloatArray,
        gl: FloatArray,
        gu: FloatArray,
        keep: NDArray[np.intp],
    ) -> LevelQP:
        """The level's QP in ``y = (z, w)`` (see :mod:`hqp_dex.hqp.problem`)."""
        d = Az.shape[1]
        p = Cz.shape[0]
        q = Gz.shape[0]
        nv = d + p
        H = np.zeros((nv, nv))
        H[:d, :d] = Az.T @ Az
        if lam2:
            H[np.arange(d), np.arange(d)] += lam2
        H[np.arange(d, nv), np.arange(d, nv)] = 1.0
        g = np.zeros(nv)
        g[:d] = -(Az.T @ e)
        Cy = np.zeros((p + q, nv))
        Cy[:p, :d] = Cz
        Cy[np.arange(p), d + np.arange(p)] = -1.0
        Cy[p:, :d] = Gz
        return LevelQP(
            index=k,
            name=name,
            H=H,
            g=g,
            C=Cy,
            lower=np.concatenate((cl, gl)),
            upper=np.concatenate((cu, gu)),
            n_z=d,
            n_w=p,
            x0=x.copy(),
            Z=np.eye(self.n) if Z is None else Z,
            hard_rows=keep,
        )

    def _build(
        self,
        k: int,
        lv: Level,
        x: FloatArray,
        Z: FloatArray | None,
        hard: _Hard,
        Az: FloatArray,
        e: FloatArray,
        lam2: float,
        x_held: FloatArray | None = None,
    ) -> LevelQP:
        C = lv.C
        Cz = C if Z is None else C @ Z
        cx0 = C @ x
        Gz, gl, gu, keep = self._reduced_hard(hard, x, Z, x_held)
        return self._assemble(
            k, lv.name, x, Z, Az, e, lam2, Cz, lv.lower - cx0, lv.upper - cx0, Gz, gl, gu, keep
        )

    def _minimal_norm(
        self,
        x: FloatArray,
        Z: FloatArray | None,
        hard: _Hard,
        problems: list[LevelQP] | None,
    ) -> tuple[FloatArray, LevelRecord]:
        """Minimal-norm point of the final optimal set ``{x + Z z} ∩ {lo <= G x <= hi}``."""
        t0 = _perf()
        s = self.s
        d = self.n if Z is None else Z.shape[1]
        if d == 0:
            return x, LevelRecord("determined", "", _perf() - t0, 0, False, True, 0)
        Ztx = x if Z is None else Z.T @ x
        xn = x - (Ztx if Z is None else Z @ Ztx)
        qp: LevelQP | None = None
        if problems is not None:
            qp = self._final_qp(x, Z, hard, Ztx)
            problems.append(qp)
        if s.strategy == "auto" and hard.holds(xn, s.feas_tol):
            return xn, LevelRecord("least-squares", "", _perf() - t0, 1, False, True, d)
        Gz, gl, gu, _ = self._reduced_hard(hard, x, Z)
        eye = np.eye(d)
        tol_G = s.rank_tol * (float(np.max(hard.norms)) if hard.norms.size else 1.0)
        empty = np.zeros((0, d))
        none = np.zeros(0, dtype=bool)
        refined: Refined | None = None
        strategy, backend, iters, fallback, exact = "active-set", "", 0, False, True
        if s.strategy == "auto":
            g0 = -(Gz @ Ztx)
            refined = refine_level(
                eye,
                -Ztx,
                0.0,
                empty,
                np.zeros(0),
                np.zeros(0),
                Gz,
                gl,
                gu,
                none,
                none,
                g0 > gu + s.feas_tol,
                g0 < gl - s.feas_tol,
                tol_K=s.rank_tol,
                tol_G=tol_G,
                feas_tol=s.feas_tol,
                mu_tol=s.mu_tol,
                max_iter=s.max_refine,
            )
            iters = refined.iterations if refined is not None else s.max_refine
        if refined is None:
            if qp is None:
                qp = self._final_qp(x, Z, hard, Ztx)
            yq, duals, qit, backend, fallback = self._qp(qp, -1, np.zeros(d))
            strategy = "qp"
            iters += qit
            td = 1e-8 * max(1.0, float(np.max(np.abs(duals)))) if duals.size else 0.0
            refined = refine_level(
                eye,
                -Ztx,
                0.0,
                empty,
                np.zeros(0),
                np.zeros(0),
                Gz,
                gl,
                gu,
                none,
                none,
                duals > td,
                duals < -td,
                tol_K=s.rank_tol,
                tol_G=tol_G,
                feas_tol=s.feas_tol,
                mu_tol=s.mu_tol,
                max_iter=s.max_refine,
            )
            z = yq if refined is None else refined.z
            exact = refined is not None
        else:
            z = refined.z
        xz = x + (z if Z is None else Z @ z)
        return xz, LevelRecord(strategy, backend, _perf() - t0, iters, fallback, exact, d)

    def _final_qp(
        self, x: FloatArray, Z: FloatArray | None, hard: _Hard, Ztx: FloatArray
    ) -> LevelQP:
        d = self.n if Z is None else Z.shape[1]
        Gz, gl, gu, keep = self._reduced_hard(hard, x, Z)
        return LevelQP(
            index=-1,
            name="minimal norm",
            H=np.eye(d),
            g=Ztx.copy(),
            C=Gz,
            lower=gl,
            upper=gu,
            n_z=d,
            n_w=0,
            x0=x.copy(),
            Z=np.eye(self.n) if Z is None else Z,
            hard_rows=keep,
        )
