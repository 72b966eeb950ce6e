"""Degenerate hierarchies against the independent per-level formulation (issue 15).

Hierarchies of the kinds that a control loop produces and that used to leave the fast path:
``n`` = 3 to 12 variables, a box on every variable as the first level (sometimes with general
inequality rows, sometimes a box that excludes 0), then 1 to 4 task levels of one kind:

* ``bounds``: task rows written as inequalities with ``lower == upper`` (levels of ``C``,
  ``lower``, ``upper`` only), possibly infeasible with the box;
* ``across``: the same row (or rows, scaled) in two levels with different targets (or a row of
  the first level, a box row or a general inequality row, asked again at another target);
* ``beyond``: rows dependent on the held rows (combinations of box rows, copies of general
  inequality rows) whose targets lie beyond what the held bounds allow, and rows dependent on
  the task rows above;
* ``within``: repeated rows within a level with conflicting targets, and rank-deficient
  levels (fewer independent rows than rows);
* ``damped``: Levenberg–Marquardt damped levels (``lambda`` in ``[1e-3, 1]``, the level's own
  or the solver's default) mixed with undamped ones, with inequality rows at every level.

Each hierarchy is solved by :class:`HierarchicalSolver` (``strategy="auto"`` and
``"cascade"``) and by the reference :func:`hqp_reference.reference_solve` (one QP per level in
``(x, w_k)`` with the higher optima as constraints, clarabel, then a crossover to the exact
vertex, here with ``exact=True``: active-set corrections of the crossover, so that the
reference is exact on levels with tiny multipliers too). Damping is as defined there (rule
B): level ``k`` minimises ``||A_k x - b_k||^2 + ||w_k||^2 + lambda_k^2 ||x||^2`` over the
optimal set of the levels above, and the levels below keep its rows ``A_k x`` and slacks
``w_k`` at that minimiser, and every inequality row of the levels above that is active there
with a positive multiplier in level ``k``'s problem at its bound. The checks
(:func:`check_against_reference`):

* level optima: per level, the objective ``f_k = ||A_k x - b_k||^2 + ||w_k||^2`` at the
  solution, within ``RTOL_LEVELS * max(1, f_k_ref)`` of the reference's (relative to the
  level's optimal value, absolute below 1: the ``max(1, .)`` scaling of
  :func:`hqp_helpers.assert_matches_reference`, applied to the squared norms);
* damped levels, also the damped objective ``f_k + lambda_k^2 ||x_k||^2`` at the level's own
  minimiser ``x_k``, to the same tolerance. That minimiser is the solution of the hierarchy
  cut after level ``k`` (``f_k`` is constant on the set that level ``k`` leaves, and ``x_k``
  minimises ``f_k + lambda_k^2 ||x||^2`` there, so the minimal-norm stage returns it): the
  solver's is read from a solve of ``levels[: k + 1]`` and compared to the reference's
  minimiser to ``RTOL_X`` too;
* ``x``: within ``RTOL_X * max(1, ||x_ref||_inf)`` of the reference's. The minimal-norm stage
  makes the lexicographic optimum unique, so ``x`` is always compared.

The examples come from hypothesis strategies (the structure drawn by hypothesis, the numbers
by ``numpy.random.default_rng`` from a drawn seed), derandomised, without an example database
or a deadline, as in ``test_hqp_properties.py``, and a fixed seed so that the tests of both
strategies see the same hierarchies (each reference is computed once).

Damped hierarchies are split by :func:`binding`: whether an inequality row of a level at or
above the last damped one is at or beyond a bound at the (reference) solution of the
hierarchy cut after some level at or above it. Where none is, every reading of damping agrees
(each level's step is the plain damped least-squares step); where one is, the readings differ
(damping towards ``0`` or towards the previous point ``x_{k-1}``; holding the rows strongly
active at a damped level for the levels below or not), and the solver is checked against
rule B, which both strategies implement (the stacked kernel and the cascade).

The ``test_degenerate_kind_takes_the_stacked_path`` tests (one fixed example per kind) state
the goal of issue 15, that each kind is solved on the stacked active-set path; the kinds whose
example does not take it yet (:data:`STACKED_PENDING`) are ``xfail``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hqp_reference import ReferenceSolution, reference_solve
from hypothesis import Phase, assume, given, seed, settings
from hypothesis import strategies as st

from hqp_dex.hqp import HierarchicalSolver, Level

FloatArray = np.ndarray

#: Tolerance on the level optima (squared residual plus squared slack; for damped levels the
#: damped objective too), relative to ``max(1, reference optimum)``.
RTOL_LEVELS = 1e-7
#: Tolerance on ``x`` (and on a damped level's minimiser), relative to
#: ``max(1, ||x_ref||_inf)``.
RTOL_X = 1e-6

STRATEGIES = ("auto", "cascade")
KINDS = ("bounds", "across", "beyond", "within", "damped")

SETTINGS = settings(derandomize=True, max_examples=20, deadline=None, database=None)

#: The damped cases with binding rows: no shrinking of a failing example (each step costs
#: reference solves of the hierarchy and of its cuts).
BINDING_SETTINGS = settings(
    derandomize=True,
    max_examples=20,
    deadline=None,
    database=None,
    phases=(Phase.explicit, Phase.generate),
)

#: The seed of the strategy-parametrised tests (with ``derandomize`` alone, hypothesis gives
#: each parametrisation its own examples): both strategies see the same hierarchies, whose
#: reference solutions are then computed once.
SEED = 15

#: The kinds whose fixed example does not take the stacked path yet, and why.
STACKED_PENDING = {
    "damped": (
        "stacked path for damped levels (issue 15): the general kernel releases the damped "
        "level's own row (its slack has the wrong sign) and box rows (wrong multipliers at the "
        "damped stage), and holds those that the undamped level below pushes back from that "
        "level on; a later change of the working set moves the damped level's minimiser out "
        "of one of them, which the kernel detects (a damped minimiser leaving the working "
        "set) without re-placing the rows; the cascade then solves the hierarchy (and "
        "matches the reference)"
    ),
}


# ---------------------------------------------------------------------------- the hierarchies


@dataclass(frozen=True)
class Case:
    """One generated hierarchy: its kind, the levels and the solver's default damping."""

    kind: str
    n: int
    levels: tuple[Level, ...]
    damping: float = 0.0
    seed: int = 0

    def key(self) -> tuple[object, ...]:
        """A fingerprint of the hierarchy (the cache key of its reference solutions)."""
        data: list[object] = [self.kind, self.n, self.damping]
        for lv in self.levels:
            data += [lv.damping, lv.A.tobytes(), lv.b.tobytes(), lv.C.tobytes()]
            data += [lv.lower.tobytes(), lv.upper.tobytes()]
        return tuple(data)

    def __repr__(self) -> str:
        shapes = ", ".join(f"({lv.m}, {lv.p}, {lv.damping})" for lv in self.levels)
        return (
            f"Case({self.kind!r}, n={self.n}, seed={self.seed}, damping={self.damping}, "
            f"levels (m, p, damping): {shapes})"
        )


