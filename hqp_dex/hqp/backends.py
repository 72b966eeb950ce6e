r"""QP backends that solve one level of the cascade (a :class:`~hqp_dex.hqp.problem.LevelQP`).

* ``"proxsuite"``: ProxQP through proxsuite's native dense API (Bambade et al., *PROX-QP: Yet
  another Quadratic Programming Solver for Robotics and beyond*, RSS 2022). One
  ``proxsuite.proxqp.dense.QP`` object is kept per level and reused with ``update`` while the
  level's sizes do not change (from one tick to the next), warm-started from its previous
  result; a new object is set up, warm-started at the feasible current point, otherwise.
* any solver of :data:`qpsolvers.available_solvers`, by its qpsolvers name (``"clarabel"``,
  ``"daqp"``, ``"osqp"``, ``"piqp"``, ``"proxqp"``, ``"quadprog"``, ...), called through
  :func:`qpsolvers.solve_problem` with accuracy settings tighter than the solvers' defaults.

The level QP has a positive *semi*\ definite Hessian (a task with fewer rows than free
directions). Backends that need a definite one (quadprog's Goldfarb–Idnani method) get
``H + eps I`` on the reduced coordinates; the cascade restores exactness afterwards by an
active-set refinement (:mod:`hqp_dex.hqp.refine`) whose KKT conditions are checked on the
unregularised problem.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Mapping
from typing import Any, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import UnknownSolverError
from hqp_dex.hqp.problem import LevelQP

FloatArray = NDArray[np.float64]

__all__ = [
    "BackendResult",
    "LazyBackend",
    "LevelBackend",
    "ProxsuiteBackend",
    "QpsolversBackend",
    "available_level_solvers",
    "lazy_backend",
    "make_backend",
]

#: Accuracy settings given to each qpsolvers backend unless overridden (their defaults,
#: around 1e-6 or 1e-8, are too loose for a cascade whose levels inherit each other's error).
QPSOLVERS_SETTINGS: dict[str, dict[str, Any]] = {
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200000, "polishing": False},
    "daqp": {},
    "quadprog": {},
}

#: Backends that need a positive definite Hessian (they get ``H + eps I`` on ``z``).
NEEDS_DEFINITE = frozenset({"quadprog"})


class BackendResult(NamedTuple):
    """Outcome of one backend solve.

    Attributes:
        y: QP variables ``(z, w)``, shape ``(d + p,)``; ``None`` on failure.
        duals: Multipliers of the constraint rows, shape ``(p + q,)``, positive when the upper
            bound is active, negative when the lower one is; ``None`` when not returned.
        iterations: Iterations the backend reports (0 when it does not).
        ok: Whether the backend reports success and returned finite values.
        message: Backend status, for diagnostics.
    """

    y: FloatArray | None
    duals: FloatArray | None
    iterations: int
    ok: bool
    message: str


class LevelBackend(Protocol):
    """A QP solver for the levels of the cascade."""

    name: str

    def solve(self, qp: LevelQP, key: int, y0: FloatArray | None) -> BackendResult:
        """Solve ``qp``; ``key`` identifies the level (for reuse across ticks), ``y0`` is a
        feasible starting point (or ``None``)."""
        ...

    def reset(self) -> None:
        """Forget cached QP objects and warm starts."""
        ...


def _proxsuite() -> Any:
    import proxsuite

    return proxsuite


class _ProxEntry(NamedTuple):
    dims: tuple[int, int]
    qp: Any


class ProxsuiteBackend:
    """ProxQP (proxsuite native dense API) with one reusable QP object per level.

    Args:
        settings: ProxQP settings to set on every QP object (attribute names of
            ``proxsuite.proxqp.Settings``, e.g. ``{"eps_abs": 1e-10, "max_iter": 1000}``).

    Attributes:
        reused: Number of solves that updated an existing QP object (``update``, warm start
            from its previous result).
        created: Number of solves that set a new QP object up.
    """

    name = "proxsuite"

    def __init__(self, settings: Mapping[str, Any] | None = None) -> None:
        ps = _proxsuite()
        self._dense = ps.proxqp.dense
        self._solved = ps.proxqp.QPSolverOutput.PROXQP_SOLVED
        self._warm_prev = ps.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._warm_user = ps.proxqp.InitialGuess.WARM_START
        # max_iter: a degenerate level QP that ProxQP cannot close at eps_abs fails within a
        # few milliseconds and goes to the fallback backends, instead of running for seconds
        self._settings: dict[str, Any] = {
            "eps_abs": 1e-11,
            "eps_rel": 0.0,
            "max_iter": 1000,
            "max_iter_in": 200,
        }
        self._settings.update(settings or {})
        self._cache: dict[int, _ProxEntry] = {}
        self.reused = 0  # solves that updated an existing QP object (same sizes)
        self.created = 0  # solves that had to set a new QP object up

    def reset(self) -> None:
        self._cache.clear()

    def solve(self, qp: LevelQP, key: int, y0: FloatArray | None) -> BackendResult:
        nv, nin = qp.H.shape[0], qp.C.shape[0]
        entry = self._cache.get(key)
        C, lo, up = (qp.C, qp.lower, qp.upper) if nin else (None, None, None)
        if entry is not None and entry.dims == (nv, nin):
            obj = entry.qp
            self.reused += 1
            obj.settings.initial_guess = self._warm_prev
            obj.update(qp.H, qp.g, None, None, C, lo, up, update_preconditioner=True)
            obj.solve()
        else:
            obj = self._dense.QP(nv, 0, nin)
            self.created += 1
            for k, v in self._settings.items():
                setattr(obj.settings, k, v)
            obj.init(qp.H, qp.g, None, None, C, lo, up)
            self._cache[key] = _ProxEntry((nv, nin), obj)
            if y0 is not None:
                obj.settings.initial_guess = self._warm_user
                obj.solve(y0, None, None)
            else:
                obj.solve()
        res = obj.results
        status = res.info.status
        y = np.array(res.x, dtype=float)
        duals = np.array(res.z, dtype=float) if nin else np.zeros(0)
        ok = status == self._solved and bool(np.isfinite(y).all())
        if not ok:
            self._cache.pop(key, None)  # never warm-start from a failed solve
        return BackendResult(
            y if ok else None, duals if ok else None, int(res.info.iter), ok, str(status)
        )


class QpsolversBackend:
    """Any qpsolvers backend, by name, on the two-sided rows split into ``G y <= h``.

    Args:
        solver: qpsolvers name of the solver.
        settings: Solver keyword arguments, added to (and overriding)
            ``QPSOLVERS_SETTINGS``.
        regularization: ``eps`` added to the Hessian's reduced-coordinate block for solvers
            that need a definite Hessian (``NEEDS_DEFINITE``), relative to its largest
            diagonal entry.
    """

    def __init__(
        self,
        solver: str,
        settings: Mapping[str, Any] | None = None,
        *,
        regularization: float = 1e-10,
    ) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
        self.name = solver
        self._settings = dict(QPSOLVERS_SETTINGS.get(solver, {}))
        self._settings.update(settings or {})
        self._reg = regularization if solver in NEEDS_DEFINITE else 0.0
        self._last: dict[int, FloatArray] = {}

    def reset(self) -> None:
        self._last.clear()

    def solve(self, qp: LevelQP, key: int, y0: FloatArray | None) -> BackendResult:
        H = qp.H
        if self._reg:
            H = H.copy()
            dz = qp.n_z
            scale = max(1.0, float(np.max(np.diag(H)))) if H.size else 1.0
            H[np.arange(dz), np.arange(dz)] += self._reg * scale
        fu = np.flatnonzero(np.isfinite(qp.upper))
        fl = np.flatnonzero(np.isfinite(qp.lower))
        G = np.vstack((qp.C[fu], -qp.C[fl])) if fu.size + fl.size else None
        h = np.concatenate((qp.upper[fu], -qp.lower[fl])) if G is not None else None
        problem = self._qpsolvers.Problem(H, qp.g, G, h)
        prev = self._last.get(key)
        init = prev if prev is not None and prev.shape == qp.g.shape else y0
        try:
            with warnings.catch_warnings():  # conversion and status notices: not actionable
                warnings.simplefilter("ignore")
                sol = self._qpsolvers.solve_problem(
                    problem, solver=self.name, initvals=init, **self._settings
                )
        except Exception as exc:  # a backend failure is reported, the cascade falls back
            return BackendResult(None, None, 0, False, f"{type(exc).__name__}: {exc}")
        y = sol.x
        if not sol.found or y is None or not np.isfinite(y).all():
            self._last.pop(key, None)
            return BackendResult(None, None, 0, False, "not found")
        duals = np.zeros(qp.C.shape[0])
        if G is not None and sol.z is not None and np.isfinite(sol.z).all():
            duals[fu] += sol.z[: fu.size]
            duals[fl] -= sol.z[fu.size :]
        self._last[key] = np.asarray(y, dtype=float)
        return BackendResult(np.asarray(y, dtype=float), duals, 0, True, "found")


@functools.cache
def available_level_solvers() -> tuple[str, ...]:
    """Names of the installed level backends: ``"proxsuite"`` then the qpsolvers ones.

    Looked up once per process (qpsolvers fixes its list when it is imported)."""
    names: list[str] = []
    try:
        _proxsuite()
        names.append("proxsuite")
    except ImportError:  # pragma: no cover - proxsuite is a declared dependency
        pass
    try:
        import qpsolvers

        names.extend(s for s in qpsolvers.available_solvers if s not in names)
    except ImportError:  # pragma: no cover - qpsolvers is a declared dependency
        pass
    return tuple(names)


def make_backend(
    name: str,
    settings: Mapping[str, Any] | None = None,
    *,
    valid: tuple[str, ...] | None = None,
) -> LevelBackend:
    """Level backend called ``name``.

    Raises:
        UnknownSolverError: ``name`` is not installed; lists the installed solvers
            (``valid`` when given, else :func:`available_level_solvers`).
    """
    installed = available_level_solvers()
    if name not in installed:
        raise UnknownSolverError(name, valid if valid is not None else installed)
    if name == "proxsuite":
        return ProxsuiteBackend(settings)
    return QpsolversBackend(name, settings)


class LazyBackend:
    """A level backend set up at its first solve, not when the solver is built.

    Building a :class:`~hqp_dex.hqp.HierarchicalSolver` then costs no backend set-up: the
    paths that solve a hierarchy without a QP (the equality and stacked ones) never pay for
    it, nor do fallback backends that are never needed. The name is checked when the lazy
    backend is made (:func:`lazy_backend`), and ``settings`` are copied then.

    Attributes:
        name: Name of the backend.
    """

    def __init__(self, name: str, settings: Mapping[str, Any] | None = None) -> None:
        self.name = name
        self._settings = dict(settings) if settings is not None else None
        self._backend: LevelBackend | None = None

    @property
    def built(self) -> bool:
        """Whether the backend has been set up."""
        return self._backend is not None

    @property
    def backend(self) -> LevelBackend:
        """The backend object (set up now if it was not yet)."""
        be = self._backend
        if be is None:
            be = self._backend = make_backend(self.name, self._settings)
        return be

    def solve(self, qp: LevelQP, key: int, y0: FloatArray | None) -> BackendResult:
        """:meth:`LevelBackend.solve` of the backend (set up at the first call)."""
        return self.backend.solve(qp, key, y0)

    def reset(self) -> None:
        """Forget the backend's cached QP objects and warm starts (nothing to do before it is
        set up)."""
        if self._backend is not None:
            self._backend.reset()


def lazy_backend(
    name: str,
    settings: Mapping[str, Any] | None = None,
    *,
    valid: tuple[str, ...] | None = None,
) -> LazyBackend:
    """A :class:`LazyBackend` called ``name``: the name is checked now, the backend is set
    up at its first solve.

    Raises:
        UnknownSolverError: ``name`` is not installed; lists the installed solvers
            (``valid`` when given, else :func:`available_level_solvers`).
    """
    installed = available_level_solvers()
    if name not in installed:
        raise UnknownSolverError(name, valid if valid is not None else installed)
    return LazyBackend(name, settings)
