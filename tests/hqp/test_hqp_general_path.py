"""The general stacked path (:mod:`hqp_dex.hqp.hcod`): how the solver routes to it, its warm
starts, its records and its fallback. Its results against the independent formulation are in
``test_hqp_degenerate.py``."""

from __future__ import annotations

import numpy as np
import pytest
from hqp_reference import reference_solve

from hqp_dex.bench.hierarchies import tick_sequence
from hqp_dex.hqp import HierarchicalSolver, Level
from hqp_dex.hqp.solver import _RETRY_REGULAR
from hqp_dex.hqp.stacked_active_set import StackedActiveSet


def _conflicting_rows(n: int = 4) -> list[Level]:
    """A box, then a level whose two rows are the same row with different targets (the
    regular kernel cannot factor it), then a task."""
    row = np.zeros(n)
    row[0] = 1.0
    return [
        Level(C=np.eye(n), lower=-np.ones(n), upper=np.ones(n), name="box"),
        Level(A=np.vstack([row, row]), b=[0.2, 0.6], name="twice"),
        Level(A=np.ones((1, n)), b=[1.0], name="sum"),
    ]


def test_dependent_rows_take_the_general_path_with_the_lexicographic_optimum() -> None:
    levels = _conflicting_rows()
    assert StackedActiveSet(4).solve(levels) is None  # the regular kernel cannot
    sol = HierarchicalSolver(4).solve(levels)
    assert sol.path == "stacked-active-set"
    np.testing.assert_allclose(sol.x[0], 0.4, atol=1e-12)  # the two targets split
    np.testing.assert_allclose(sol.x[1:], 0.2, atol=1e-12)  # then the sum, minimal norm
    ref = reference_solve(levels, 4)
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-7)
    # records: the second level's two rows take one direction
    assert [r.dof for r in sol.records] == [4, 3, 2]


def test_a_warm_sequence_gives_the_cold_solutions() -> None:
    """Warm starts change the work, never the result: a tick sequence of each degenerate
    kind, solved by one warm solver and by cold ones."""
    for kind in ("eq-bounds", "repeated-across", "beyond-box", "repeated-within"):
        seq = tick_sequence(kind, np.random.default_rng(7), 12, 25)
        warm = HierarchicalSolver(12)
        for levels in seq:
            a = warm.solve(levels)
            b = HierarchicalSolver(12, warm_start=False).solve(levels)
            assert a.path == "stacked-active-set" == b.path, kind
            np.testing.assert_allclose(a.x, b.x, atol=1e-10, err_msg=kind)


def test_the_regular_kernel_is_retried_and_the_results_do_not_depend_on_it() -> None:
    """After the general path has solved a hierarchy that the regular one could not, the
    solver goes to it first; it retries the regular one every ``_RETRY_REGULAR`` solves and
    whenever the sizes change."""
    solver = HierarchicalSolver(4)
    calls = {"regular": 0}
    inner = solver._stacked.solve

    def counted(*args: object, **kw: object) -> object:
        calls["regular"] += 1
        return inner(*args, **kw)  # type: ignore[arg-type]

    solver._stacked.solve = counted  # type: ignore[method-assign]
    levels = _conflicting_rows()
    x0 = solver.solve(levels).x
    for _ in range(2 * _RETRY_REGULAR):
        np.testing.assert_array_equal(solver.solve(levels).x, x0)
    assert calls["regular"] == 1 + 2  # the first solve, then one retry per period
    # new sizes: the regular kernel first again (and it solves this regular hierarchy)
    regular = [Level(C=np.eye(4), lower=-np.ones(4), upper=np.ones(4)), Level(A=np.eye(4)[:2])]
    before = calls["regular"]
    assert solver.solve(regular).path == "stacked-active-set"
    assert calls["regular"] == before + 1


@pytest.mark.parametrize("strategy", ["auto", "cascade"])
def test_a_damped_level_keeps_its_strictly_active_rows_for_the_levels_below(
    strategy: str,
) -> None:
    """Level 1 asks ``x_2 >= 0.2``; the damped level 2 pulls ``x_1`` to 1 and holds ``x_2``
    at its bound (with ``lambda^2 ||x||^2``, a strictly positive multiplier): by the
    definition of the damped problem, level 3 may not move ``x_2`` back inside."""
    lam = 0.5
    levels = [
        Level(C=[[0.0, 1.0]], lower=[0.2], upper=[np.inf], name="floor"),
        Level(A=[[1.0, 0.0]], b=[1.0], damping=lam, name="damped"),
        Level(A=[[0.0, 1.0]], b=[1.0], name="up"),
    ]
    sol = HierarchicalSolver(2, strategy=strategy).solve(levels)
    assert sol.path == ("stacked-active-set" if strategy == "auto" else "cascade")
    np.testing.assert_allclose(sol.x, [1.0 / (1.0 + lam**2), 0.2], atol=1e-9)


@pytest.mark.parametrize("strategy", ["auto", "cascade"])
def test_a_row_that_only_a_level_below_a_damped_one_needs_does_not_bind_the_damped_one(
    strategy: str,
) -> None:
    """The damped level 2 (``x_1 + x_2 = 1``) has its minimiser ``(a, a)``, ``a = 1 / (2 +
    lambda^2)``, inside the box; level 3 then pushes ``x_2`` to the box along ``x_1 + x_2 =
    2 a``. Holding ``x_2 <= 1`` for level 2 as well would change level 2's minimiser (to
    ``x_1 = 0``): the general path holds it from level 3 on only."""
    lam = 0.7
    a = 1.0 / (2.0 + lam**2)
    levels = [
        Level(C=np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], name="box"),
        Level(A=[[1.0, 1.0]], b=[1.0], damping=lam, name="damped"),
        Level(A=[[0.0, 1.0]], b=[5.0], name="up"),
    ]
    sol = HierarchicalSolver(2, strategy=strategy).solve(levels)
    assert sol.path == ("stacked-active-set" if strategy == "auto" else "cascade")
    np.testing.assert_allclose(sol.x, [2.0 * a - 1.0, 1.0], atol=1e-9)


@pytest.mark.parametrize("lam", [1e-3, 0.1, 1.0])
def test_damped_equality_levels_are_the_damped_least_squares(lam: float) -> None:
    """Two damped equality levels: the first takes ``(A Z)^T ((A Z)(A Z)^T + lam^2 I)^-1 e``
    in all directions, the second the same in the null space of the first."""
    rng = np.random.default_rng(3)
    n = 6
    A1, b1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    A2, b2 = rng.standard_normal((3, n)), rng.standard_normal(3)
    sol = HierarchicalSolver(n, damping=lam).solve([Level(A=A1, b=b1), Level(A=A2, b=b2)])
    assert sol.path == "equality"
    x1 = A1.T @ np.linalg.solve(A1 @ A1.T + lam**2 * np.eye(2), b1)
    Z = np.linalg.svd(A1)[2][2:].T  # orthonormal null space of A1
    B = A2 @ Z
    z = B.T @ np.linalg.solve(B @ B.T + lam**2 * np.eye(3), b2 - A2 @ x1)
    np.testing.assert_allclose(sol.x, x1 + Z @ z, atol=1e-10)
    cascade = HierarchicalSolver(n, damping=lam, strategy="cascade")
    np.testing.assert_allclose(cascade.solve([Level(A=A1, b=b1), Level(A=A2, b=b2)]).x, sol.x)