def box_level(
    rng: np.random.Generator, n: int, general: int, offset: bool, loose: bool = False
) -> Level:
    """A box on every variable (half-widths 0.3 to 2; centred on 0, or with ``offset``
    shifted so that it may exclude 0), then ``general`` general rows: two-sided, one-sided or
    (rarely) equal bounds, which may conflict with the box. ``loose``: half-widths 1.5 to 3,
    centred, and wide two-sided general rows around 0."""
    u = rng.uniform(1.5, 3.0, n) if loose else rng.uniform(0.3, 2.0, n)
    c = rng.uniform(-1.5, 1.5, n) * u if offset and not loose else np.zeros(n)
    C = np.vstack((np.eye(n), rng.standard_normal((general, n))))
    lo = np.concatenate((c - u, np.full(general, -np.inf)))
    up = np.concatenate((c + u, np.full(general, np.inf)))
    for i in range(n, n + general):
        centre, width, kind = rng.normal(0.0, 0.5), rng.uniform(0.2, 1.5), rng.random()
        if loose:
            lo[i], up[i] = 0.4 * centre - 2.0 * width, 0.4 * centre + 2.0 * width
        elif kind < 0.5:
            lo[i], up[i] = centre - width, centre + width
        elif kind < 0.7:
            up[i] = centre
        elif kind < 0.9:
            lo[i] = centre
        else:
            lo[i] = up[i] = centre
    return Level(C=C, lower=lo, upper=up, name="box")


