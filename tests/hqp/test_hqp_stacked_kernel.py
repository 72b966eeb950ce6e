"""The compiled stacked active set (``hqp_dex.hqp.stacked_kernel``) against the same algorithm
in Python on LAPACK (``StackedActiveSet(compiled=False)``), and the cases of exactness the
stacked path must get right: inequality rows held at several levels, held rows that the
minimal-norm stage releases, warm starts from an active set that no longer holds."""

from __future__ import annotations

import numpy as np
import pytest
from hqp_helpers import assert_matches_reference, draw, reference

from hqp_dex.hqp import HierarchicalSolver, Level
from hqp_dex.hqp.stacked_active_set import StackedActiveSet, StackedOutcome


def _multilevel(seed: int) -> tuple[list[Level], int]:
    """Inequality rows at the first two levels, equality rows at the second and third: held
    rows of two levels in one stack (independent random rows, satisfiable limits)."""
    rng = np.random.default_rng([7, seed])
    n = int(rng.integers(3, 8))
    p0, m1, p1, m2 = (int(rng.integers(1, k)) for k in (n, n - 1, n, n))
    lim = lambda p: 0.3 * rng.uniform(0.5, 1.0, p)  # noqa: E731
    levels = [
        Level(C=rng.standard_normal((p0, n)), lower=-lim(p0), upper=lim(p0)),
        Level(
            A=rng.standard_normal((m1, n)),
            b=rng.standard_normal(m1),
            C=rng.standard_normal((p1, n)),
            lower=-lim(p1),
            upper=lim(p1),
        ),
        Level(A=rng.standard_normal((m2, n)), b=3.0 * rng.standard_normal(m2)),
    ]
    return levels, n


def _case_study(seed: int, n: int, scale: float) -> list[Level]:
    """Bounds and one-sided rows on top, five equality tasks below (the benchmark's shape)."""
    rng = np.random.default_rng([11, seed, n])
    q = n // 5
    levels = [
        Level(
            C=np.vstack((np.eye(n), rng.standard_normal((q, n)))),
            lower=np.concatenate((-rng.uniform(0.5, 1.5, n) * scale, np.full(q, -np.inf))),
            upper=np.concatenate((rng.uniform(0.5, 1.5, n) * scale, 3.0 * scale * np.ones(q))),
        )
    ]
    for m in (3 * n // 10, 3 * n // 10, n // 5, n // 5, max(1, 3 * n // 20)):
        levels.append(Level(A=rng.standard_normal((m, n)), b=0.3 * rng.standard_normal(m)))
    return levels


def _hierarchies() -> list[tuple[list[Level], int]]:
    out = [(list(draw(1, i).levels), draw(1, i).n) for i in range(0, 560, 2)]
    out += [_multilevel(s) for s in range(150)]
    out += [(_case_study(s, 20, scale), 20) for s in range(20) for scale in (0.25, 0.8, 100.0)]
    return out


def _same(a: StackedOutcome | None, b: StackedOutcome | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert a.iterations == b.iterations
    assert a.held == b.held
    scale = max(1.0, float(np.abs(b.x).max()))
    np.testing.assert_allclose(a.x, b.x, rtol=0.0, atol=1e-12 * scale)


def test_compiled_equals_python_cold() -> None:
    """Same outcome, same decompositions and held rows, same ``x`` to 1e-12 (relative) on
    430 random hierarchies and 60 of the case study's shape, from no working set."""
    solved = 0
    for levels, n in _hierarchies():
        a = StackedActiveSet(n).solve(levels, warm=False)
        b = StackedActiveSet(n, compiled=False).solve(levels, warm=False)
        _same(a, b)
        solved += a is not None
    assert solved >= 100


def test_compiled_equals_python_along_warm_ticks() -> None:
    """A slowly varying sequence solved by one warm solver of each kind: the same working
    sets are tried, the same solutions found."""
    rng = np.random.default_rng(3)
    levels = _case_study(0, 20, 0.8)
    compiled, python = StackedActiveSet(20), StackedActiveSet(20, compiled=False)
    for _ in range(40):
        levels = [
            Level(
                A=lv.A + 0.01 * rng.standard_normal(lv.A.shape),
                b=lv.b + 0.01 * rng.standard_normal(lv.m),
                C=lv.C,
                lower=lv.lower,
                upper=lv.upper,
                n=20,
            )
            for lv in levels
        ]
        _same(compiled.solve(levels), python.solve(levels))


@pytest.mark.parametrize("compiled", [True, False])
def test_held_rows_at_several_levels_match_the_reference(compiled: bool) -> None:
    """Each held row's multiplier is read at its own stacked position (with rows of the
    levels in between): the stacked path matches the independent reference."""
    stacked = 0
    for seed in range(60):
        levels, n = _multilevel(seed)
        sol = HierarchicalSolver(n).solve(levels)
        if not compiled:
            out = StackedActiveSet(n, compiled=False).solve(levels, warm=False)
            if out is None:
                continue
            np.testing.assert_allclose(out.x, sol.x, atol=1e-9)
        stacked += sol.path == "stacked-active-set"
        ref = reference(levels, n)
        assert_matches_reference(sol.x, sol.residual_norms, ref, context=f"seed {seed}")
    assert stacked >= 15


@pytest.mark.parametrize("compiled", [True, False])
def test_warm_rows_that_the_minimal_norm_stage_releases(compiled: bool) -> None:
    """``x <= (1, 1)`` then ``x_0 + x_1 = 4`` holds both bounds; the next tick asks for
    ``x_0 = x_1`` instead, met by ``(1, 1)`` with both rows still held, but the minimal-norm
    solution is ``0``: the warm working set must not be accepted."""
    limits = Level(C=np.eye(2), upper=[1.0, 1.0])
    sas = StackedActiveSet(2, compiled=compiled)
    first = sas.solve([limits, Level(A=[[1.0, 1.0]], b=[4.0])])
    assert first is not None
    np.testing.assert_allclose(first.x, [1.0, 1.0])
    assert first.held == ((0, 0), (0, 1))
    second = sas.solve([limits, Level(A=[[1.0, -1.0]], b=[0.0])])
    assert second is None or np.allclose(second.x, 0.0, atol=1e-12)
    solver = HierarchicalSolver(2)
    solver.solve([limits, Level(A=[[1.0, 1.0]], b=[4.0])])
    np.testing.assert_allclose(
        solver.solve([limits, Level(A=[[1.0, -1.0]], b=[0.0])]).x, 0.0, atol=1e-12
    )


def test_outcome_lists_held_rows_per_level() -> None:
    """``held`` names each held row by its level and its row in that level."""
    levels = [
        Level(C=[[1.0, 0.0, 0.0]], upper=[0.5]),
        Level(A=[[0.0, 1.0, 0.0]], b=[1.0], C=[[0.0, 0.0, 1.0]], lower=[-1.0]),
        Level(A=[[1.0, 0.0, -1.0]], b=[3.0]),
    ]
    out = StackedActiveSet(3).solve(levels, warm=False)
    assert out is not None
    assert out.held == ((0, 0), (1, 0))
    np.testing.assert_allclose(out.x, [0.5, 1.0, -1.0], atol=1e-12)
