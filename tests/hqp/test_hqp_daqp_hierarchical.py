"""DAQP's own hierarchical mode (``solver="daqp-hierarchical"``) and how its semantics differ
(see :mod:`hqp_dex.hqp.daqp_backend`): rows normalised, a soft penalty instead of exact
slacks, no overdetermined first level."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_dex.hqp import HierarchicalSolver, Level, available_solvers, solve_hierarchy

pytestmark = pytest.mark.skipif(
    "daqp-hierarchical" not in available_solvers(), reason="daqp is not installed"
)

#: DAQP's hierarchical loop finds each level's violation with a soft penalty (rho = 1e-8):
#: agreement is to this order, not to rounding error (difference 2 of the module docstring).
DAQP_ATOL = 1e-4


def _normalised(levels: list[Level]) -> list[Level]:
    """The same hierarchy with every row (and its target or bounds) scaled to unit norm."""
    out = []
    for lv in levels:
        sa = np.linalg.norm(lv.A, axis=1)
        sc = np.linalg.norm(lv.C, axis=1)
        out.append(
            Level(
                A=lv.A / sa[:, None],
                b=lv.b / sa,
                C=lv.C / sc[:, None],
                lower=lv.lower / sc,
                upper=lv.upper / sc,
                n=lv.n,
            )
        )
    return out


def _case_study(rng: np.random.Generator, n: int, scale: float) -> list[Level]:
    """Limits (bounds and one-sided rows) on top, then equality tasks (more rows than n)."""
    C = np.vstack((np.eye(n), rng.standard_normal((4, n))))
    lower = np.concatenate((-scale * rng.uniform(0.5, 1.5, n), np.full(4, -np.inf)))
    upper = np.concatenate((-lower[:n], 3 * scale * rng.uniform(0.5, 2.0, 4)))
    levels = [Level(C=C, lower=lower, upper=upper)]
    for m in (6, 6, 4, 4, 3):
        levels.append(Level(A=rng.standard_normal((m, n)), b=0.3 * rng.standard_normal(m)))
    return levels


@pytest.mark.parametrize("scale", [100.0, 0.8, 0.25])
def test_daqp_equals_the_row_normalised_hierarchy(scale: float) -> None:
    """On case-study hierarchies (limits loose, a few binding, many binding) DAQP's result is
    this package's solution of the row-normalised hierarchy, to DAQP's penalty accuracy."""
    rng = np.random.default_rng(11)
    n = 20
    errs = []
    for _ in range(20):
        levels = _case_study(rng, n, scale)
        sol = HierarchicalSolver(n, solver="daqp-hierarchical").solve(levels)
        assert sol.path == "daqp-hierarchical" and not sol.fallback
        ours = solve_hierarchy(_normalised(levels), n)
        errs.append(np.abs(sol.x - ours.x).max())
    assert np.median(errs) <= 1e-5
    assert max(errs) <= DAQP_ATOL


def test_daqp_weighs_conflicting_rows_by_their_normalised_violation() -> None:
    """Rows ``x_0 = 0`` and ``2 x_0 = 2`` in one level (below another one): this package
    minimises ``x_0^2 + (2 x_0 - 2)^2`` (``x_0 = 0.8``), DAQP ``x_0^2 + (x_0 - 1)^2``
    (``x_0 = 0.5``)."""
    levels = [
        Level(A=[[0.0, 0.0, 1.0]], b=[1.0]),
        Level(A=[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], b=[0.0, 2.0]),
    ]
    ours = solve_hierarchy(levels, 3)
    daqp = solve_hierarchy(levels, 3, solver="daqp-hierarchical")
    np.testing.assert_allclose(ours.x, [0.8, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(daqp.x, [0.5, 0.0, 1.0], atol=DAQP_ATOL)
    np.testing.assert_allclose(solve_hierarchy(_normalised(levels), 3).x, daqp.x, atol=DAQP_ATOL)


def test_daqp_and_this_package_agree_when_rows_have_unit_norm() -> None:
    rng = np.random.default_rng(5)
    n = 20
    for _ in range(10):
        levels = _normalised(_case_study(rng, n, 0.8))
        daqp = solve_hierarchy(levels, n, solver="daqp-hierarchical")
        ours = solve_hierarchy(levels, n)
        np.testing.assert_allclose(daqp.x, ours.x, atol=DAQP_ATOL)


def test_overdetermined_first_level_falls_back_and_says_so() -> None:
    """DAQP rejects a first level with conflicting equality rows (exit flag -6); the solver
    then solves the hierarchy itself, exactly, and the records say a fallback happened."""
    levels = [
        Level(A=[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], b=[0.0, 2.0]),
        Level(A=[[0.0, 1.0, 0.0]], b=[3.0]),
    ]
    sol = solve_hierarchy(levels, 3, solver="daqp-hierarchical")
    np.testing.assert_allclose(sol.x, [0.8, 3.0, 0.0], atol=1e-12)
    assert sol.path == "equality"  # the rank-revealing stacked path takes conflicting rows
    assert sol.fallback and all(r.fallback for r in sol.records)


def test_daqp_records() -> None:
    levels = [Level(C=np.eye(2), lower=[-1, -1], upper=[1, 1]), Level(A=[[1.0, 1.0]], b=[3.0])]
    sol = solve_hierarchy(levels, 2, solver="daqp-hierarchical")
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=DAQP_ATOL)
    assert all(r.strategy == "daqp-hierarchical" and r.backend == "daqp" for r in sol.records)
    assert not sol.exact  # a penalty method: not KKT-verified


@pytest.mark.parametrize("scale", [0.8, 0.25])
def test_daqp_guess_keeps_this_package_semantics(scale: float) -> None:
    """``daqp_guess=True`` only seeds the active set: the result is this package's exact
    solution (not DAQP's normalised one), whatever the guess."""
    rng = np.random.default_rng(12)
    n = 20
    for _ in range(15):
        levels = _case_study(rng, n, scale)
        guessed = HierarchicalSolver(n, daqp_guess=True, warm_start=False).solve(levels)
        plain = HierarchicalSolver(n, warm_start=False).solve(levels)
        np.testing.assert_allclose(guessed.x, plain.x, rtol=0, atol=1e-12)
        assert guessed.exact