def _random_rows(rng: np.random.Generator, r: int, n: int) -> FloatArray:
    out: FloatArray = rng.standard_normal((r, n)) * rng.uniform(0.3, 3.0, (r, 1))
    return out


def _box_reach(box: Level, row: FloatArray) -> float:
    """``max row @ x`` over the box (the first ``n`` rows of ``box``)."""
    n = row.shape[0]
    lo, up = box.lower[:n], box.upper[:n]
    return float(np.sum(np.maximum(row * lo, row * up)))


def _beyond_row(rng: np.random.Generator, box: Level) -> tuple[FloatArray, float]:
    """A row dependent on the box rows (a signed combination of 1 to 3 of them), with a
    target beyond what the box allows."""
    n = box.n
    S = rng.choice(n, size=int(rng.integers(1, min(3, n) + 1)), replace=False)
    row = np.zeros(n)
    row[S] = rng.choice([-1.0, 1.0], S.size) * rng.uniform(0.5, 2.0, S.size)
    return row, _box_reach(box, row) + rng.uniform(0.05, 2.0)


def bounds_levels(
    rng: np.random.Generator, box: Level, rows: list[int], scale: float, beyond: list[bool]
) -> list[Level]:
    """Kind (a): levels of task rows written as ``lower == upper`` inequalities (``rows[k]``
    rows, targets of size ``scale``); a level with ``beyond[k]`` has a (scaled) box row at a
    target outside the box."""
    n = box.n
    out = []
    for k, (r, far) in enumerate(zip(rows, beyond, strict=True)):
        C = _random_rows(rng, r, n)
        t = rng.standard_normal(r) * scale
        if far:
            i = int(rng.integers(n))
            C[0] = 0.0
            C[0, i] = rng.choice([-2.0, -1.0, 0.5, 1.0])
            t[0] = _box_reach(box, C[0]) + rng.uniform(0.05, 2.0)
        out.append(Level(C=C, lower=t, upper=t.copy(), name=f"bounds{k}"))
    return out


def across_levels(
    rng: np.random.Generator, box: Level, rows: list[int], copies: int, scale: float
) -> list[Level]:
    """Kind (b): random task levels, then ``copies`` rows copied (scaled by a non-zero factor)
    from a level above into a lower level with a different target (the first level's rows,
    box or general, are sources too)."""
    n = box.n
    A = [_random_rows(rng, r, n) for r in rows]
    b = [rng.standard_normal(r) * scale for r in rows]
    for _ in range(copies):
        j = int(rng.integers(len(rows)))  # the level that receives the copy
        src = int(rng.integers(-1, j)) if j else -1  # -1: the first level
        row = box.C[int(rng.integers(box.p))] if src < 0 else A[src][int(rng.integers(rows[src]))]
        A[j] = np.vstack((A[j], rng.choice([1.0, -1.0, 2.0, -0.5]) * row))
        b[j] = np.append(b[j], rng.standard_normal() * scale * 2.0)
    return [Level(A=a, b=t, name=f"across{k}") for k, (a, t) in enumerate(zip(A, b, strict=True))]


