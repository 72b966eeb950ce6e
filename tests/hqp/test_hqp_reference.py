"""The solver against an independent formulation on 560 seeded random hierarchies.

The reference (``hqp_reference.py``) solves each level as one QP in the original variables
``(x, w_k)`` with the higher levels' optimal residuals and slacks imposed as constraints
(clarabel, an interior-point method, with a crossover to the exact active set), then the
minimal-norm QP: a different solver and a different formulation from every path of
:mod:`hqp_dex.hqp` (stacked decomposition, null-space cascade, active-set refinement). The
hierarchies hold rank-deficient blocks, duplicated rows with conflicting targets (within and
across levels), conflicting inequality rows, one-sided, two-sided, equal and infinite bounds.
"""

from __future__ import annotations

import numpy as np
import pytest
from hqp_helpers import assert_matches_reference, draw

from hqp_dex.hqp import HierarchicalSolver

CHUNKS = 8
PER_CHUNK = 70  # 560 hierarchies


@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_default_solver_matches_reference(chunk: int) -> None:
    paths: dict[str, int] = {}
    for i in range(PER_CHUNK):
        levels, n, ref = draw(1, chunk * PER_CHUNK + i)
        sol = HierarchicalSolver(n).solve(levels)
        assert np.isfinite(sol.x).all()
        assert_matches_reference(sol.x, sol.residual_norms, ref, context=f"hierarchy {i}")
        paths[sol.path] = paths.get(sol.path, 0) + 1
    assert sum(paths.values()) == PER_CHUNK


@pytest.mark.parametrize("strategy", ["cascade", "qp"])
@pytest.mark.parametrize("chunk", range(2))
def test_other_strategies_match_reference(strategy: str, chunk: int) -> None:
    """The cascade with its shortcuts, and the plain cascade with a QP at every level."""
    for i in range(PER_CHUNK):
        levels, n, ref = draw(1, chunk * PER_CHUNK + i)
        sol = HierarchicalSolver(n, strategy=strategy).solve(levels)
        assert sol.path == "cascade"
        assert_matches_reference(sol.x, sol.residual_norms, ref, context=f"{strategy} {i}")


def test_the_draws_cover_the_hard_cases() -> None:
    """The random hierarchies do contain what they are meant to test."""
    counts = dict.fromkeys(
        ["rank_deficient", "duplicated", "one_sided", "infinite", "equal_bounds", "conflict"], 0
    )
    unsatisfied = 0
    paths: set[str] = set()
    for i in range(CHUNKS * PER_CHUNK):
        levels, n, ref = draw(1, i)
        rows: list[np.ndarray] = []
        for lv in levels:
            if lv.m and np.linalg.matrix_rank(lv.A) < min(lv.A.shape):
                counts["rank_deficient"] += 1
            for r in (*lv.A, *lv.C):
                if any(
                    abs(abs(r @ s) - np.linalg.norm(r) * np.linalg.norm(s)) < 1e-9 for s in rows
                ):
                    counts["duplicated"] += 1
                rows.append(r)
            fin_lo, fin_up = np.isfinite(lv.lower), np.isfinite(lv.upper)
            counts["one_sided"] += int(np.sum(fin_lo ^ fin_up))
            counts["infinite"] += int(np.sum(~fin_lo & ~fin_up))
            counts["equal_bounds"] += int(np.sum(lv.lower == lv.upper))
            counts["conflict"] += int(np.sum(lv.upper < -0.49)) and int(np.sum(lv.lower > 0.49))
        unsatisfied += int(any(v > 1e-6 for v in ref.level_norms))
        if i < 140:
            paths.add(HierarchicalSolver(n).solve(levels).path)
    assert all(v >= 50 for v in counts.values()), counts
    assert unsatisfied >= 200  # most hierarchies have levels that cannot all be met
    # degenerate hierarchies (dependent rows, slacks, equal bounds) stay on the stacked path
    assert (
        {"equality", "stacked-active-set"} <= paths <= {"equality", "stacked-active-set", "cascade"}
    )
