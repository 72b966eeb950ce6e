"""Solution of a hierarchy and its per-level diagnostics.

Only ``x`` is computed on the per-tick path; everything else is derived from ``x`` and the
levels the first time it is read (and cached), so that a control loop that only needs ``x``
does not pay for it. The common reads are cheap: :attr:`~HierarchySolution.status`,
:attr:`~HierarchySolution.met`, :attr:`~HierarchySolution.unmet` and the per-level norms come
from one pass over the stacked rows (one matrix-vector product per kind of row, then one
compiled loop), a few microseconds on case-size hierarchies; only the full per-level reports
(:attr:`~HierarchySolution.levels`: active and violated rows, per-level timings) cost more.

>>> import numpy as np
>>> from hqp_dex.hqp import Level, solve_hierarchy
>>> limits = Level(C=np.eye(2), lower=[-1, -1], upper=[1, 1], name="limits")
>>> reach = Level(A=[[1.0, 0.0]], b=[3.0], name="reach")
>>> sol = solve_hierarchy([limits, reach], 2)
>>> sol.met, [(u.index, u.name, round(u.residual, 6)) for u in sol.unmet]
((True, False), [(1, 'reach', 2.0)])
>>> print(sol.summary())
least_violation: 1 of 2 levels unmet
level 0 'limits' met
level 1 'reach' unmet: residual 2
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp.cascade import LevelRecord
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.problem import LevelQP

FloatArray = NDArray[np.float64]

__all__ = ["HierarchySolution", "HierarchyStatus", "LevelReport", "UnmetLevel"]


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
class UnmetLevel:
    """A level the solution does not meet, and by how much.

    Attributes:
        index: Position in the hierarchy (0 = highest priority).
        name: Level name (``""`` when it has none).
        residual: ``||A x - b||``, the norm of the equality residuals, in the units of the
            level's equality rows (e.g. [m] for a position task, [m/s] for a velocity one).
        slack: ``||w||``, the norm of the slacks of the inequality rows (how far ``C x`` is
            beyond its bounds), in the units of the level's inequality rows.
    """

    index: int
    name: str
    residual: float
    slack: float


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

    A level is *met* when every one of its equality residuals ``A x - b`` and inequality
    slacks ``w = C x - clip(C x, lower, upper)`` is within ``satisfied_tol`` in absolute
    value; norms and tolerances are in the units of the level's rows. ``str(solution)`` is
    :meth:`summary`.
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
    def _norms(self) -> tuple[FloatArray, FloatArray, FloatArray, tuple[bool, ...]]:
        """Per level: ``||A x - b||``, ``||w||``, ``sqrt(||A x - b||^2 + ||w||^2)`` (read-only
        arrays, shape ``(levels,)``) and whether it is met; one pass over the stacked rows."""
        out = _level_norms(self._levels, self.x, self.satisfied_tol)
        out.setflags(write=False)
        met = tuple([v != 0.0 for v in out[3].tolist()])
        return out[0], out[1], out[2], met

    @cached_property
    def levels(self) -> tuple[LevelReport, ...]:
        """Per-level diagnostics (the full reports; :attr:`met`, :attr:`unmet` and the norm
        arrays are cheaper when that is all that is needed)."""
        out = []
        tol = self.satisfied_tol
        eq, sl, total, met = self._norms
        for k, (lv, rec) in enumerate(zip(self._levels, self.records, strict=True)):
            if lv.p:
                cx = lv.C @ self.x
                w = cx - np.clip(cx, lv.lower, lv.upper)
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
                    residual_norm=float(total[k]),
                    equality_residual_norm=float(eq[k]),
                    slack_norm=float(sl[k]),
                    satisfied=met[k],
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
        """Per-level ``sqrt(||A x - b||^2 + ||w||^2)``, shape ``(levels,)``, in the units of
        the level's rows (read-only)."""
        return self._norms[2]

    @property
    def equality_residual_norms(self) -> FloatArray:
        """Per-level ``||A x - b||``, shape ``(levels,)``, in the units of the level's
        equality rows (0 for a level without any; read-only)."""
        return self._norms[0]

    @property
    def slack_norms(self) -> FloatArray:
        """Per-level ``||w||``, the violation of the inequality rows, shape ``(levels,)``, in
        their units (0 for a level without any; read-only)."""
        return self._norms[1]

    @property
    def met(self) -> tuple[bool, ...]:
        """Per level, whether every residual and slack is within ``satisfied_tol``."""
        return self._norms[3]

    @cached_property
    def unmet(self) -> tuple[UnmetLevel, ...]:
        """The levels not met, highest priority first, with the norms of their residuals and
        slacks (in the units of their rows); empty when every level is met."""
        eq, sl, _, met = self._norms
        return tuple(
            UnmetLevel(k, lv.name, float(eq[k]), float(sl[k]))
            for k, lv in enumerate(self._levels)
            if not met[k]
        )

    @property
    def status(self) -> HierarchyStatus:
        """:attr:`HierarchyStatus.SATISFIED` if every level is met, else
        :attr:`HierarchyStatus.LEAST_VIOLATION`."""
        if all(self._norms[3]):
            return HierarchyStatus.SATISFIED
        return HierarchyStatus.LEAST_VIOLATION

    def summary(self) -> str:
        """The status, then one line per level: met, or unmet with the norms of its
        residuals and slacks, in the units of its rows, e.g.::

            least_violation: 1 of 3 levels unmet
            level 0 'limits' met
            level 1 'ee' met
            level 2 'posture' unmet: residual 1.48
        """
        eq, sl, _, met = self._norms
        tol = self.satisfied_tol
        unmet = met.count(False)
        lines = [f"{self.status.value}: {unmet} of {len(met)} levels unmet"]
        for k, lv in enumerate(self._levels):
            label = f"level {k} {lv.name!r}" if lv.name else f"level {k}"
            if met[k]:
                lines.append(f"{label} met")
                continue
            r, w = float(eq[k]), float(sl[k])
            # an unmet level has an entry beyond tol (or NaN), so one of its norms is too
            parts = []
            if not r <= tol:
                parts.append(f"residual {r:.3g}")
            if not w <= tol or not parts:
                parts.append(f"slack {w:.3g}")
            lines.append(f"{label} unmet: {', '.join(parts)}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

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


# ----------------------------------------------------------------------------- norms
_EMPTY = np.zeros(0)
_OFFSETS: dict[tuple[tuple[int, int], ...], NDArray[np.int64]] = {}


def _level_norms(levels: Sequence[Level], x: FloatArray, tol: float) -> FloatArray:
    """Per level ``k``: ``||A_k x - b_k||``, ``||w_k||``, their root sum of squares and
    ``1.0`` if met (else ``0.0``), as the rows of a ``(4, levels)`` array: the equality rows
    of all levels then their inequality rows, stacked, one product with ``x``, then one
    compiled loop over the rows (``_segment_norms``)."""
    signature = tuple([(lv.m, lv.p) for lv in levels])
    off = _OFFSETS.get(signature)
    if off is None:
        a = [0]
        for m, _ in signature:
            a.append(a[-1] + m)
        c = [a[-1]]  # the inequality rows come after every equality row
        for _, p in signature:
            c.append(c[-1] + p)
        off = np.array([a, c], dtype=np.int64)
        if len(_OFFSETS) < 1024:
            _OFFSETS[signature] = off
    rows = [lv.A for lv in levels if lv.m]
    targets = [lv.b for lv in levels if lv.m]  # then the lower bounds
    ineq = [lv for lv in levels if lv.p]
    rows += [lv.C for lv in ineq]
    targets += [lv.lower for lv in ineq]
    if len(rows) > 1:
        y, t = np.concatenate(rows) @ x, np.concatenate(targets)
    elif rows:
        y, t = rows[0] @ x, targets[0]
    else:
        y = t = _EMPTY
    if len(ineq) > 1:
        up = np.concatenate([lv.upper for lv in ineq])
    else:
        up = ineq[0].upper if ineq else _EMPTY
    norms = _SEGMENT_NORMS[0] if _SEGMENT_NORMS else _compile_segment_norms()
    out = np.empty((4, len(signature)))
    norms(y, t, up, off[0], off[1], float(tol), out)
    return out


def _segment_norms(
    y: FloatArray,
    t: FloatArray,
    up: FloatArray,
    a_off: NDArray[np.int64],
    c_off: NDArray[np.int64],
    tol: float,
    out: FloatArray,
) -> None:
    """Per level ``k``: the norm of the residuals ``y - t`` of its equality rows
    ``a_off[k]:a_off[k + 1]`` and of the slacks ``y - clip(y, t, up)`` of its inequality rows
    ``c_off[k]:c_off[k + 1]`` (``t`` their lower bounds there, ``up[i - c_off[0]]`` their
    upper ones), their root sum of squares, and whether every entry of both is within
    ``tol`` (``1.0``/``0.0``; NaN is not), into the rows of ``out`` ``(4, levels)``;
    compiled by ``_compile_segment_norms``."""
    first = c_off[0]
    for k in range(a_off.shape[0] - 1):
        met = True
        r2 = 0.0
        for i in range(a_off[k], a_off[k + 1]):
            r = y[i] - t[i]
            r2 += r * r
            met = met and abs(r) <= tol
        w2 = 0.0
        for i in range(c_off[k], c_off[k + 1]):
            c = y[i]
            u = up[i - first]
            if c > u:
                w = c - u
            elif c < t[i]:
                w = c - t[i]
            elif c == c:
                w = 0.0
            else:
                w = c  # NaN
            w2 += w * w
            met = met and abs(w) <= tol
        out[0, k] = math.sqrt(r2)
        out[1, k] = math.sqrt(w2)
        out[2, k] = math.sqrt(r2 + w2)
        out[3, k] = 1.0 if met else 0.0


NormsFn = Callable[
    [FloatArray, FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64], float, FloatArray],
    None,
]
_SEGMENT_NORMS: list[NormsFn] = []


def _compile_segment_norms() -> NormsFn:
    """``_segment_norms`` compiled (or loaded from numba's cache) once per process, for
    one signature that takes any layout of float64 arrays (no other specialisation)."""
    import numba
    from numba import types

    vec = types.Array(types.float64, 1, "A", readonly=True)
    idx = types.Array(types.int64, 1, "A", readonly=True)
    out = types.Array(types.float64, 2, "C")
    sig = types.void(vec, vec, vec, idx, idx, types.float64, out)
    fn: NormsFn = numba.njit(sig, cache=True, nogil=True)(_segment_norms)
    if not _SEGMENT_NORMS:
        _SEGMENT_NORMS.append(fn)
    return _SEGMENT_NORMS[0]