def beyond_levels(
    rng: np.random.Generator, box: Level, rows: list[int], free: list[int]
) -> list[Level]:
    """Kind (c): level ``k`` asks ``rows[k]`` combinations of box rows (or a copy of a
    general row) beyond what the held bounds allow, plus ``free[k]`` random rows; a level may
    also ask a combination of the task rows above at another target."""
    n = box.n
    out: list[Level] = []
    general = [i for i in range(n, box.p) if np.isfinite(box.upper[i]) or np.isfinite(box.lower[i])]
    above: list[FloatArray] = []
    for k, (r, f) in enumerate(zip(rows, free, strict=True)):
        A, b = [], []
        for _ in range(r):
            if general and rng.random() < 0.3:
                i = general[int(rng.integers(len(general)))]
                if np.isfinite(box.upper[i]):
                    A.append(box.C[i] * 1.5)
                    b.append(1.5 * box.upper[i] + rng.uniform(0.05, 1.0))
                else:
                    A.append(-box.C[i])
                    b.append(-box.lower[i] + rng.uniform(0.05, 1.0))
            else:
                row, t = _beyond_row(rng, box)
                A.append(row)
                b.append(t)
        if above and rng.random() < 0.5:  # dependent on the task rows above
            A.append(rng.standard_normal(len(above)) @ np.array(above))
            b.append(rng.standard_normal() * 2.0)
        Am = np.vstack((np.array(A), _random_rows(rng, f, n)))
        bm = np.concatenate((np.array(b), rng.standard_normal(f)))
        above.extend(list(Am))
        out.append(Level(A=Am, b=bm, name=f"beyond{k}"))
    return out


def within_levels(
    rng: np.random.Generator, n: int, rows: list[int], ranks: list[int], repeats: list[int]
) -> list[Level]:
    """Kind (d): level ``k`` has ``rows[k]`` rows of rank ``ranks[k]`` (``< rows[k]``: rank
    deficient) with random (inconsistent) targets, then ``repeats[k]`` of its rows repeated
    (scaled) with conflicting targets."""
    out = []
    for k, (m, r, rep) in enumerate(zip(rows, ranks, repeats, strict=True)):
        r = min(r, m, n)
        A = rng.standard_normal((m, r)) @ rng.standard_normal((r, n))
        b = rng.standard_normal(m) * rng.choice([0.3, 1.0, 3.0])
        for _ in range(rep):
            i = int(rng.integers(A.shape[0]))
            A = np.vstack((A, rng.choice([1.0, -1.0, 2.0, 0.5]) * A[i]))
            b = np.append(b, rng.standard_normal() * 2.0)
        out.append(Level(A=A, b=b, name=f"within{k}"))
    return out


def damped_levels(
    rng: np.random.Generator,
    box: Level,
    rows: list[int],
    ineqs: list[int],
    dampings: list[float | None],
    loose: bool = False,
) -> list[Level]:
    """Kind (e): levels of ``rows[k]`` task rows and ``ineqs[k]`` inequality rows (two-sided,
    one-sided or equal bounds; a task row may be a combination of box rows beyond the box),
    with damping ``dampings[k]`` (``None``: the solver's default; 0: undamped). ``loose``:
    small targets and wide two-sided rows around 0 only."""
    n = box.n
    out = []
    for k, (m, p, lam) in enumerate(zip(rows, ineqs, dampings, strict=True)):
        A = _random_rows(rng, m, n)
        b = rng.standard_normal(m) * (0.1 if loose else rng.choice([0.3, 1.0, 3.0]))
        if m and not loose and rng.random() < 0.3:  # a row dependent on the box, beyond it
            A[0], b[0] = _beyond_row(rng, box)
        C = _random_rows(rng, p, n)
        lo, up = np.full(p, -np.inf), np.full(p, np.inf)
        for i in range(p):
            centre, width, kind = rng.normal(0.0, 1.0), rng.uniform(0.0, 1.5), rng.random()
            if loose:
                lo[i], up[i] = 0.2 * centre - 2.0 - 2.0 * width, 0.2 * centre + 2.0 + 2.0 * width
            elif kind < 0.4:
                lo[i], up[i] = centre - width, centre + width
            elif kind < 0.65:
                up[i] = centre
            elif kind < 0.9:
                lo[i] = centre
            else:
                lo[i] = up[i] = centre
        out.append(Level(A=A, b=b, C=C, lower=lo, upper=up, damping=lam, name=f"damped{k}", n=n))
    return out


# ---------------------------------------------------------------------------- strategies

seeds = st.integers(0, 2**32 - 1)
sizes = st.integers(3, 12)
depths = st.integers(1, 4)
scales = st.sampled_from([0.3, 1.0, 3.0])
#: Log-uniform in ``[1e-3, 1]``.
lambdas = st.floats(-3.0, 0.0).map(lambda e: float(10.0**e))


