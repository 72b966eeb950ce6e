"""One priority level of a hierarchy: equality rows (a task) and inequality rows (limits).

A level ``k`` of the hierarchy holds

* equality rows ``A_k x = b_k`` (a task, e.g. ``J_t x = K_t e_t`` of eq. (17)), and
* inequality rows ``lower_k <= C_k x <= upper_k`` (limits; one-sided rows use ``+-inf``),

and its meaning, as in Kanoun, Lamiraux & Wieber (2011), *Kinematic control of redundant
manipulators: generalizing the task-priority framework to inequality tasks*, IEEE T-RO 27(4),
is the least-squares problem

.. math::

    \\min_{x,\\,w_k} \\; \\|A_k x - b_k\\|^2 + \\|w_k\\|^2
    \\quad \\text{s.t.} \\quad lower_k \\le C_k x - w_k \\le upper_k ,

solved over the set left optimal by the levels above it. The slack ``w_k`` measures how much
each inequality row is violated (zero when the row holds); the residual ``A_k x - b_k`` how much
each equality row is. The units of a row are those of its task (e.g. [m/s] for a Cartesian
velocity task, [rad/s] for joint-velocity limits): rows of one level are weighed against each
other in those units, so scale rows whose units differ before putting them in one level.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import NoReturn

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array, as_count, as_real
from hqp_dex.exceptions import BoundsOrderError, InvalidArgumentTypeError, ShapeError

FloatArray = NDArray[np.float64]

__all__ = ["Level", "as_levels"]

_EMPTY = np.zeros(0)  # shared by the levels without rows of a kind: it holds no data
_F64 = np.dtype(np.float64)
# sources of the default bounds and targets: a slice copy is cheaper than np.full / np.zeros
_FILL = 4096
_NEG_INF = np.full(_FILL, -np.inf)
_POS_INF = np.full(_FILL, np.inf)


class Level:
    """Equality and inequality rows of one priority level.

    Args:
        A: Equality-row matrix, shape ``(m, n)``; ``None`` for no equality row.
        b: Equality targets, shape ``(m,)``; ``None`` means zeros.
        C: Inequality-row matrix, shape ``(p, n)``; ``None`` for no inequality row.
        lower: Lower bounds of ``C x``, shape ``(p,)``, may hold ``-inf``; ``None`` means all
            ``-inf``.
        upper: Upper bounds of ``C x``, shape ``(p,)``, may hold ``+inf``; ``None`` means all
            ``+inf``.
        name: Label used in diagnostics and error messages.
        damping: Levenberg–Marquardt damping ``lambda >= 0`` of this level, overriding the
            solver's default (see :class:`~hqp_dex.hqp.HierarchicalSolver`); ``None`` keeps
            the default.
        n: Number of variables; needed only when the level has neither ``A`` nor ``C``.

    Raises:
        ShapeError: wrong shapes, ``A`` and ``C`` (or ``n``) with different numbers of
            columns, ``b`` without ``A``, bounds without ``C``, or neither ``A``, ``C`` nor
            ``n``.
        NonFiniteError: NaN or inf in ``A``, ``b``, ``C``; NaN in the bounds.
        BoundsOrderError: ``lower > upper``, ``lower = +inf`` or ``upper = -inf``.
        InvalidArgumentError: negative, NaN or infinite ``damping``; ``n < 1``.
        InvalidArgumentTypeError: ``damping`` not a real number, ``n`` not an integer (a
            bool is not one), ``name`` not a string.

    All of these derive from :class:`~hqp_dex.exceptions.HqpDexError` and name the argument
    (``"<name>.A"``, ``"<name>.damping"``, ...). The arrays are stored as given (no copy when
    already float64 ndarrays): do not modify them while the level is in use. Rows are not
    reordered or scaled. The checks cost about one pass over the data (a compiled scan for
    finiteness and bound order), so that a level built every control tick costs little more
    than :meth:`unchecked`.
    """

    __slots__ = ("A", "C", "b", "damping", "lower", "m", "n", "name", "p", "upper")

    A: FloatArray
    b: FloatArray
    C: FloatArray
    lower: FloatArray
    upper: FloatArray
    name: str
    damping: float | None
    n: int
    m: int
    p: int

    def __init__(
        self,
        A: ArrayLike | None = None,
        b: ArrayLike | None = None,
        C: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        name: str = "",
        *,
        damping: float | None = None,
        n: int | None = None,
    ) -> None:
        if not isinstance(name, str):
            raise InvalidArgumentTypeError("name", "a str", name)
        label = name or "level"
        if n is not None:
            n = as_count(f"{label}.n", n)
        # fast paths: float64 ndarrays of the right shape are taken as they are
        if A is None:
            if b is not None:
                raise ShapeError(f"{label}.A", (None, n), (0,), "b was given without A")
            A_arr = None
        else:
            A_arr = _rows(label, "A", A, n)
            n = A_arr.shape[1]
        if C is None:
            if lower is not None or upper is not None:
                raise ShapeError(f"{label}.C", (None, n), (0,), "bounds were given without C")
            C_arr = None
        else:
            C_arr = _rows(label, "C", C, n)
            n = C_arr.shape[1]
        if n is None:
            raise ShapeError(
                f"{label}.A", (None, None), (0,), "a level without A and C needs n= to be given"
            )
        if A_arr is None:
            A_arr = _empty_rows(n)
        if C_arr is None:
            C_arr = _empty_rows(n)
        m, p = A_arr.shape[0], C_arr.shape[0]
        b_arr = (np.zeros(m) if m else _EMPTY) if b is None else _vector(label, "b", b, m)
        lo = _filled(p, _NEG_INF) if lower is None else _vector(label, "lower", lower, p)
        up = _filled(p, _POS_INF) if upper is None else _vector(label, "upper", upper, p)
        scan = _SCAN[0] if _SCAN else _compile_scan()
        if not scan(A_arr, b_arr, C_arr, lo, up):
            _diagnose(label, A_arr, b_arr, C_arr, lo, up)
        if damping is not None:
            damping = as_real(f"{label}.damping", damping)
        self.A = A_arr
        self.b = b_arr
        self.C = C_arr
        self.lower = lo
        self.upper = up
        self.name = name
        self.damping = damping
        self.n = int(n)
        self.m = int(m)
        self.p = int(p)

    @classmethod
    def unchecked(
        cls,
        n: int,
        A: FloatArray | None = None,
        b: FloatArray | None = None,
        C: FloatArray | None = None,
        lower: FloatArray | None = None,
        upper: FloatArray | None = None,
        name: str = "",
    ) -> Level:
        """A level from float64 arrays the caller has already checked, without validation.

        For per-tick loops that build their levels from arrays of their own (a control
        tick, where the checks of the constructor would cost more than the solve): ``A``
        ``(m, n)`` with ``b`` ``(m,)`` (``None``: zeros), ``C`` ``(p, n)`` with ``lower``/``upper``
        ``(p,)`` (``None``: unbounded), finite except infinite bounds, ``lower <= upper``;
        bounds without ``C`` are ignored. Nothing is copied. Bad input here gives
        wrong results or errors deep in a solver, not the constructor's clear ones: use the
        constructor anywhere else."""
        lv = cls.__new__(cls)
        lv.A = _empty_rows(n) if A is None else A
        if b is None:
            m = lv.A.shape[0]
            lv.b = np.zeros(m) if m else _EMPTY
        else:
            lv.b = b
        lv.C = _empty_rows(n) if C is None else C
        p = lv.C.shape[0]
        lv.lower = _filled(p, _NEG_INF) if lower is None else lower
        lv.upper = _filled(p, _POS_INF) if upper is None else upper
        lv.name = name
        lv.damping = None
        lv.n = int(n)
        lv.m = int(lv.A.shape[0])
        lv.p = int(p)
        return lv

    @property
    def n_rows(self) -> int:
        """Number of rows, equality and inequality (``m + p``)."""
        return self.m + self.p

    def residual(self, x: FloatArray) -> FloatArray:
        """Equality residuals ``A x - b``, shape ``(m,)``, in the units of the task."""
        return self.A @ x - self.b if self.m else _EMPTY

    def slack(self, x: FloatArray) -> FloatArray:
        """Optimal inequality slacks at ``x``: ``w = C x - clip(C x, lower, upper)``, shape
        ``(p,)``; positive above ``upper``, negative below ``lower``, zero when the row holds."""
        if not self.p:
            return _EMPTY
        cx = self.C @ x
        return cx - np.clip(cx, self.lower, self.upper)

    def slacks(self, x: FloatArray) -> FloatArray:
        """Equality residuals followed by inequality slacks, shape ``(m + p,)``."""
        return np.concatenate((self.residual(x), self.slack(x)))

    def cost(self, x: FloatArray) -> float:
        """Level objective at ``x``: ``||A x - b||^2 + ||w||^2`` with the optimal slack."""
        s = self.slacks(x)
        return float(s @ s)

    def __repr__(self) -> str:
        label = f"{self.name!r}, " if self.name else ""
        return f"Level({label}n={self.n}, equalities={self.m}, inequalities={self.p})"


def as_levels(levels: Iterable[Level], name: str = "levels") -> Sequence[Level]:
    """``levels`` as a sequence: a list or tuple as it is, any other iterable (a generator,
    an iterator, a ``dict``'s values) read once into a tuple.

    The elements are not checked here (the solver checks each one is a :class:`Level`).

    Raises:
        InvalidArgumentTypeError: ``levels`` is not iterable (e.g. a single :class:`Level`).
    """
    if isinstance(levels, list | tuple):
        return levels
    try:
        it = iter(levels)
    except TypeError:
        detail = "wrap a single level in a list" if isinstance(levels, Level) else ""
        raise InvalidArgumentTypeError(
            name, "an iterable of Level (a list, a tuple, a generator)", levels, detail
        ) from None
    return tuple(it)


def _empty_rows(n: int) -> FloatArray:
    """A ``(0, n)`` float64 array; shared between levels (it holds no data to modify)."""
    rows = _NO_ROWS.get(n)
    if rows is None:
        rows = np.zeros((0, n))
        if len(_NO_ROWS) < 1024:
            _NO_ROWS[n] = rows
    return rows


_NO_ROWS: dict[int, FloatArray] = {}


def _filled(p: int, source: FloatArray) -> FloatArray:
    """A new array of ``p`` copies of ``source[0]`` (``-inf`` or ``+inf``); the shared empty
    array when ``p = 0``."""
    if not p:
        return _EMPTY
    return source[:p].copy() if p <= _FILL else np.full(p, source[0])


def _convert(name: str, value: ArrayLike, shape: tuple[int | None, ...]) -> FloatArray:
    """``value`` as a float64 array (a copy only when a conversion is needed)."""
    if type(value) is np.ndarray and value.dtype == _F64:
        return value
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        given = np.shape(np.asarray(value, dtype=object))
        raise ShapeError(name, shape, given, str(exc)) from exc


def _rows(label: str, name: str, M: ArrayLike, n: int | None) -> FloatArray:
    """``A`` or ``C`` as a float64 matrix of ``n`` columns: a float64 ndarray of the right
    shape as it is (the fast path), anything else through ``_matrix``."""
    if type(M) is np.ndarray and M.dtype == _F64 and M.ndim == 2:
        if n is not None and M.shape[1] != n:
            raise ShapeError(f"{label}.{name}", (None, n), M.shape)
        return M
    return _matrix(label, name, M, n)


def _matrix(label: str, arg: str, value: ArrayLike, n: int | None) -> FloatArray:
    """``value`` as a float64 matrix with ``n`` columns (any number when ``None``)."""
    arr = _convert(f"{label}.{arg}", value, (None, n))
    if arr.ndim != 2 or (n is not None and arr.shape[1] != n):
        raise ShapeError(f"{label}.{arg}", (None, n), arr.shape)
    return arr


def _vector(label: str, arg: str, value: ArrayLike, size: int) -> FloatArray:
    """``value`` as a float64 vector of ``size`` entries (as it is when it already is one)."""
    if type(value) is np.ndarray and value.dtype == _F64 and value.shape == (size,):
        return value
    arr = _convert(f"{label}.{arg}", value, (size,))
    if arr.shape != (size,):
        raise ShapeError(f"{label}.{arg}", (size,), arr.shape)
    return arr


def _diagnose(
    label: str, A: FloatArray, b: FloatArray, C: FloatArray, lo: FloatArray, up: FloatArray
) -> NoReturn:
    """Raise the error of the first check that fails, in argument order (``A``, ``b``,
    ``C``, ``lower``, ``upper``, then the order of the bounds): called once the scan has
    found that one does."""
    as_array(f"{label}.A", A, A.shape)
    as_array(f"{label}.b", b, b.shape)
    as_array(f"{label}.C", C, C.shape)
    as_array(f"{label}.lower", lo, lo.shape, allow_inf=True)
    as_array(f"{label}.upper", up, up.shape, allow_inf=True)
    bad = ~((lo <= up) & (lo < np.inf) & (up > -np.inf))
    raise BoundsOrderError(label, np.flatnonzero(bad)[:10].tolist())


def _scan_rows(A: FloatArray, b: FloatArray, C: FloatArray, lo: FloatArray, up: FloatArray) -> bool:
    """Whether ``A``, ``b`` and ``C`` are finite and ``lo <= up`` with ``lo < +inf`` and
    ``up > -inf`` everywhere (NaN bounds fail the comparisons): the checks of
    :class:`Level`, in one pass, compiled by ``_compile_scan``."""
    rows, cols = A.shape
    for i in range(rows):
        for j in range(cols):
            if not math.isfinite(A[i, j]):
                return False
    for i in range(b.shape[0]):
        if not math.isfinite(b[i]):
            return False
    rows, cols = C.shape
    for i in range(rows):
        for j in range(cols):
            if not math.isfinite(C[i, j]):
                return False
    for i in range(lo.shape[0]):
        lo_i = lo[i]
        up_i = up[i]
        if not (lo_i <= up_i and lo_i < math.inf and up_i > -math.inf):
            return False
    return True


ScanFn = Callable[[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray], bool]
_SCAN: list[ScanFn] = []


def _compile_scan() -> ScanFn:
    """``_scan_rows`` compiled (or loaded from numba's cache) once per process, at the
    first :class:`Level`: one signature for any layout (contiguous or strided, writeable or
    read-only float64 arrays), so that no input compiles another specialisation."""
    import numba
    from numba import types

    mat = types.Array(types.float64, 2, "A", readonly=True)
    vec = types.Array(types.float64, 1, "A", readonly=True)
    sig = types.boolean(mat, vec, mat, vec, vec)
    fn: ScanFn = numba.njit(sig, cache=True, nogil=True)(_scan_rows)
    if not _SCAN:
        _SCAN.append(fn)
    return _SCAN[0]
