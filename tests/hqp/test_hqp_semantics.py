"""Behaviour of the hierarchy: strict priority, warm starts, least violation, damping, the
level QPs a solve builds, and the diagnostics."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers
from hqp_helpers import draw

from hqp_dex.hqp import (
    HierarchicalSolver,
    HierarchyStatus,
    Level,
    solve_hierarchy,
)

STRATEGIES = ["auto", "cascade", "qp"]


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator."""
    return np.random.default_rng(20240611)


def _perturbed(lv: Level, rng: np.random.Generator) -> Level:
    """The same level with other rows, targets and bounds (same sizes)."""
    lo = lv.lower + rng.standard_normal(lv.p)
    up = np.maximum(lo, lv.upper + rng.standard_normal(lv.p))
    return Level(
        A=rng.standard_normal(lv.A.shape),
        b=rng.standard_normal(lv.m),
        C=rng.standard_normal(lv.C.shape),
        lower=lo,
        upper=up,
        n=lv.n,
    )


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_lower_levels_never_change_higher_residuals(strategy: str) -> None:
    """Replacing level k (rows, targets, bounds) and everything below leaves the residuals and
    slacks of the levels above it unchanged."""
    rng = np.random.default_rng(7)
    checked = 0
    for i in range(40):
        levels, n, _ = draw(3, i)
        base = HierarchicalSolver(n, strategy=strategy).solve(levels)
        for k in range(1, len(levels)):
            changed = list(levels[:k]) + [_perturbed(lv, rng) for lv in levels[k:]]
            sol = HierarchicalSolver(n, strategy=strategy).solve(changed)
            for j in range(k):
                np.testing.assert_allclose(sol.slacks[j], base.slacks[j], atol=1e-8)
                checked += 1
    assert checked > 60


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_warm_start_never_changes_the_result(strategy: str) -> None:
    """One warm solver over a sequence of hierarchies (sizes repeating, so that QP objects
    and active sets are reused) against a cold solver per hierarchy."""
    warm: dict[int, HierarchicalSolver] = {}
    for i in range(60):
        levels, n, _ = draw(4, i % 20)
        solver = warm.setdefault(n, HierarchicalSolver(n, strategy=strategy))
        sol = solver.solve(levels)
        cold = HierarchicalSolver(n, strategy=strategy, warm_start=False).solve(levels)
        scale = max(1.0, float(np.abs(cold.x).max()))
        np.testing.assert_allclose(sol.x, cold.x, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_same_data_twice_gives_the_same_x(strategy: str) -> None:
    for i in range(30):
        levels, n, _ = draw(4, i)
        solver = HierarchicalSolver(n, strategy=strategy)
        x1 = solver.solve(levels).x
        x2 = solver.solve(levels).x
        np.testing.assert_array_equal(x1, x2)


def test_warm_start_across_slowly_varying_ticks_matches_cold(rng: np.random.Generator) -> None:
    """The control-loop pattern: limits that bind at times, tasks drifting from tick to tick."""
    n = 10
    A = [rng.standard_normal((m, n)) for m in (4, 3, 3)]
    b = [rng.standard_normal(m) for m in (4, 3, 3)]
    warm = HierarchicalSolver(n)
    iterations = []
    for _ in range(100):
        A = [a + 0.02 * rng.standard_normal(a.shape) for a in A]
        b = [v + 0.05 * rng.standard_normal(v.shape) for v in b]
        levels = [Level(C=np.eye(n), lower=-0.4 * np.ones(n), upper=0.4 * np.ones(n))]
        levels += [Level(A=a, b=v) for a, v in zip(A, b, strict=True)]
        sol = warm.solve(levels)
        cold = HierarchicalSolver(n, warm_start=False).solve(levels)
        np.testing.assert_allclose(sol.x, cold.x, atol=1e-10)
        iterations.append(sol.records[0].iterations)
    assert np.median(iterations) <= 2  # the previous active set is reused


def test_unsatisfiable_first_level_is_least_violation() -> None:
    """``x_0 >= 1`` and ``x_0 <= -1`` (conflicting limits), then a task: the first level's
    least violation is ``x_0 = 0`` with slacks ``(-1, 1)``; the task uses the other variable."""
    levels = [
        Level(C=[[1.0, 0.0], [1.0, 0.0]], lower=[1.0, -np.inf], upper=[np.inf, -1.0]),
        Level(A=[[1.0, 1.0]], b=[2.0], name="task"),
    ]
    for strategy in STRATEGIES:
        sol = solve_hierarchy(levels, 2, strategy=strategy)
        np.testing.assert_allclose(sol.x, [0.0, 2.0], atol=1e-9)
        np.testing.assert_allclose(sol.slacks[0], [-1.0, 1.0], atol=1e-9)
        assert sol.status is HierarchyStatus.LEAST_VIOLATION
        first, task = sol.levels
        assert not first.satisfied and task.satisfied
        assert first.violated == (0, 1)
        assert first.slack_norm == pytest.approx(np.sqrt(2.0))


def test_infeasible_equality_task_first() -> None:
    """Conflicting duplicated rows in the first level: least squares, then the rest."""
    levels = [
        Level(A=[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], b=[0.0, 2.0]),
        Level(A=[[0.0, 1.0, 0.0]], b=[3.0]),
    ]
    sol = solve_hierarchy(levels, 3)
    # min (x0)^2 + (2 x0 - 2)^2  ->  x0 = 0.8
    np.testing.assert_allclose(sol.x, [0.8, 3.0, 0.0], atol=1e-12)
    assert sol.levels[0].residual_norm == pytest.approx(np.sqrt(0.8**2 + 0.4**2))


def test_one_sided_and_free_rows() -> None:
    inf = np.inf
    levels = [
        Level(
            C=[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], lower=[-inf, 0.5, -inf], upper=[0.25, inf, inf]
        ),
        Level(A=np.eye(2), b=[1.0, 0.0]),
    ]
    sol = solve_hierarchy(levels, 2)
    np.testing.assert_allclose(sol.x, [0.25, 0.5], atol=1e-12)
    assert sol.levels[0].active == (0, 1)


def test_minimal_norm_among_optima() -> None:
    """Free directions no level uses stay at zero; a level met on a set keeps its minimal-norm
    point."""
    levels = [Level(C=[[1.0, 0.0, 0.0]], lower=[1.0], upper=[2.0]), Level(A=[[0.0, 1.0, 0.0]])]
    sol = solve_hierarchy(levels, 3)
    np.testing.assert_allclose(sol.x, [1.0, 0.0, 0.0], atol=1e-12)


# ----------------------------------------------------------------------------- damping


def test_zero_damping_is_exact_and_damping_is_levenberg_marquardt(rng: np.random.Generator) -> None:
    n = 6
    A = rng.standard_normal((3, n))
    b = rng.standard_normal(3)
    exact = solve_hierarchy([Level(A=A, b=b)], n, damping=0.0)
    np.testing.assert_allclose(exact.x, np.linalg.pinv(A) @ b, atol=1e-12)
    lam = 0.3
    damped = solve_hierarchy([Level(A=A, b=b)], n, damping=lam)
    expected = A.T @ np.linalg.solve(A @ A.T + lam**2 * np.eye(3), b)
    np.testing.assert_allclose(damped.x, expected, atol=1e-12)
    assert damped.path == "equality"  # damping is solved on the stacked path
    cascade = solve_hierarchy([Level(A=A, b=b)], n, damping=lam, strategy="cascade")
    np.testing.assert_allclose(cascade.x, expected, atol=1e-12)


def test_damping_keeps_strict_priority(rng: np.random.Generator) -> None:
    """A damped lower level changes nothing above it; a level's own damping overrides the
    default (here: the first level exact, the second damped)."""
    n = 6
    A1, b1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    A2, b2 = rng.standard_normal((3, n)), rng.standard_normal(3)
    lam = 0.5
    levels = [Level(A=A1, b=b1, damping=0.0), Level(A=A2, b=b2)]
    sol = solve_hierarchy(levels, n, damping=lam)
    np.testing.assert_allclose(A1 @ sol.x, b1, atol=1e-12)
    x1 = np.linalg.pinv(A1) @ b1
    N = np.linalg.svd(A1)[2][2:].T
    M = A2 @ N
    y = M.T @ np.linalg.solve(M @ M.T + lam**2 * np.eye(3), b2 - A2 @ x1)
    np.testing.assert_allclose(sol.x, x1 + N @ y, atol=1e-12)


def test_damping_bounds_the_step_near_a_singular_task() -> None:
    eps = 1e-7
    levels = [Level(A=[[1.0, 0.0], [1.0, eps]], b=[0.0, 1.0])]
    exact = solve_hierarchy(levels, 2)
    damped = solve_hierarchy(levels, 2, damping=1e-2)
    assert np.linalg.norm(exact.x) > 1e6
    assert np.linalg.norm(damped.x) < 1e3


# ------------------------------------------------------------------ the level QPs of a solve


def test_build_exposes_each_level_qp_and_an_independent_solver_agrees() -> None:
    """Each built level QP, solved by another QP solver, reaches the level's optimum."""
    for i in range(25):
        levels, n, ref = draw(5, i)
        solver = HierarchicalSolver(n)
        qps = solver.build(levels)
        sol = HierarchicalSolver(n, keep_problems=True).solve(levels)
        assert sol.problems is not None and len(sol.problems) == len(qps)
        # one QP per level that still had free directions, then the minimal-norm stage
        # unless no direction was left
        solved = [k for k, r in enumerate(sol.records) if r.strategy != "determined"]
        final = sol.final is not None and sol.final.strategy != "determined"
        assert [qp.index for qp in qps] == solved + ([-1] if final else [])
        if final:
            assert qps[-1].name == "minimal norm" and qps[-1].n_w == 0
        for qp in qps:
            if qp.index < 0:
                continue
            lv = levels[qp.index]
            d, p = qp.n_z, qp.n_w
            assert qp.H.shape == (d + p, d + p) and qp.g.shape == (d + p,)
            assert qp.C.shape[1] == d + p and qp.C.shape[0] == p + qp.hard_rows.size
            assert qp.Z.shape == (n, d)
            np.testing.assert_allclose(qp.Z.T @ qp.Z, np.eye(d), atol=1e-10)
            assert np.linalg.eigvalsh(qp.H).min() >= -1e-10
            assert qp.max_violation(np.concatenate((np.zeros(d), _slack0(qp)))) <= 1e-9
            y = _independent_qp(qp)
            x = qp.x_of(y)
            # the level objective at that point equals the optimum of the reference
            k = qp.index
            assert lv.cost(x) == pytest.approx(ref.level_norms[k] ** 2, rel=1e-6, abs=1e-8)


def _slack0(qp: object) -> np.ndarray:
    from hqp_dex.hqp import LevelQP

    assert isinstance(qp, LevelQP)
    cl, cu = qp.lower[: qp.n_w], qp.upper[: qp.n_w]
    return -np.clip(0.0, cl, cu)


def _independent_qp(qp: object) -> np.ndarray:
    from hqp_dex.hqp import LevelQP

    assert isinstance(qp, LevelQP)
    fu, fl = np.isfinite(qp.upper), np.isfinite(qp.lower)
    G = np.vstack((qp.C[fu], -qp.C[fl]))
    h = np.concatenate((qp.upper[fu], -qp.lower[fl]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x = qpsolvers.solve_qp(
            qp.H,
            qp.g,
            G if h.size else None,
            h if h.size else None,
            solver="piqp",
            eps_abs=1e-11,
            eps_rel=1e-11,
        )
    assert x is not None
    return np.asarray(x)


# ----------------------------------------------------------------------------- diagnostics


def test_diagnostics() -> None:
    levels = [
        Level(C=np.eye(3), lower=-np.ones(3), upper=np.ones(3), name="limits"),
        Level(A=[[1.0, 1.0, 0.0]], b=[3.0], name="reach"),
        Level(A=[[0.0, 0.0, 1.0]], b=[0.5], name="posture"),
    ]
    sol = solve_hierarchy(levels, 3, strategy="cascade")
    limits, reach, posture = sol.levels
    assert [r.name for r in sol.levels] == ["limits", "reach", "posture"]
    assert limits.satisfied and limits.active == (0, 1) and limits.violated == ()
    assert not reach.satisfied and reach.residual_norm == pytest.approx(1.0)
    assert posture.satisfied
    assert all(r.solve_time >= 0.0 and r.iterations >= 0 for r in sol.levels)
    assert sol.status is HierarchyStatus.LEAST_VIOLATION
    assert not sol.fallback and sol.exact
    assert sol.slacks[1].shape == (1,) and sol.slacks[0].shape == (3,)
    np.testing.assert_allclose(sol.residual_norms, [0.0, 1.0, 0.0], atol=1e-12)
    assert "least_violation" in repr(sol)
    ok = solve_hierarchy([Level(A=[[1.0, 0.0, 0.0]], b=[0.1])], 3)
    assert ok.status is HierarchyStatus.SATISFIED


def test_proxsuite_qp_objects_are_reused_across_ticks() -> None:
    """With sizes unchanged from one solve to the next, every level QP updates the proxsuite
    object of the previous solve (warm start from its result) instead of setting one up."""
    from hqp_dex.hqp.backends import ProxsuiteBackend

    levels, n, _ = draw(4, 3)
    solver = HierarchicalSolver(n, strategy="qp")
    backend = solver.level_backends[0]
    assert isinstance(backend, ProxsuiteBackend)
    first = solver.solve(levels)
    created = backend.created
    assert created > 0 and backend.reused == 0
    second = solver.solve(levels)
    assert backend.created == created and backend.reused == created
    np.testing.assert_array_equal(first.x, second.x)
    cold = HierarchicalSolver(n, strategy="qp", warm_start=False)
    cold.solve(levels)
    cold.solve(levels)
    assert cold.level_backends[0].reused == 0  # type: ignore[attr-defined]