def _first(draw: st.DrawFn, rng: np.random.Generator, n: int, loose: bool = False) -> Level:
    general = draw(st.integers(0, 3), label="general rows of the first level")
    offset = draw(st.booleans(), label="box shifted") if not loose else False
    return box_level(rng, n, general, offset, loose)


def _per_level(draw: st.DrawFn, depth: int, values: st.SearchStrategy[int]) -> list[int]:
    return draw(st.lists(values, min_size=depth, max_size=depth))


@st.composite
def bounds_cases(draw: st.DrawFn) -> Case:
    seed, n, depth = draw(seeds), draw(sizes), draw(depths)
    rng = np.random.default_rng(seed)
    box = _first(draw, rng, n)
    rows = _per_level(draw, depth, st.integers(1, min(n, 4)))
    beyond = draw(st.lists(st.booleans(), min_size=depth, max_size=depth), label="beyond box")
    return Case("bounds", n, (box, *bounds_levels(rng, box, rows, draw(scales), beyond)), seed=seed)


@st.composite
def across_cases(draw: st.DrawFn) -> Case:
    seed, n, depth = draw(seeds), draw(sizes), draw(depths)
    rng = np.random.default_rng(seed)
    box = _first(draw, rng, n)
    rows = _per_level(draw, depth, st.integers(1, min(n, 4)))
    copies = draw(st.integers(1, 3), label="copied rows")
    return Case("across", n, (box, *across_levels(rng, box, rows, copies, draw(scales))), seed=seed)


@st.composite
def beyond_cases(draw: st.DrawFn) -> Case:
    seed, n, depth = draw(seeds), draw(sizes), draw(depths)
    rng = np.random.default_rng(seed)
    box = _first(draw, rng, n)
    rows = _per_level(draw, depth, st.integers(1, 3))
    free = _per_level(draw, depth, st.integers(0, 2))
    return Case("beyond", n, (box, *beyond_levels(rng, box, rows, free)), seed=seed)


@st.composite
def within_cases(draw: st.DrawFn) -> Case:
    seed, n, depth = draw(seeds), draw(sizes), draw(depths)
    rng = np.random.default_rng(seed)
    box = _first(draw, rng, n)
    rows = _per_level(draw, depth, st.integers(2, 5))
    repeats = _per_level(draw, depth, st.integers(0, 2))
    # rank deficient, or full rank with a repeated row: never regular
    ranks = [
        draw(st.integers(1, m if rep else m - 1), label="rank")
        for m, rep in zip(rows, repeats, strict=True)
    ]
    return Case("within", n, (box, *within_levels(rng, n, rows, ranks, repeats)), seed=seed)


@st.composite
def damped_cases(draw: st.DrawFn, loose: bool = False) -> Case:
    """Damped hierarchies; ``loose``: a wide centred box and wide rows around 0, small
    targets (mostly hierarchies where no inequality row binds)."""
    seed, n, depth = draw(seeds), draw(sizes), draw(depths)
    rng = np.random.default_rng(seed)
    box = _first(draw, rng, n, loose)
    rows = _per_level(draw, depth, st.integers(0, min(n, 3)))
    ineqs = _per_level(draw, depth, st.integers(0, 3))
    rows = [m if m or p else 1 for m, p in zip(rows, ineqs, strict=True)]
    default = draw(st.one_of(st.just(0.0), lambdas), label="solver damping")
    dampings: list[float | None] = draw(
        st.lists(st.one_of(st.none(), st.just(0.0), lambdas), min_size=depth, max_size=depth),
        label="level dampings",
    )
    if not any((default if d is None else d) for d in dampings):
        dampings[-1] = draw(lambdas, label="damping of the last level")
    levels = damped_levels(rng, box, rows, ineqs, dampings, loose)
    return Case("damped", n, (box, *levels), damping=default, seed=seed)


CASES: dict[str, Callable[[], st.SearchStrategy[Case]]] = {
    "bounds": bounds_cases,
    "across": across_cases,
    "beyond": beyond_cases,
    "within": within_cases,
    "damped": damped_cases,
}


