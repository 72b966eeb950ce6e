"""The hierarchical solver: exact lexicographic priorities with inequalities at any level.

:class:`HierarchicalSolver` is the stateful object of the control loop (built once, reused
every tick: it keeps the QP objects of its backends and the active sets of the last solve as
warm starts); :func:`solve_hierarchy` is the one-shot convenience over it.

Which path solves a hierarchy (all give the same ``x``; the solution's ``path`` says which one
ran):

1. ``"equality"`` (no level has inequality rows) and ``"stacked-active-set"``: one orthogonal
   decomposition of the stacked rows with the active inequality rows found by a primal
   active set over the whole hierarchy, every result KKT-verified. Two kernels, tried in
   this order with ``strategy="auto"``:

   * the regular one (:mod:`~hqp_dex.hqp.stacked_active_set`): independent stacked rows,
     every inequality row holding at the solution, no damping; it updates its decomposition
     row by row (Givens rotations) as the working set changes, and first tries the previous
     call's active set (and, with ``daqp_guess=True``, DAQP's);
   * the general one (:mod:`~hqp_dex.hqp.hcod`): a rank-revealing decomposition per level,
     so that rows dependent on the rows above (repeated rows, the same row in two levels,
     a level asking more than the bounds held above allow) and levels left with a non-zero
     slack stay on this path; two-sided rows with ``lower == upper`` are equalities; damped
     levels are solved within the decomposition. Damped hierarchies go to it directly; an
     undamped hierarchy that it solved keeps going to it first (the regular kernel is tried
     again every few solves, and when the sizes change).

2. ``"cascade"``: the cascade of QPs level by level (:mod:`~hqp_dex.hqp.cascade`), the exact
   fallback when neither kernel can verify a solution (an iteration limit, a damped level
   whose own minimiser leaves the working set), and the path of ``strategy="cascade"`` and
   ``"qp"`` and of ``keep_problems=True``.
3. ``"daqp-hierarchical"`` with ``solver="daqp-hierarchical"``: DAQP's own hierarchical mode,
   with its own semantics (:mod:`~hqp_dex.hqp.daqp_backend`); falls back to 1–2 on failure.

The damped lexicographic problem (Levenberg–Marquardt damping ``lambda_k``, per level): level
``k`` minimises

    ``||A_k x - b_k||^2 + ||w_k||^2 + lambda_k^2 ||x||^2``

over the optimal set ``F_{k-1}`` of the levels above; the levels below keep the level's rows
``A_k x`` and slacks ``w_k`` at the values of that (unique) minimiser ``x_k``, and the
inequality rows of the levels above that are active at ``x_k`` with a strictly positive
multiplier at their bound: ``F_k`` is the subset of ``F_{k-1}`` where all of these hold. (On
an undamped level the last condition holds by itself: every optimum of a convex level keeps
its strictly active rows active. On a damped one it is part of the definition: without it,
no single active set would represent the solution, and a level below could undo what the
damped level holds.) Over the affine part of ``F_{k-1}``,
``||x||^2`` is ``||x - x_{k-1}||^2`` plus a constant, with ``x_{k-1}`` the point of minimal
norm of the levels above: on equality levels the step is the damped least squares
``(A_k Z)^T ((A_k Z)(A_k Z)^T + lambda^2 I)^{-1} (b_k - A_k x_{k-1})`` in the null-space
coordinates (Nakamura & Hanafusa 1986; Chiaverini 1997). Strict priority still holds; the
level's own residual is no longer minimal, which is the purpose (bounded steps near singular
tasks); where the level's task is out of reach, its step vanishes at the point where the
gradient of its residual does (``A_k^T (A_k x - b_k) = 0``), so that a damped control loop
comes to rest there instead of oscillating. ``lambda = 0`` is the undamped problem.
"""

from __future__ import annotations

import inspect
import threading
import time
from collections.abc import Hashable, Iterable, Mapping, Sequence
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex._validation import as_count, as_flag, as_real
from hqp_dex.exceptions import (
    InvalidArgumentError,
    InvalidArgumentTypeError,
    ShapeError,
    UnknownSolverError,
)
from hqp_dex.hqp.backends import LazyBackend, LevelBackend, available_level_solvers, lazy_backend
from hqp_dex.hqp.cascade import Cascade, CascadeSettings, LevelRecord
from hqp_dex.hqp.daqp_backend import DaqpHierarchical, daqp_available
from hqp_dex.hqp.hcod import HcodActiveSet
from hqp_dex.hqp.level import Level, as_levels
from hqp_dex.hqp.problem import LevelQP
from hqp_dex.hqp.solution import HierarchySolution
from hqp_dex.hqp.stacked_active_set import StackedActiveSet, StackedOutcome

FloatArray = NDArray[np.float64]

