"""What a solution says about its levels: which are met, which are not and by how much."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from hqp_helpers import draw

import hqp_dex.hqp.solution
from hqp_dex.hqp import HierarchicalSolver, HierarchyStatus, Level, solve_hierarchy
from hqp_dex.hqp.solution import UnmetLevel


def _norms(lv: Level, x: np.ndarray) -> tuple[float, float]:
    """``||A x - b||`` and ``||C x - clip(C x, lower, upper)||``, in plain numpy."""
    r = lv.A @ x - lv.b
    cx = lv.C @ x
    w = cx - np.clip(cx, lv.lower, lv.upper)
    return float(np.linalg.norm(r)), float(np.linalg.norm(w))


def test_a_level_out_of_reach_is_reported_unmet_by_the_right_amount() -> None:
    """Velocity limits |x_i| <= 1, then a task asking x_0 + x_1 = 5 (out of reach: at most 2),
    then a posture asking x_2 = 0.25 (met in the free direction left)."""
    limits = Level(C=np.eye(3), lower=-np.ones(3), upper=np.ones(3), name="limits")
    reach = Level(A=[[1.0, 1.0, 0.0]], b=[5.0], name="reach")
    posture = Level(A=[[0.0, 0.0, 1.0]], b=[0.25], name="posture")
    sol = HierarchicalSolver(3).solve([limits, reach, posture])
    np.testing.assert_allclose(sol.x, [1.0, 1.0, 0.25], atol=1e-12)
    assert sol.status is HierarchyStatus.LEAST_VIOLATION
    assert sol.met == (True, False, True)
    (unmet,) = sol.unmet
    assert isinstance(unmet, UnmetLevel)
    assert (unmet.index, unmet.name) == (1, "reach")
    residual, slack = _norms(reach, sol.x)
    assert unmet.residual == pytest.approx(residual, rel=1e-12)
    assert unmet.residual == pytest.approx(3.0, rel=1e-12) and unmet.slack == 0.0
    assert slack == 0.0
    text = sol.summary()
    assert text.splitlines() == [
        "least_violation: 1 of 3 levels unmet",
        "level 0 'limits' met",
        "level 1 'reach' unmet: residual 3",
        "level 2 'posture' met",
    ]
    assert str(sol) == text
    np.testing.assert_allclose(sol.equality_residual_norms, [0.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(sol.slack_norms, [0.0, 0.0, 0.0], atol=1e-12)


def test_inequality_rows_out_of_reach_report_their_slack() -> None:
    """The second level asks x_0 >= 2 and x_1 <= -3 under |x| <= 1: slacks -1 and 2."""
    limits = Level(C=np.eye(2), lower=-np.ones(2), upper=np.ones(2), name="limits")
    keep_out = Level(C=np.eye(2), lower=[2.0, -np.inf], upper=[np.inf, -3.0], name="keep out")
    task = Level(A=[[1.0, -1.0]], b=[2.0])  # met: x = (1, -1)
    sol = solve_hierarchy([limits, keep_out, task], 2)
    assert sol.met == (True, False, True)
    (unmet,) = sol.unmet
    _, slack = _norms(keep_out, sol.x)
    assert (unmet.index, unmet.name, unmet.residual) == (1, "keep out", 0.0)
    assert unmet.slack == pytest.approx(slack, rel=1e-12)
    assert unmet.slack == pytest.approx(np.hypot(1.0, 2.0), rel=1e-12)
    assert "level 1 'keep out' unmet: slack 2.24" in sol.summary()
    assert "level 2 met" in sol.summary()


def test_a_satisfiable_hierarchy_reports_every_level_met() -> None:
    limits = Level(C=np.eye(3), lower=-np.ones(3), upper=np.ones(3), name="limits")
    task = Level(A=[[1.0, 1.0, 0.0]], b=[0.5], name="task")
    sol = solve_hierarchy([limits, task, Level(n=3)], 3)
    assert sol.status is HierarchyStatus.SATISFIED
    assert sol.met == (True, True, True) and sol.unmet == ()
    assert sol.summary().splitlines() == [
        "satisfied: 0 of 3 levels unmet",
        "level 0 'limits' met",
        "level 1 'task' met",
        "level 2 met",
    ]


def test_the_cheap_reads_agree_with_the_per_level_reports_and_numpy() -> None:
    """On random hierarchies (every path), the norms and the met flags are those of a plain
    numpy computation and of the full per-level reports."""
    for i in range(40):
        levels, n, _ = draw(21, i)
        sol = HierarchicalSolver(n).solve(levels)
        tol = sol.satisfied_tol
        for k, (lv, rep) in enumerate(zip(levels, sol.levels, strict=True)):
            residual, slack = _norms(lv, sol.x)
            s = lv.slacks(sol.x)
            met = bool(s.size == 0 or np.max(np.abs(s)) <= tol)
            assert sol.met[k] is met and rep.satisfied is met
            # the same up to rounding (the rows are multiplied by x stacked, not one by one)
            close = {"rtol": 1e-12, "atol": 1e-13}
            np.testing.assert_allclose(sol.equality_residual_norms[k], residual, **close)
            np.testing.assert_allclose(sol.slack_norms[k], slack, **close)
            np.testing.assert_allclose(sol.residual_norms[k], np.hypot(residual, slack), **close)
            assert rep.equality_residual_norm == sol.equality_residual_norms[k]
        assert [u.index for u in sol.unmet] == [k for k, m in enumerate(sol.met) if not m]
        assert (sol.status is HierarchyStatus.SATISFIED) == all(sol.met)


def test_the_norm_arrays_cannot_be_modified() -> None:
    sol = solve_hierarchy([Level(A=np.eye(2), b=[1.0, 2.0])], 2)
    for arr in (sol.residual_norms, sol.equality_residual_norms, sol.slack_norms):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0


def test_solution_doctest() -> None:
    result = doctest.testmod(hqp_dex.hqp.solution, verbose=False)
    assert result.failed == 0 and result.attempted > 0