# ---------------------------------------------------------------------------- reference


_REFERENCES: dict[tuple[object, ...], ReferenceSolution] = {}


def reference(case: Case, depth: int | None = None) -> ReferenceSolution:
    """The reference solution of ``case`` (of its first ``depth`` levels), computed once."""
    levels = case.levels if depth is None else case.levels[:depth]
    key = (*case.key(), len(levels))
    ref = _REFERENCES.get(key)
    if ref is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = reference_solve(list(levels), case.n, damping=case.damping, exact=True)
        _REFERENCES[key] = ref
    return ref


def _lam(case: Case, lv: Level) -> float:
    return float(case.damping if lv.damping is None else lv.damping)


def binding(case: Case, margin: float = 1e-6) -> bool:
    """Whether an inequality row of a level at or above the last damped one is within
    ``margin`` (relative to ``1 + |bound|``) of a bound, or beyond it, at the reference
    solution of the hierarchy cut after some level at or above that one.

    Where none is, each of those levels' optimum is its (damped) least-squares step from the
    minimal-norm point of the levels above, inside every bound: no inequality row is active or
    violated, so that every reading of damping (towards 0 or towards the previous point, with
    or without holding active rows) gives the same solution."""
    lams = [_lam(case, lv) for lv in case.levels]
    last = max((k for k, lam in enumerate(lams) if lam), default=-1)
    for j in range(last + 1):
        x = reference(case, j + 1).x
        for lv in case.levels[: j + 1]:
            if not lv.p:
                continue
            cx = lv.C @ x
            near_lo = cx - lv.lower <= margin * (1.0 + np.abs(lv.lower))
            near_up = lv.upper - cx <= margin * (1.0 + np.abs(lv.upper))
            if (near_lo | near_up).any():
                return True
    return False


def check_against_reference(case: Case, strategy: str) -> str:
    """Assert that the solver's level optima and ``x`` match the reference (module
    docstring); return the solver's path."""
    ref = reference(case)
    levels = list(case.levels)
    sol = HierarchicalSolver(case.n, strategy=strategy, damping=case.damping).solve(levels)
    x = sol.x
    assert np.isfinite(x).all(), f"{strategy}: non-finite x"
    f = np.array([lv.cost(x) for lv in levels])
    f_ref = ref.objectives
    df = np.abs(f - f_ref) / np.maximum(1.0, f_ref)
    k = int(np.argmax(df))
    assert df[k] <= RTOL_LEVELS, (
        f"{strategy} ({sol.path}): level {k} optimum {f[k]!r} vs reference {f_ref[k]!r} "
        f"(relative {df[k]:.2e}); all {f} vs {f_ref}"
    )
    for k, lv in enumerate(levels):
        lam = _lam(case, lv)
        if not lam:
            continue
        cut = HierarchicalSolver(case.n, strategy=strategy, damping=case.damping)
        xk = cut.solve(levels[: k + 1]).x
        d = lv.cost(xk) + lam * lam * float(xk @ xk)
        d_ref = ref.damped_objectives[k]
        dd = abs(d - d_ref) / max(1.0, d_ref)
        assert dd <= RTOL_LEVELS, (
            f"{strategy}: damped level {k} (lambda {lam:.3g}) objective {d!r} vs reference "
            f"{d_ref!r} (relative {dd:.2e})"
        )
        xr = ref.minimisers[k]
        dxk = float(np.abs(xk - xr).max()) / max(1.0, float(np.abs(xr).max()))
        assert dxk <= RTOL_X, f"{strategy}: damped level {k} minimiser off by {dxk:.2e}"
    dx = float(np.abs(x - ref.x).max()) / max(1.0, float(np.abs(ref.x).max()))
    assert dx <= RTOL_X, f"{strategy} ({sol.path}): x {x} vs reference {ref.x} ({dx:.2e})"
    return sol.path


# ---------------------------------------------------------------------------- tests