__all__ = ["DEFAULT_FALLBACKS", "HierarchicalSolver", "available_solvers", "solve_hierarchy"]

#: Backends tried, in order, when the primary one fails on a level (those installed).
DEFAULT_FALLBACKS: tuple[str, ...] = ("clarabel", "proxsuite", "piqp")

STRATEGIES = ("auto", "cascade", "qp")

_perf = time.perf_counter

#: While the general stacked path solves a hierarchy that the regular one could not, the
#: regular one is tried again every this many solves (it is faster when it applies).
_RETRY_REGULAR = 32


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
        UnknownSolverError: ``solver`` (or a fallback) is not installed (or not a name);
            lists those that are.
        InvalidArgumentError: ``n < 1``; NaN, infinite or negative ``damping``; unknown
            ``strategy``; NaN, infinite or non-positive ``rank_tol``, ``feasibility_tol`` or
            ``satisfied_tol``.
        InvalidArgumentTypeError: ``n`` not an integer (``2.5``, ``2.0``; a bool is not
            one); a tolerance or ``damping`` not a real number; ``fallback`` not a sequence
            of names (a single string is not); ``solver_settings`` not a mapping;
            ``keep_problems``, ``warm_start`` or ``daqp_guess`` not a bool.

    Every one of these derives from :class:`~hqp_dex.exceptions.HqpDexError` and names the
    argument; :class:`~hqp_dex.exceptions.InvalidArgumentError` is a ``ValueError``,
    :class:`~hqp_dex.exceptions.InvalidArgumentTypeError` also a ``TypeError``, and
    :class:`~hqp_dex.exceptions.UnknownSolverError` a ``KeyError``. Building a solver sets
    no QP backend up: the cascade's backends are set up when it first needs them
    (:class:`~hqp_dex.hqp.backends.LazyBackend`), so that the paths without a QP never pay
    for them.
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
        n = as_count("n", n)
        damping = as_real("damping", damping)
        if not isinstance(strategy, str) or strategy not in STRATEGIES:
            raise InvalidArgumentError("strategy", f"one of {list(STRATEGIES)}", strategy)
        valid = available_solvers()
        if not isinstance(solver, str) or solver not in valid:
            raise UnknownSolverError(solver, valid)
        if fallback is not None:
            fallback = _names("fallback", fallback)
        if solver_settings is not None and not isinstance(solver_settings, Mapping):
            raise InvalidArgumentTypeError(
                "solver_settings", "a mapping of setting names to values, or None", solver_settings
            )
        rank_tol = as_real("rank_tol", rank_tol, positive=True)
        feasibility_tol = as_real("feasibility_tol", feasibility_tol, positive=True)
        satisfied_tol = as_real("satisfied_tol", satisfied_tol, positive=True)
        keep_problems = as_flag("keep_problems", keep_problems)
        warm_start = as_flag("warm_start", warm_start)
        daqp_guess = as_flag("daqp_guess", daqp_guess)
        self.n = n
        self.solver = solver
        self.damping = damping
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
        # set up at their first solve: the paths that need no QP never pay for them
        backends: list[LevelBackend] = [lazy_backend(primary, primary_settings, valid=valid)]
        backends += [lazy_backend(b, valid=valid) for b in fallback if b != primary]
        self._backends = backends
        settings = CascadeSettings(
            rank_tol=rank_tol,
            feas_tol=feasibility_tol,
            strategy="qp" if strategy == "qp" else "auto",
            keep_problems=keep_problems,
        )
        self._cascade = Cascade(self.n, backends, self.damping, settings)
        self._stacked = StackedActiveSet(self.n, rank_tol=rank_tol, feas_tol=feasibility_tol)
        self._general = HcodActiveSet(self.n, rank_tol=rank_tol, feas_tol=feasibility_tol)
        self._prefer_general: tuple[tuple[int, int], ...] | None = None
        self._ticks = 0

    @property
    def level_backends(self) -> tuple[LevelBackend, ...]:
        """The cascade's backend objects, primary first (for inspection; those not set up
        yet are set up now)."""
        return tuple(b.backend if isinstance(b, LazyBackend) else b for b in self._backends)

    @property
    def backends(self) -> tuple[str, ...]:
        """Names of the cascade's backends, primary first, then the fallbacks."""
        return tuple(b.name for b in self._backends)

    def reset(self) -> None:
        """Forget warm starts and cached QP objects: the next solve does what a newly built
        solver's first solve would, with the same result (:func:`solve_hierarchy`'s reused
        solvers rely on it)."""
        for b in self._backends:
            b.reset()
        self._stacked.reset()
        self._general.reset()
        self._prefer_general = None
        self._ticks = 0

    def _check(self, levels: Sequence[Level]) -> None:
        n = self.n
        for k, lv in enumerate(levels):
            if not isinstance(lv, Level):
                raise InvalidArgumentTypeError(f"levels[{k}]", "a Level", lv)
            if lv.n != n:
                name = lv.name or f"levels[{k}]"
                which, rows = ("A", lv.m) if lv.m or not lv.p else ("C", lv.p)
                raise ShapeError(f"{name}.{which}", (rows, n), (rows, lv.n))

    def solve(self, levels: Iterable[Level]) -> HierarchySolution:
        """Solve the hierarchy ``levels`` (highest priority first).

        Args:
            levels: The levels: a list, a tuple or any other iterable (a generator is read
                once, into a tuple).

        Returns:
            The solution: ``x`` (shape ``(n,)``), per-level slacks and diagnostics. An
            unsatisfiable level is not an error: its least-violation solution is returned and
            the solution's status is ``LEAST_VIOLATION`` (:attr:`HierarchySolution.unmet
            <hqp_dex.hqp.HierarchySolution.unmet>` says which levels, by how much).

        Raises:
            InvalidArgumentTypeError: ``levels`` is not iterable, or one of its elements is
                not a :class:`Level` (the message gives its index and type).
            ShapeError: a level's number of columns is not ``n``.
            SolverError: every backend failed on some level (the error carries the level QP).
        """
        t0 = _perf()
        levels = as_levels(levels)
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
        if self.strategy == "auto" and not self.keep_problems:
            lams = self._dampings(levels)
            signature = tuple((lv.m, lv.p) for lv in levels)
            st: StackedOutcome | None = None
            if lams is None:
                self._ticks += 1
                if self._prefer_general != signature or not self._ticks % _RETRY_REGULAR:
                    guesser = self._guesser
                    guess = (lambda: guesser.solve(levels).x) if guesser is not None else None
                    st = self._stacked.solve(levels, warm=self.warm_start, guess=guess)
            if st is None:
                st = self._general.solve(levels, lams, self.warm_start, signature)
                if lams is None:
                    self._prefer_general = signature if st is not None else None
            if st is not None:
                dt = _perf() - t0
                path = "stacked-active-set" if any(p for _, p in signature) else "equality"
                outcome = st

                def stacked_records() -> list[LevelRecord]:
                    return self._stacked_records(levels, outcome, path, dt, fallback)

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

    def build(self, levels: Iterable[Level]) -> tuple[LevelQP, ...]:
        """The QP of every level that still has free directions (then of the minimal-norm
        stage, unless no direction is left) of the cascade on ``levels``, for inspection.

        The QP of level ``k`` depends on the solution of the levels above (its point ``x_0``,
        null-space basis ``Z`` and constraint rows), so building them runs the cascade; the
        hierarchy is solved as a side effect (the warm starts are updated). ``levels`` and
        the errors are as for :meth:`solve`.
        """
        levels = as_levels(levels)
        self._check(levels)
        settings = CascadeSettings(
            rank_tol=self._cascade.s.rank_tol,
            feas_tol=self._cascade.s.feas_tol,
            strategy=self._cascade.s.strategy,
            keep_problems=True,
        )
        res = Cascade(self.n, self._backends, self.damping, settings).run(levels)
        return tuple(res.problems or ())

    def _dampings(self, levels: Sequence[Level]) -> tuple[float, ...] | None:
        """The damping of each level, or ``None`` when no level is damped."""
        d = self.damping
        if d:
            if all(lv.damping == 0.0 for lv in levels):
                return None
            return tuple(d if lv.damping is None else lv.damping for lv in levels)
        if all(not lv.damping for lv in levels):
            return None
        return tuple(lv.damping or 0.0 for lv in levels)

    def _stacked_records(
        self,
        levels: Sequence[Level],
        st: StackedOutcome,
        path: str,
        dt: float,
        fallback: bool,
    ) -> list[LevelRecord]:
        """Records of a stacked solve; ``dof`` counts the directions taken down to each
        level: the equality rows and held inequality rows on the regular path (independent
        rows), the rank of each level's rows on the general one."""
        if st.ranks is not None:
            taken = st.ranks.tolist()
        else:
            taken = [lv.m for lv in levels]
            for k, _ in st.held:
                taken[k] += 1
        recs = []
        used = 0
        for k in range(len(levels)):
            used += taken[k]
            recs.append(
                LevelRecord(path, "", dt, st.iterations, fallback, True, max(0, self.n - used))
            )
        return recs


