"""The hierarchical solver: exact lexicographic priorities with inequalities at any level.

:class:`HierarchicalSolver` is the stateful object of the control loop (built once, reused
every tick: it keeps the QP objects of its backends and the active sets of the last solve as
warm starts); :func:`solve_hierarchy` is the one-shot convenience over it.

Which path solves a hierarchy (all give the same ``x`` with zero damping; the solution's
``path`` says which one ran):

1. ``"equality"`` (no level has inequality rows) and ``"stacked-active-set"`` (inequalities
   that all hold at the solution): one orthogonal decomposition of the stacked rows
   (:mod:`~hqp_dex.hqp.nullspace`), with the active inequality rows found by a primal
   active-set method that first tries the previous call's active set (and, with
   ``daqp_guess=True``, DAQP's), every result KKT-verified
   (:mod:`~hqp_dex.hqp.stacked_active_set`). Used with ``strategy="auto"`` and zero damping
   when the stacked rows are independent; otherwise, or when a level is left with a non-zero
   slack, the cascade takes over.
2. ``"cascade"``: the cascade of QPs level by level (:mod:`~hqp_dex.hqp.cascade`), which
   handles everything else (rank-deficient or duplicated rows, violated inequalities, damping).
3. ``"daqp-hierarchical"`` with ``solver="daqp-hierarchical"``: DAQP's own hierarchical mode,
   with its own semantics (:mod:`~hqp_dex.hqp.daqp_backend`); falls back to 1–2 on failure.

Damping (Levenberg–Marquardt, per level): level ``k`` minimises
``||A_k x - b_k||^2 + ||w_k||^2 + lambda_k^2 ||x - x_{k-1}||^2`` over the directions left free
by the levels above, i.e. its step is the damped least-squares ``(A_k Z)^T ((A_k Z)(A_k Z)^T +
lambda^2 I)^{-1} (b_k - A_k x_{k-1})`` in the null-space coordinates (Nakamura & Hanafusa
1986; Chiaverini 1997). Lower levels then keep the level's (damped) residual fixed, so that
strict priority still holds; the level's own residual is no longer minimal, which is the
purpose (bounded steps near singular tasks). ``lambda = 0`` is exact.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import ShapeError, UnknownSolverError
from hqp_dex.hqp.backends import LevelBackend, available_level_solvers, make_backend
from hqp_dex.hqp.cascade import Cascade, CascadeSettings, LevelRecord
from hqp_dex.hqp.daqp_backend import DaqpHierarchical, daqp_available
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.problem import LevelQP
from hqp_dex.hqp.solution import HierarchySolution
from hqp_dex.hqp.stacked_active_set import StackedActiveSet, StackedOutcome

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_FALLBACKS", "HierarchicalSolver", "available_solvers", "solve_hierarchy"]

#: Backends tried, in order, when the primary one fails on a level (those installed).
DEFAULT_FALLBACKS: tuple[str, ...] = ("clarabel", "proxsuite", "piqp")

STRATEGIES = ("auto", "cascade", "qp")

_perf = time.perf_counter


def available_solvers() -> tuple[str, ...]:
    """Names accepted as ``solver=``: the installed level backends (``"proxsuite"``, then the
    qpsolvers ones) and ``"daqp-hierarchical"`` when DAQP is installed."""
    names = available_level_solvers()
    return (*names, "daqp-hierarchical") if daqp_available() else names


class HierarchicalSolver:
    """Stateful lexicographic (hierarchical) least-squares solver for ``n`` variables.

    Args:
        n: Number of variables (e.g. joint velocities [rad/s]).
        solver: QP backend of the cascade: ``"proxsuite"`` (native dense API, default), any
            qpsolvers backend name, or ``"daqp-hierarchical"`` (DAQP's hierarchical mode for
            the whole hierarchy; its cascade fallback uses proxsuite).
        damping: Default Levenberg–Marquardt damping ``lambda >= 0`` of every level (a
            level's own ``damping`` overrides it); 0 is exact.
        strategy: ``"auto"``: fast paths first (the stacked decomposition with its active
            set, then the cascade with damped least-squares steps and active-set refinement),
            a QP only where needed. ``"cascade"``: the cascade with those shortcuts, without
            the stacked path. ``"qp"``: the plain cascade, one QP per level on the backend.
            All give the same result (to rounding); they differ in speed.
        fallback: Backends tried when the primary one fails on a level; default: those of
            :data:`DEFAULT_FALLBACKS` that are installed, minus the primary.
        solver_settings: Settings passed to the primary backend (proxsuite attribute names,
            qpsolvers keyword arguments, or ``daqp.solve`` keyword arguments).
        rank_tol: Relative singular-value tolerance below which a direction of a task counts
            as dependent on the tasks above.
        feasibility_tol: Tolerance on inequality rows, in their units.
        satisfied_tol: Tolerance under which residuals and slacks count as zero in the
            diagnostics.
        keep_problems: Keep each level's QP (:class:`~hqp_dex.hqp.problem.LevelQP`) in the
            solution; this forces the cascade path.
        warm_start: Warm-start from the previous solve (active sets, QP objects). Warm starts
            change the work done, never the result.
        daqp_guess: Take the active set of the stacked path from DAQP's hierarchical mode
            (fast, compiled) before verifying it, and correcting it if needed, with this
            package's exact KKT conditions: the semantics stay this package's, DAQP only
            speeds up the search when many limits bind (requires daqp).

    Raises:
        UnknownSolverError: ``solver`` (or a fallback) is not installed; lists those that are.
        ValueError: ``n < 1``, negative damping, unknown strategy.
    """

    def __init__(
        self,
        n: int,
        *,
        solver: str = "proxsuite",
        damping: float = 0.0,
        strategy: str = "auto",
        fallback: Sequence[str] | None = None,
        solver_settings: Mapping[str, Any] | None = None,
        rank_tol: float = 1e-10,
        feasibility_tol: float = 1e-9,
        satisfied_tol: float = 1e-8,
        keep_problems: bool = False,
        warm_start: bool = True,
        daqp_guess: bool = False,
    ) -> None:
        if int(n) != n or n < 1:
            raise ValueError(f"n should be a positive integer but got {n!r}")
        if not (math.isfinite(damping) and damping >= 0.0):
            raise ValueError(f"damping should be finite and >= 0 but got {damping!r}")
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy should be one of {list(STRATEGIES)} but got {strategy!r}")
        valid = available_solvers()
        if solver not in valid:
            raise UnknownSolverError(solver, valid)
        self.n = int(n)
        self.solver = solver
        self.damping = float(damping)
        self.strategy = strategy
        self.keep_problems = keep_problems
        self.warm_start = warm_start
        self.satisfied_tol = satisfied_tol
        self._daqp: DaqpHierarchical | None = None
        self._guesser: DaqpHierarchical | None = None
        if daqp_guess:
            if not daqp_available():
                raise UnknownSolverError("daqp-hierarchical", valid)
            self._guesser = DaqpHierarchical(self.n)
        if solver == "daqp-hierarchical":
            self._daqp = DaqpHierarchical(self.n, solver_settings)
            primary = "proxsuite"
            primary_settings: Mapping[str, Any] | None = None
        else:
            primary = solver
            primary_settings = solver_settings
        levels_valid = available_level_solvers()
        if fallback is None:
            fallback = [b for b in DEFAULT_FALLBACKS if b in levels_valid and b != primary]
        backends = [make_backend(primary, primary_settings, valid=valid)]
        backends += [make_backend(b, valid=valid) for b in fallback if b != primary]
        self._backends = backends
        settings = CascadeSettings(
            rank_tol=rank_tol,
            feas_tol=feasibility_tol,
            strategy="qp" if strategy == "qp" else "auto",
            keep_problems=keep_problems,
        )
        self._cascade = Cascade(self.n, backends, self.damping, settings)
        self._stacked = StackedActiveSet(self.n, rank_tol=rank_tol, feas_tol=feasibility_tol)

    @property
    def level_backends(self) -> tuple[LevelBackend, ...]:
        """The cascade's backend objects, primary first (for inspection)."""
        return tuple(self._backends)

    @property
    def backends(self) -> tuple[str, ...]:
        """Names of the cascade's backends, primary first, then the fallbacks."""
        return tuple(b.name for b in self._backends)

    def reset(self) -> None:
        """Forget warm starts and cached QP objects."""
        for b in self._backends:
            b.reset()
        self._stacked.reset()

    def _check(self, levels: Sequence[Level]) -> None:
        n = self.n
        for k, lv in enumerate(levels):
            if not isinstance(lv, Level):
                raise TypeError(f"levels[{k}] should be a Level but got {type(lv).__name__}")
            if lv.n != n:
                name = lv.name or f"levels[{k}]"
                which, rows = ("A", lv.m) if lv.m or not lv.p else ("C", lv.p)
                raise ShapeError(f"{name}.{which}", (rows, n), (rows, lv.n))

    def solve(self, levels: Sequence[Level]) -> HierarchySolution:
        """Solve the hierarchy ``levels`` (highest priority first).

        Returns:
            The solution: ``x`` (shape ``(n,)``), per-level slacks and diagnostics. An
            unsatisfiable level is not an error: its least-violation solution is returned and
            the solution's status is ``LEAST_VIOLATION``.

        Raises:
            ShapeError: a level's number of columns is not ``n``.
            TypeError: an element of ``levels`` is not a :class:`Level`.
            SolverError: every backend failed on some level (the error carries the level QP).
        """
        t0 = _perf()
        self._check(levels)
        if not self.warm_start:
            self.reset()
        fallback = False
        if self._daqp is not None:
            out = self._daqp.solve(levels)
            if out.x is not None:
                rec = LevelRecord(
                    "daqp-hierarchical", "daqp", 0.0, out.iterations, False, False, -1
                )
                dt = _perf() - t0
                recs = [rec._replace(time=dt)] * len(levels)
                return HierarchySolution(
                    out.x,
                    levels,
                    recs,
                    path="daqp-hierarchical",
                    solve_time=dt,
                    satisfied_tol=self.satisfied_tol,
                )
            fallback = True
        if self.strategy == "auto" and not self.keep_problems and self._undamped(levels):
            guesser = self._guesser
            guess = (lambda: guesser.solve(levels).x) if guesser is not None else None
            st = self._stacked.solve(levels, warm=self.warm_start, guess=guess)
            if st is not None:
                dt = _perf() - t0
                path = "stacked-active-set" if any(lv.p for lv in levels) else "equality"

                def stacked_records() -> list[LevelRecord]:
                    return self._stacked_records(levels, st, path, dt, fallback)

                return HierarchySolution(
                    st.x,
                    levels,
                    stacked_records,
                    path=path,
                    solve_time=dt,
                    satisfied_tol=self.satisfied_tol,
                )
        res = self._cascade.run(levels)
        recs = res.records
        if fallback:
            recs = [r._replace(fallback=True) for r in recs]
        return HierarchySolution(
            res.x,
            levels,
            recs,
            path="cascade",
            solve_time=_perf() - t0,
            final=res.final,
            problems=res.problems,
            satisfied_tol=self.satisfied_tol,
        )

    def build(self, levels: Sequence[Level]) -> tuple[LevelQP, ...]:
        """The QP of every level that still has free directions (then of the minimal-norm
        stage, unless no direction is left) of the cascade on ``levels``, for inspection.

        The QP of level ``k`` depends on the solution of the levels above (its point ``x_0``,
        null-space basis ``Z`` and constraint rows), so building them runs the cascade; the
        hierarchy is solved as a side effect (the warm starts are updated).
        """
        self._check(levels)
        settings = CascadeSettings(
            rank_tol=self._cascade.s.rank_tol,
            feas_tol=self._cascade.s.feas_tol,
            strategy=self._cascade.s.strategy,
            keep_problems=True,
        )
        res = Cascade(self.n, self._backends, self.damping, settings).run(levels)
        return tuple(res.problems or ())

    def _undamped(self, levels: Sequence[Level]) -> bool:
        if self.damping:
            return all(lv.damping == 0.0 for lv in levels)
        return all(not lv.damping for lv in levels)

    def _stacked_records(
        self,
        levels: Sequence[Level],
        st: StackedOutcome,
        path: str,
        dt: float,
        fallback: bool,
    ) -> list[LevelRecord]:
        """Records of a stacked solve; ``dof`` counts the equality rows and held inequality
        rows down to each level (the stacked rows are independent)."""
        held = [0] * len(levels)
        for k, _ in st.held:
            held[k] += 1
        recs = []
        used = 0
        for k, lv in enumerate(levels):
            used += lv.m + held[k]
            recs.append(
                LevelRecord(path, "", dt, st.iterations, fallback, True, max(0, self.n - used))
            )
        return recs


def solve_hierarchy(
    levels: Sequence[Level],
    n: int,
    *,
    solver: str = "proxsuite",
    damping: float = 0.0,
    **options: Any,
) -> HierarchySolution:
    """Solve a hierarchy once (a fresh :class:`HierarchicalSolver`; in a loop, keep one).

    Args:
        levels: The levels, highest priority first.
        n: Number of variables.
        solver: Backend name (see :func:`available_solvers`).
        damping: Default Levenberg–Marquardt damping of the levels (0 is exact).
        **options: Other keyword options of :class:`HierarchicalSolver`.
    """
    return HierarchicalSolver(n, solver=solver, damping=damping, **options).solve(levels)