@settings(derandomize=True, max_examples=15, deadline=None, database=None)
@given(data=st.data())
def test_the_generators_make_their_kinds(data: st.DataObject) -> None:
    """Each kind's hierarchies have what the kind is about (structure only, no solve)."""
    for kind in KINDS:
        case = data.draw(CASES[kind](), label=kind)
        box, tasks = case.levels[0], case.levels[1:]
        n = case.n
        assert np.array_equal(box.C[:n], np.eye(n)) and 1 <= len(tasks) <= 4, kind
        if kind == "bounds":
            assert all(lv.m == 0 and lv.p and np.array_equal(lv.lower, lv.upper) for lv in tasks)
        elif kind == "across":
            assert any(
                _parallel(r, s)
                for j, lv in enumerate(tasks)
                for r in lv.A
                for s in [*box.C, *(t for above in tasks[:j] for t in above.A)]
            )
        elif kind == "beyond":
            for lv in tasks:
                assert any(
                    (np.count_nonzero(r[:n]) <= 3 and t > _box_reach(box, r))
                    or any(_parallel(r, c) for c in box.C[n:])
                    for r, t in zip(lv.A, lv.b, strict=True)
                )
        elif kind == "within":
            assert all(np.linalg.matrix_rank(lv.A) < lv.m for lv in tasks)
        else:
            lams = [_lam(case, lv) for lv in case.levels]
            assert any(1e-3 <= lam <= 1.0 for lam in lams)


def _parallel(r: FloatArray, s: FloatArray) -> bool:
    return bool(abs(abs(r @ s) - np.linalg.norm(r) * np.linalg.norm(s)) <= 1e-9 * (r @ r + s @ s))


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("kind", ["bounds", "across", "beyond", "within"])
@SETTINGS
@seed(SEED)
@given(data=st.data())
def test_degenerate_hierarchies_match_reference(
    kind: str, strategy: str, data: st.DataObject
) -> None:
    case = data.draw(CASES[kind](), label="hierarchy")
    check_against_reference(case, strategy)


@pytest.mark.parametrize("strategy", STRATEGIES)
@SETTINGS
@seed(SEED)
@given(case=damped_cases(loose=True))
def test_damped_hierarchies_match_reference(strategy: str, case: Case) -> None:
    """Damped levels mixed with undamped ones, with inequality rows that do not bind."""
    assume(not binding(case))
    check_against_reference(case, strategy)


@pytest.mark.parametrize("strategy", STRATEGIES)
@BINDING_SETTINGS
@seed(SEED)
@given(case=damped_cases())
def test_damped_hierarchies_with_binding_rows_match_reference(strategy: str, case: Case) -> None:
    """Damped levels mixed with undamped ones, with inequality rows at their bounds or beyond
    at or above the damped levels."""
    assume(binding(case))
    check_against_reference(case, strategy)


# ---------------------------------------------------------------------------- stacked path


def fixed_case(kind: str) -> Case:
    """One fixed example of each kind (``n = 7``, a centred box and one general row; every
    task level left unmet)."""
    n = 7
    rng = np.random.default_rng(15)
    box = box_level(rng, n, 1, offset=False)
    if kind == "bounds":
        levels = bounds_levels(rng, box, [2, 3], 1.0, [True, False])
    elif kind == "across":
        levels = across_levels(rng, box, [2, 2], 2, 1.0)
    elif kind == "beyond":
        levels = beyond_levels(rng, box, [2, 1], [1, 0])
    elif kind == "within":
        levels = within_levels(rng, n, [4, 3], [2, 2], [1, 1])
    else:
        levels = damped_levels(rng, box, [2, 2], [1, 0], [0.1, 0.0])
    return Case(kind, n, (box, *levels), seed=15)


@pytest.mark.parametrize(
    "kind",
    [
        pytest.param(k, marks=pytest.mark.xfail(strict=False, reason=STACKED_PENDING[k]))
        if k in STACKED_PENDING
        else k
        for k in KINDS
    ],
)
def test_degenerate_kind_takes_the_stacked_path(kind: str) -> None:
    case = fixed_case(kind)
    sol = HierarchicalSolver(case.n).solve(list(case.levels))
    assert sol.path == "stacked-active-set", f"{kind}: path {sol.path}"
    assert check_against_reference(case, "auto") == "stacked-active-set"
