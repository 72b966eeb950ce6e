"""Solution of a hierarchy and its per-level diagnostics.

Only ``x`` is computed on the per-tick path; the slacks and the per-level reports are derived
from ``x`` and the levels the first time they are read (and cached), so that a control loop
that only needs ``x`` does not pay for them.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.cascade import LevelRecord
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.problem import LevelQP

FloatArray = NDArray[np.float64]

__all__ = ["HierarchySolution", "HierarchyStatus", "LevelReport"]


class HierarchyStatus(enum.Enum):
    """Outcome of a solve.

    Attributes:
        SATISFIED: Every level is met: all residuals and slacks are zero (to tolerance).
        LEAST_VIOLATION: The lexicographic optimum leaves at least one level unmet (conflicting
            or infeasible rows); ``x`` is the least-violation solution, level by level.
    """

    SATISFIED = "satisfied"
    LEAST_VIOLATION = "least_violation"


@dataclass(frozen=True, slots=True)
class LevelReport:
    """Diagnostics of one level at the solution.

    Attributes:
        index: Position in the hierarchy (0 = highest priority).
        name: Level name.
        residual_norm: ``sqrt(||A x - b||^2 + ||w||^2)``, the square root of the level
            objective, in the units of the rows.
        equality_residual_norm: ``||A x - b||``.
        slack_norm: ``||w||``, the violation of the inequality rows.
        satisfied: Whether every residual and slack is within ``satisfied_tol``.
        active: Indices of the inequality rows at one of their bounds or beyond it.
        violated: Indices of the inequality rows beyond a bound (non-zero slack).
        solve_time: Time spent on the level [s] (levels solved together, by a whole-hierarchy
            path, share their step's time).
        iterations: QP iterations plus equality-constrained solves spent on the level.
        backend: QP backend that solved the level (``""`` when no QP was needed).
        strategy: How the level was solved (see :class:`~hqp_dex.hqp.cascade.LevelRecord`).
        fallback: Whether the primary backend failed on this level and another one was used.
        exact: Whether the level's optimum was verified by its KKT conditions.
        dof: Free directions left after this level (``-1``: not tracked by the path).
    """

    index: int
    name: str
    residual_norm: float
    equality_residual_norm: float
    slack_norm: float
    satisfied: bool
    active: tuple[int, ...]
    violated: tuple[int, ...]
    solve_time: float
    iterations: int
    backend: str
    strategy: str
    fallback: bool
    exact: bool
    dof: int


class HierarchySolution:
    """Solution of :meth:`~hqp_dex.hqp.HierarchicalSolver.solve`.

    Attributes:
        x: Solution, shape ``(n,)``: lexicographically optimal, of minimal norm among the
            lexicographic optima (exactly so with zero damping).
        path: ``"equality"`` (equality fast path), ``"stacked-active-set"`` (active set on
            the stacked decomposition), ``"cascade"`` (level by level) or
            ``"daqp-hierarchical"``.
        solve_time: Wall time of the solve [s] (excluding these diagnostics).
        final: How the minimal-norm stage was solved (``None`` for whole-hierarchy paths).
        problems: Each level's QP followed by the minimal-norm stage's when the solver was
            built with ``keep_problems=True`` and the cascade ran, else ``None``.
        satisfied_tol: Absolute tolerance under which a residual or slack counts as zero.
    """

    def __init__(
        self,
        x: FloatArray,
        levels: Sequence[Level],
        records: Sequence[LevelRecord] | Callable[[], Sequence[LevelRecord]],
        *,
        path: str,
        solve_time: float,
        final: LevelRecord | None = None,
        problems: Sequence[LevelQP] | None = None,
        satisfied_tol: float = 1e-8,
    ) -> None:
        self.x = x
        self.path = path
        self.solve_time = solve_time
        self._records = records
        self.final = final
        self.problems = tuple(problems) if problems is not None else None
        self.satisfied_tol = satisfied_tol
        self._levels = tuple(levels)

    @cached_property
    def records(self) -> tuple[LevelRecord, ...]:
        """How each level was solved."""
        src = self._records
        return tuple(src() if callable(src) else src)

    @cached_property
    def slacks(self) -> tuple[FloatArray, ...]:
        """Per level, its equality residuals ``A x - b`` followed by its inequality slacks
        ``w = C x - clip(C x, lower, upper)``; shapes ``(m_k + p_k,)``."""
        return tuple(lv.slacks(self.x) for lv in self._levels)

    @property
    def hierarchy(self) -> tuple[Level, ...]:
        """The levels that were solved, highest priority first."""
        return self._levels

    @cached_property
    def levels(self) -> tuple[LevelReport, ...]:
        """Per-level diagnostics."""
        out = []
        tol = self.satisfied_tol
        for k, (lv, rec, s) in enumerate(zip(self._levels, self.records, self.slacks, strict=True)):
            r, w = s[: lv.m], s[lv.m :]
            if lv.p:
                cx = lv.C @ self.x
                at = (np.abs(cx - lv.lower) <= tol) | (np.abs(cx - lv.upper) <= tol)
                viol = np.abs(w) > tol
                active = tuple(int(i) for i in np.flatnonzero(at | viol))
                violated = tuple(int(i) for i in np.flatnonzero(viol))
            else:
                active = violated = ()
            out.append(
                LevelReport(
                    index=k,
                    name=lv.name,
                    residual_norm=float(np.sqrt(s @ s)),
                    equality_residual_norm=float(np.sqrt(r @ r)),
                    slack_norm=float(np.sqrt(w @ w)),
                    satisfied=bool(s.size == 0 or np.max(np.abs(s)) <= tol),
                    active=active,
                    violated=violated,
                    solve_time=rec.time,
                    iterations=rec.iterations,
                    backend=rec.backend,
                    strategy=rec.strategy,
                    fallback=rec.fallback,
                    exact=rec.exact,
                    dof=rec.dof,
                )
            )
        return tuple(out)

    @property
    def residual_norms(self) -> FloatArray:
        """Per-level ``sqrt(||A x - b||^2 + ||w||^2)``, shape ``(levels,)``."""
        return np.array([rep.residual_norm for rep in self.levels])

    @property
    def status(self) -> HierarchyStatus:
        """:attr:`HierarchyStatus.SATISFIED` if every level is met, else
        :attr:`HierarchyStatus.LEAST_VIOLATION`."""
        if all(rep.satisfied for rep in self.levels):
            return HierarchyStatus.SATISFIED
        return HierarchyStatus.LEAST_VIOLATION

    @property
    def fallback(self) -> bool:
        """Whether any level (or the minimal-norm stage) needed a fallback backend."""
        recs = (*self.records, self.final) if self.final is not None else self.records
        return any(r.fallback for r in recs)

    @property
    def exact(self) -> bool:
        """Whether every level's optimum was verified by its KKT conditions."""
        recs = (*self.records, self.final) if self.final is not None else self.records
        return all(r.exact for r in recs)

    def __repr__(self) -> str:
        return (
            f"HierarchySolution(status={self.status.value}, path={self.path!r}, "
            f"residual_norms={np.array2string(self.residual_norms, precision=3)}, "
            f"solve_time={self.solve_time * 1e6:.1f} us)"
        )