def _names(name: str, value: object) -> tuple[str, ...]:
    """``value`` as a tuple of backend names (a sequence of strings, not a string)."""
    expected = "a sequence of backend names (a list or tuple of str), or None"
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise InvalidArgumentTypeError(name, expected, value)
    names = tuple(value)
    for k, v in enumerate(names):
        if not isinstance(v, str):
            raise InvalidArgumentTypeError(f"{name}[{k}]", "a backend name (a str)", v)
    return names


#: The keyword options of :class:`HierarchicalSolver` that :func:`solve_hierarchy` passes on.
_OPTIONS = frozenset(inspect.signature(HierarchicalSolver.__init__).parameters) - {
    "self",
    "n",
    "solver",
    "damping",
}
#: At most this many solvers are kept by :func:`solve_hierarchy`, per thread (the least
#: recently used one is dropped first).
ONE_SHOT_SOLVERS = 8
_one_shot = threading.local()
# option values that are immutable and compare by value, so that a key built from them
# finds a solver built with the same options
_SCALARS = (type(None), bool, int, float, complex, str, bytes, np.number, np.bool_, Enum)


def _frozen(value: object, nested: bool = False) -> Hashable:
    """A hashable key for an option value that tells apart values of different types (``1``
    from ``1.0`` and ``True``); ``TypeError`` for a value that has none, so that the call
    gets a solver of its own: a mutable or unknown object, or a list or mapping inside
    another value (the solver copies the option's own list or mapping, not what they hold,
    which could change after the call)."""
    if isinstance(value, _SCALARS):
        return (type(value), value)
    if isinstance(value, tuple):
        return (tuple, tuple(_frozen(v, True) for v in value))
    if not nested and isinstance(value, list):
        return (list, tuple(_frozen(v, True) for v in value))
    if not nested and isinstance(value, Mapping):
        return (Mapping, frozenset((_frozen(k, True), _frozen(v, True)) for k, v in value.items()))
    raise TypeError(f"no key for an option value of type {type(value).__name__}")


