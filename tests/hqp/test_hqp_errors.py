"""Misuse raises typed errors that say what was expected; a failing backend falls back."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from hqp_helpers import assert_matches_reference, draw

from hqp_dex.exceptions import (
    BoundsOrderError,
    HqpDexError,
    InvalidArgumentError,
    InvalidArgumentTypeError,
    NonFiniteError,
    ShapeError,
    SolverError,
    UnknownSolverError,
)
from hqp_dex.hqp import HierarchicalSolver, Level, LevelQP, available_solvers, solve_hierarchy


def test_shape_errors_carry_expected_and_actual_shapes() -> None:
    with pytest.raises(ShapeError) as err:
        Level(A=np.ones((2, 3)), b=np.ones(3), name="task")
    assert err.value.name == "task.b"
    assert tuple(err.value.expected) == (2,) and err.value.actual == (3,)
    assert "(2,)" in str(err.value) and "(3,)" in str(err.value)
    with pytest.raises(ShapeError, match=r"task\.A"):
        Level(A=np.ones(3), name="task")
    with pytest.raises(ShapeError, match=r"limits\.C"):
        Level(A=np.ones((1, 3)), C=np.ones((2, 4)), name="limits")
    with pytest.raises(ShapeError, match=r"limits\.lower"):
        Level(C=np.eye(3), lower=np.zeros(2), name="limits")
    with pytest.raises(ShapeError, match="without A"):
        Level(b=[1.0])
    with pytest.raises(ShapeError, match="without C"):
        Level(upper=[1.0])
    with pytest.raises(ShapeError, match="n= to be given"):
        Level()


def test_solver_checks_the_number_of_columns() -> None:
    with pytest.raises(ShapeError) as err:
        HierarchicalSolver(3).solve([Level(A=np.eye(2), name="task")])
    assert err.value.actual == (2, 2) and tuple(err.value.expected) == (2, 3)
    with pytest.raises(ShapeError, match=r"levels\[1\]\.C"):
        solve_hierarchy([Level(A=np.eye(3)), Level(C=np.ones((1, 4)))], 3)
    with pytest.raises(TypeError, match="should be a Level"):
        HierarchicalSolver(3).solve([np.eye(3)])  # type: ignore[list-item]


def test_non_finite_values() -> None:
    A = np.eye(3)
    A[1, 2] = np.nan
    with pytest.raises(NonFiniteError) as err:
        Level(A=A, b=np.zeros(3), name="task")
    assert err.value.name == "task.A" and err.value.indices == (5,)
    with pytest.raises(NonFiniteError, match=r"task\.b"):
        Level(A=np.eye(2), b=[0.0, np.inf], name="task")
    with pytest.raises(NonFiniteError, match=r"lim\.C"):
        Level(C=[[np.inf, 0.0]], name="lim")
    with pytest.raises(NonFiniteError, match=r"lim\.upper"):
        Level(C=np.eye(2), upper=[np.nan, 1.0], name="lim")
    # infinite bounds are one-sided rows, not errors
    Level(C=np.eye(2), lower=[-np.inf, 0.0], upper=[1.0, np.inf])


def test_bounds_that_no_slack_can_satisfy() -> None:
    with pytest.raises(BoundsOrderError) as err:
        Level(C=np.eye(3), lower=[0.0, 2.0, 0.0], upper=[1.0, 1.0, 1.0], name="lim")
    assert err.value.indices == (1,) and "lim" in str(err.value)
    with pytest.raises(BoundsOrderError):
        Level(C=np.eye(1), lower=[np.inf])
    with pytest.raises(BoundsOrderError):
        Level(C=np.eye(1), upper=[-np.inf])
    assert issubclass(BoundsOrderError, ValueError) and issubclass(BoundsOrderError, HqpDexError)


def test_invalid_options() -> None:
    with pytest.raises(ValueError, match="damping"):
        Level(A=np.eye(2), damping=-1.0)
    with pytest.raises(ValueError, match="damping"):
        HierarchicalSolver(2, damping=float("nan"))
    with pytest.raises(ValueError, match="strategy"):
        HierarchicalSolver(2, strategy="fastest")
    with pytest.raises(ValueError, match="positive integer"):
        HierarchicalSolver(0)


def test_unknown_solver_lists_the_installed_ones() -> None:
    with pytest.raises(UnknownSolverError) as err:
        HierarchicalSolver(3, solver="gurobi")
    assert err.value.given == "gurobi"
    assert set(err.value.valid) == set(available_solvers())
    assert "proxsuite" in str(err.value) and "daqp-hierarchical" in str(err.value)
    assert isinstance(err.value, KeyError) and isinstance(err.value, HqpDexError)
    with pytest.raises(UnknownSolverError, match="nosuchsolver"):
        HierarchicalSolver(3, fallback=["nosuchsolver"])


def test_failing_backend_falls_back_and_the_solution_says_so() -> None:
    """proxsuite limited to one iteration fails on the levels that need a QP; clarabel takes
    over, the records name it, and the result is still the optimum."""
    fallbacks = 0
    for i in range(10):
        levels, n, ref = draw(6, i)
        solver = HierarchicalSolver(
            n, strategy="qp", solver_settings={"max_iter": 1}, fallback=["clarabel"]
        )
        sol = solver.solve(levels)
        assert_matches_reference(sol.x, sol.residual_norms, ref, context=f"draw {i}")
        qp = [r for r in (*sol.records, sol.final) if r is not None and r.strategy == "qp"]
        # a level either converged within the one iteration, or fell back to clarabel
        assert all((r.backend == "clarabel") == r.fallback for r in qp)
        fallbacks += sum(r.fallback for r in qp)
        if any(r.fallback for r in qp):
            assert sol.fallback
            assert any(rep.fallback and rep.backend == "clarabel" for rep in sol.levels)
    assert fallbacks >= 10


def test_every_backend_failing_raises_with_the_problem() -> None:
    levels, n, _ = draw(6, 0)
    solver = HierarchicalSolver(n, strategy="qp", solver_settings={"max_iter": 1}, fallback=())
    with pytest.raises(SolverError) as err:
        solver.solve(levels)
    assert err.value.solver == "proxsuite"
    assert isinstance(err.value.problem, LevelQP)
    assert "every backend failed" in str(err.value)


# ----------------------------------------------------------------------- API hygiene (#15)


def _boxed(n: int = 3) -> list[Level]:
    return [
        Level(C=np.eye(n), lower=-np.ones(n), upper=np.ones(n), name="limits"),
        Level(A=np.ones((1, n)), b=[0.5], name="task"),
    ]


def _raises_named(
    kind: type[Exception], name: str, call: Callable[[], object]
) -> InvalidArgumentError:
    """``call()`` raises ``kind`` (an HqpDexError) whose message starts with ``name`` and
    whose ``name`` attribute is it; returns the error."""
    with pytest.raises(kind) as err:
        call()
    assert isinstance(err.value, HqpDexError)
    assert isinstance(err.value, InvalidArgumentError)
    assert err.value.name == name
    assert str(err.value).startswith(f"{name} should be "), str(err.value)
    assert "but got" in str(err.value)
    return err.value


def test_the_argument_errors_are_package_errors_of_the_standard_kinds() -> None:
    assert issubclass(InvalidArgumentError, HqpDexError) and issubclass(
        InvalidArgumentError, ValueError
    )
    assert issubclass(InvalidArgumentTypeError, InvalidArgumentError)
    assert issubclass(InvalidArgumentTypeError, TypeError)
    err = InvalidArgumentTypeError("n", "a positive integer", 2.5)
    assert (err.name, err.expected, err.actual) == ("n", "a positive integer", 2.5)
    assert str(err) == "n should be a positive integer but got 2.5 (float)"


def test_any_iterable_of_levels_is_solved_alike() -> None:
    levels = _boxed()
    x = HierarchicalSolver(3).solve(levels).x
    for given in (
        tuple(levels),
        iter(levels),
        (lv for lv in levels),
        {lv.name: lv for lv in levels}.values(),
    ):
        sol = HierarchicalSolver(3).solve(given)
        np.testing.assert_array_equal(sol.x, x)
        assert sol.status.value == "satisfied" and len(sol.hierarchy) == 2
    np.testing.assert_array_equal(solve_hierarchy((lv for lv in levels), 3).x, x)
    np.testing.assert_array_equal(solve_hierarchy(iter(levels), 3).x, x)
    assert len(HierarchicalSolver(3).build(lv for lv in levels)) >= 1


def test_what_is_not_an_iterable_of_levels_is_rejected() -> None:
    level = _boxed()[1]
    err = _raises_named(
        InvalidArgumentTypeError,
        "levels",
        lambda: HierarchicalSolver(3).solve(level),  # type: ignore[arg-type]
    )
    assert "wrap a single level in a list" in str(err)
    _raises_named(InvalidArgumentTypeError, "levels", lambda: solve_hierarchy(3, 3))  # type: ignore[arg-type]
    err = _raises_named(
        InvalidArgumentTypeError,
        "levels[1]",
        lambda: HierarchicalSolver(3).solve([level, np.eye(3)]),  # type: ignore[list-item]
    )
    assert "a Level" in str(err) and "ndarray" in str(err)
    err = _raises_named(
        InvalidArgumentTypeError,
        "levels[0]",
        lambda: solve_hierarchy((x for x in ["limits"]), 3),  # type: ignore[misc]
    )
    assert "'limits' (str)" in str(err)


@pytest.mark.parametrize(
    ("n", "kind"),
    [
        (0, InvalidArgumentError),
        (-2, InvalidArgumentError),
        (2.5, InvalidArgumentTypeError),
        (3.0, InvalidArgumentTypeError),
        (True, InvalidArgumentTypeError),
        ("3", InvalidArgumentTypeError),
        (None, InvalidArgumentTypeError),
    ],
)
def test_bad_numbers_of_variables(n: object, kind: type[Exception]) -> None:
    _raises_named(kind, "n", lambda: HierarchicalSolver(n))  # type: ignore[arg-type]
    _raises_named(kind, "n", lambda: solve_hierarchy(_boxed(), n))  # type: ignore[arg-type]
    if n is not None:
        _raises_named(kind, "task.n", lambda: Level(n=n, name="task"))  # type: ignore[arg-type]


def test_numpy_integers_are_numbers_of_variables() -> None:
    n = np.int64(3)
    assert HierarchicalSolver(n).n == 3  # type: ignore[arg-type]
    sol = solve_hierarchy(_boxed(), n)  # type: ignore[arg-type]
    np.testing.assert_array_equal(sol.x, HierarchicalSolver(3).solve(_boxed()).x)
    assert Level(n=np.int32(4)).n == 4  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("damping", "kind"),
    [
        (float("nan"), InvalidArgumentError),
        (-1e-3, InvalidArgumentError),
        (float("inf"), InvalidArgumentError),
        (True, InvalidArgumentTypeError),
        ("0.1", InvalidArgumentTypeError),
        (None, InvalidArgumentTypeError),
    ],
)
def test_bad_dampings(damping: object, kind: type[Exception]) -> None:
    _raises_named(kind, "damping", lambda: HierarchicalSolver(2, damping=damping))  # type: ignore[arg-type]
    _raises_named(kind, "damping", lambda: solve_hierarchy(_boxed(2), 2, damping=damping))  # type: ignore[arg-type]
    if damping is not None:  # a level's None keeps the solver's damping
        _raises_named(
            kind,
            "posture.damping",
            lambda: Level(A=np.eye(2), damping=damping, name="posture"),  # type: ignore[arg-type]
        )
        _raises_named(kind, "level.damping", lambda: Level(A=np.eye(2), damping=damping))  # type: ignore[arg-type]


def test_good_dampings_are_kept_as_floats() -> None:
    assert HierarchicalSolver(2, damping=np.float32(0.5)).damping == 0.5  # type: ignore[arg-type]
    assert HierarchicalSolver(2, damping=1).damping == 1.0
    assert Level(A=np.eye(2), damping=0).damping == 0.0
    assert Level(A=np.eye(2)).damping is None


@pytest.mark.parametrize("option", ["rank_tol", "feasibility_tol", "satisfied_tol"])
@pytest.mark.parametrize(
    ("value", "kind"),
    [
        (0.0, InvalidArgumentError),
        (-1e-9, InvalidArgumentError),
        (float("nan"), InvalidArgumentError),
        (float("inf"), InvalidArgumentError),
        ("1e-9", InvalidArgumentTypeError),
        (None, InvalidArgumentTypeError),
    ],
)
def test_non_positive_tolerances(option: str, value: object, kind: type[Exception]) -> None:
    err = _raises_named(kind, option, lambda: HierarchicalSolver(2, **{option: value}))
    assert "> 0" in err.expected
    _raises_named(kind, option, lambda: solve_hierarchy(_boxed(2), 2, **{option: value}))


def test_other_bad_options() -> None:
    err = _raises_named(
        InvalidArgumentError, "strategy", lambda: HierarchicalSolver(2, strategy="fastest")
    )
    assert "'auto'" in err.expected and err.actual == "fastest"
    _raises_named(InvalidArgumentError, "strategy", lambda: HierarchicalSolver(2, strategy=None))  # type: ignore[arg-type]
    _raises_named(
        InvalidArgumentTypeError, "fallback", lambda: HierarchicalSolver(2, fallback="clarabel")
    )
    _raises_named(InvalidArgumentTypeError, "fallback", lambda: HierarchicalSolver(2, fallback=3))  # type: ignore[arg-type]
    _raises_named(
        InvalidArgumentTypeError,
        "fallback[1]",
        lambda: HierarchicalSolver(2, fallback=["piqp", 1]),  # type: ignore[list-item]
    )
    _raises_named(
        InvalidArgumentTypeError,
        "solver_settings",
        lambda: HierarchicalSolver(2, solver_settings=[("max_iter", 5)]),  # type: ignore[arg-type]
    )
    for flag in ("keep_problems", "warm_start", "daqp_guess"):
        _raises_named(
            InvalidArgumentTypeError, flag, lambda f=flag: HierarchicalSolver(2, **{f: 1})
        )
        assert HierarchicalSolver(2, **{flag: np.bool_(False)}) is not None
    with pytest.raises(UnknownSolverError):
        HierarchicalSolver(2, solver=None)  # type: ignore[arg-type]
    with pytest.raises(UnknownSolverError, match="gurobi"):
        solve_hierarchy(_boxed(2), 2, solver="gurobi")
    err = _raises_named(
        InvalidArgumentTypeError,
        "warmstart",
        lambda: solve_hierarchy(_boxed(2), 2, warmstart=False),
    )
    assert "warm_start" in err.expected


def test_bad_level_arguments_name_the_level_and_the_argument() -> None:
    _raises_named(InvalidArgumentTypeError, "name", lambda: Level(A=np.eye(2), name=3))  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"task\.A") as err:
        Level(A=np.ones((2, 3)), n=2, name="task")
    assert tuple(err.value.expected) == (None, 2) and err.value.actual == (2, 3)
    with pytest.raises(ShapeError, match=r"task\.C"):
        Level(C=[[1.0, 2.0, 3.0]], n=2, name="task")
    with pytest.raises(ShapeError, match=r"task\.b"):
        Level(A=np.eye(2), b=np.zeros((2, 1)), name="task")
    with pytest.raises(ShapeError, match=r"task\.A"):
        Level(A=[[1.0, 2.0], [3.0]], name="task")  # ragged
    with pytest.raises(ShapeError, match=r"lim\.upper"):
        Level(C=np.eye(2), upper=np.ones(3), name="lim")


@pytest.mark.parametrize(
    "layout",
    ["list", "fortran", "strided", "read-only", "float32", "int"],
)
def test_every_layout_is_checked_alike(layout: str) -> None:
    """The fast path (float64 ndarrays taken as they are) and the converting one check the
    same things: non-finite entries, NaN bounds, bounds out of order."""

    def given(a: np.ndarray) -> object:
        if layout == "list":
            return a.tolist()
        if layout == "fortran":
            return np.asfortranarray(a)
        if layout == "strided":
            wide = np.zeros((*a.shape[:-1], 2 * a.shape[-1]))
            wide[..., ::2] = a
            return wide[..., ::2]
        if layout == "read-only":
            ro = a.copy()
            ro.flags.writeable = False
            return ro
        if layout == "float32":
            return a.astype(np.float32)
        return a.astype(np.int64) if np.isfinite(a).all() else a

    A = np.arange(6.0).reshape(2, 3)
    lv = Level(A=given(A), b=given(np.ones(2)), C=given(np.eye(3)), lower=given(-np.ones(3)))  # type: ignore[arg-type]
    np.testing.assert_array_equal(lv.A, A)
    assert lv.A.dtype == np.float64 and (lv.m, lv.p, lv.n) == (2, 3, 3)
    if layout in ("int",):
        return
    bad = A.copy()
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError) as err:
        Level(A=given(bad), name="task")  # type: ignore[arg-type]
    assert err.value.name == "task.A" and err.value.indices == (5,)
    b = np.array([0.0, np.inf])
    with pytest.raises(NonFiniteError, match=r"task\.b"):
        Level(A=A, b=given(b), name="task")  # type: ignore[arg-type]
    with pytest.raises(NonFiniteError, match=r"lim\.C"):
        Level(C=given(np.array([[np.inf, 0.0, 1.0]])), name="lim")  # type: ignore[arg-type]
    with pytest.raises(NonFiniteError, match=r"lim\.lower"):
        Level(C=np.eye(2), lower=given(np.array([0.0, np.nan])), name="lim")  # type: ignore[arg-type]
    with pytest.raises(BoundsOrderError) as order:
        Level(
            C=np.eye(3),
            lower=given(np.array([0.0, 2.0, np.inf])),  # type: ignore[arg-type]
            upper=given(np.array([1.0, 1.0, np.inf])),  # type: ignore[arg-type]
            name="lim",
        )
    assert order.value.indices == (1, 2)
