"""Misuse raises typed errors that say what was expected; a failing backend falls back."""

from __future__ import annotations

import numpy as np
import pytest
from hqp_helpers import assert_matches_reference, draw

from hqp_dex.exceptions import (
    BoundsOrderError,
    HqpDexError,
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