def _one_shot_solver(
    n: int, solver: str, damping: float, options: dict[str, Any]
) -> HierarchicalSolver:
    """A solver built with these arguments, reused from an earlier call of this thread when
    one was (and reset), else built now and kept."""
    try:
        key = (
            _frozen(n),
            _frozen(solver),
            _frozen(damping),
            tuple(sorted((k, _frozen(v)) for k, v in options.items())),
        )
        hash(key)
    except TypeError:
        return HierarchicalSolver(n, solver=solver, damping=damping, **options)
    kept: dict[Hashable, HierarchicalSolver] | None = getattr(_one_shot, "solvers", None)
    if kept is None:
        kept = _one_shot.solvers = {}
    sv = kept.pop(key, None)
    if sv is None:
        sv = HierarchicalSolver(n, solver=solver, damping=damping, **options)
        while len(kept) >= ONE_SHOT_SOLVERS:
            del kept[next(iter(kept))]
    else:
        sv.reset()
    kept[key] = sv  # the most recently used last
    return sv


def solve_hierarchy(
    levels: Iterable[Level],
    n: int,
    *,
    solver: str = "proxsuite",
    damping: float = 0.0,
    **options: Any,
) -> HierarchySolution:
    """Solve a hierarchy once, with nothing carried over from earlier calls (in a loop, keep
    a :class:`HierarchicalSolver`: it warm-starts from its previous solve).

    The result is that of a newly built ``HierarchicalSolver(n, solver=solver,
    damping=damping, **options)``, bit for bit. To spare the set-up, the solvers are kept
    between calls: per thread (so that calls from several threads never share one), at most
    ``ONE_SHOT_SOLVERS`` of them, one per combination of arguments (``n``, ``solver``,
    ``damping`` and the options); each is :meth:`~HierarchicalSolver.reset` before it is used
    again, so that no warm start from an earlier call changes the work done or the result.
    Options whose values are not plain immutable data (numbers, strings, tuples, lists and
    mappings of them), such as an object in ``solver_settings``, get a new solver each call.

    Args:
        levels: The levels, highest priority first: a list, a tuple or any other iterable.
        n: Number of variables.
        solver: Backend name (see :func:`available_solvers`).
        damping: Default Levenberg–Marquardt damping of the levels (0 is exact).
        **options: Other keyword options of :class:`HierarchicalSolver`.

    Raises:
        InvalidArgumentTypeError: an option that :class:`HierarchicalSolver` does not have;
            ``levels`` not an iterable of :class:`Level`; and the errors of
            :class:`HierarchicalSolver` and :meth:`HierarchicalSolver.solve` (bad ``n``,
            ``damping``, options or levels), all subclasses of
            :class:`~hqp_dex.exceptions.HqpDexError` naming the argument.
    """
    for key in options:
        if key not in _OPTIONS:
            raise InvalidArgumentTypeError(
                key, f"a keyword option of HierarchicalSolver, one of {sorted(_OPTIONS)}", key
            )
    return _one_shot_solver(n, solver, damping, options).solve(levels)
