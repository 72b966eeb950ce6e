"""Equality-only stacks: the solver equals the recursive null-space formula of Siciliano and
Slotine, the closed form behind eq. (17), to 1e-10; and how eq. (17) as printed relates.
"""

from __future__ import annotations

import numpy as np
import pytest
from hqp_reference import eq17_as_printed, random_hierarchy, siciliano_slotine

from hqp_dex.hqp import (
    HierarchicalSolver,
    Level,
    augmented_projection_law,
    recursive_nullspace_law,
    solve_hierarchy,
)

DRAWS = 600


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator."""
    return np.random.default_rng(20240611)


def _draws() -> list[tuple[list[Level], int]]:
    out = []
    for i in range(DRAWS):
        rng = np.random.default_rng([3, i])
        n = int(rng.integers(1, 11))
        out.append(
            (random_hierarchy(rng, n, int(rng.integers(1, 7)), max_eq=5, equality_only=True), n)
        )
    return out


DRAWN = _draws()


@pytest.mark.parametrize("strategy", ["auto", "cascade"])
def test_equals_recursive_nullspace_formula(strategy: str) -> None:
    """600 stacks with rank-deficient, duplicated and conflicting rows: the stacked
    decomposition (``auto``: the regular one, and the rank-revealing one for dependent
    stacks) and the cascade (level-by-level SVD recursion) both give the Siciliano–Slotine
    ``x`` to 1e-10."""
    paths: set[str] = set()
    for levels, n in DRAWN:
        ref = siciliano_slotine([(lv.A, lv.b) for lv in levels], n)
        sol = HierarchicalSolver(n, strategy=strategy).solve(levels)
        scale = max(1.0, float(np.abs(ref).max()))
        np.testing.assert_allclose(sol.x, ref, rtol=0, atol=1e-10 * scale)
        paths.add(sol.path)
    assert paths == ({"equality"} if strategy == "auto" else {"cascade"})


def test_package_law_equals_the_test_formula() -> None:
    for levels, n in DRAWN[:200]:
        tasks = [(lv.A, lv.b) for lv in levels]
        ref = siciliano_slotine(tasks, n)
        scale = max(1.0, float(np.abs(ref).max()))
        np.testing.assert_allclose(recursive_nullspace_law(tasks, n), ref, atol=1e-10 * scale)


def test_full_rank_stack_is_the_minimal_norm_solution(rng: np.random.Generator) -> None:
    """Tasks that fit together (independent rows, fewer than n): every task is met and x is
    ``pinv([A_1; ...; A_p]) b``."""
    n = 12
    levels = [Level(A=rng.standard_normal((m, n)), b=rng.standard_normal(m)) for m in (3, 4, 2)]
    S = np.vstack([lv.A for lv in levels])
    t = np.concatenate([lv.b for lv in levels])
    sol = solve_hierarchy(levels, n)
    np.testing.assert_allclose(sol.x, np.linalg.pinv(S) @ t, atol=1e-12)
    assert sol.path == "equality"
    assert sol.status.value == "satisfied"


def test_overflowing_level_is_least_squares_in_the_null_space(rng: np.random.Generator) -> None:
    """A level with more rows than free directions gets the least-squares solution in the
    null space of the levels above; the levels below have no direction left."""
    n = 5
    A1, b1 = rng.standard_normal((3, n)), rng.standard_normal(3)
    A2, b2 = rng.standard_normal((4, n)), rng.standard_normal(4)
    A3, b3 = rng.standard_normal((2, n)), rng.standard_normal(2)
    sol = solve_hierarchy([Level(A=A1, b=b1), Level(A=A2, b=b2), Level(A=A3, b=b3)], n)
    x1 = np.linalg.pinv(A1) @ b1
    N = np.linalg.svd(A1)[2][3:].T  # null space of A1
    y = np.linalg.lstsq(A2 @ N, b2 - A2 @ x1, rcond=None)[0]
    np.testing.assert_allclose(sol.x, x1 + N @ y, atol=1e-12)
    reports = sol.levels
    assert reports[0].satisfied and not reports[1].satisfied
    assert [r.dof for r in reports] == [2, 0, 0]


def _decoupled_stack(rng: np.random.Generator, n: int, sizes: list[int]) -> list[Level]:
    """Tasks whose rows are orthogonal to the rows of every task above."""
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
    levels, col = [], 0
    for m in sizes:
        basis = Q[:, col : col + m + 1]  # one direction more than rows: rank m in it
        A = rng.standard_normal((m, m + 1)) @ basis.T
        levels.append(Level(A=A, b=rng.standard_normal(m)))
        col += m + 1
    return levels


def test_eq17_as_printed_equals_the_hierarchy_on_decoupled_tasks(
    rng: np.random.Generator,
) -> None:
    """When each task's rows are orthogonal to the rows above, eq. (17) as printed
    (``J_1^+ v_1 + sum_h N(J^A_h) J_h^+ v_h``) and the recursive law coincide."""
    for _ in range(50):
        levels = _decoupled_stack(rng, 12, [2, 3, 2])
        tasks = [(lv.A, lv.b) for lv in levels]
        sol = solve_hierarchy(levels, 12)
        np.testing.assert_allclose(eq17_as_printed(tasks, 12), sol.x, atol=1e-10)
        np.testing.assert_allclose(augmented_projection_law(tasks, 12), sol.x, atol=1e-10)


def test_eq17_as_printed_differs_on_coupled_tasks() -> None:
    """On coupled tasks eq. (17) as printed keeps the higher task exact but does not meet a
    lower task that could be met; the hierarchy (the recursive law) does.

    ``x in R^2``, task 1: ``x_1 = 1``; task 2: ``x_1 + x_2 = 3`` (met by ``x = (1, 2)``).
    Eq. (17): ``J_2^+ v_2 = (1.5, 1.5)`` projected out of ``x_1`` gives ``(1, 1.5)``."""
    tasks = [(np.array([[1.0, 0.0]]), np.array([1.0])), (np.array([[1.0, 1.0]]), np.array([3.0]))]
    np.testing.assert_allclose(augmented_projection_law(tasks, 2), [1.0, 1.5])
    np.testing.assert_allclose(eq17_as_printed(tasks, 2), [1.0, 1.5])
    sol = solve_hierarchy([Level(A=A, b=b) for A, b in tasks], 2)
    np.testing.assert_allclose(sol.x, [1.0, 2.0], atol=1e-14)
    np.testing.assert_allclose(sol.residual_norms, [0.0, 0.0], atol=1e-14)


def test_eq17_and_the_hierarchy_agree_on_the_higher_tasks(rng: np.random.Generator) -> None:
    """Whatever the coupling, both keep the first task exactly as its own pseudo-inverse
    solution leaves it: the difference is only in how well the lower tasks are met."""
    for _ in range(50):
        n = 8
        tasks = [(rng.standard_normal((m, n)), rng.standard_normal(m)) for m in (3, 2, 2)]
        sol = solve_hierarchy([Level(A=A, b=b) for A, b in tasks], n)
        x17 = augmented_projection_law(tasks, n)
        A1 = tasks[0][0]
        np.testing.assert_allclose(A1 @ x17, A1 @ sol.x, atol=1e-10)
        lower = [np.linalg.norm(A @ sol.x - b) for A, b in tasks[1:]]
        lower17 = [np.linalg.norm(A @ x17 - b) for A, b in tasks[1:]]
        assert lower[0] <= lower17[0] + 1e-12  # lexicographic: task 2 no worse
