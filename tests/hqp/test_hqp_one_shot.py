"""``solve_hierarchy`` reuses its solvers between calls, and its results never show it: each
call gives what a newly built solver gives, bit for bit. Solvers set their backends up
lazily."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest
from hqp_helpers import draw

from hqp_dex.hqp import HierarchicalSolver, HierarchySolution, Level, solve_hierarchy
from hqp_dex.hqp import solver as solver_module
from hqp_dex.hqp.backends import LazyBackend, ProxsuiteBackend


def _fresh(levels: tuple[Level, ...], n: int, **options: Any) -> HierarchySolution:
    return HierarchicalSolver(n, **options).solve(levels)


def _same(a: HierarchySolution, b: HierarchySolution) -> None:
    np.testing.assert_array_equal(a.x, b.x)
    assert a.path == b.path and a.met == b.met
    np.testing.assert_array_equal(a.residual_norms, b.residual_norms)
    assert [r._replace(time=0.0) for r in a.records] == [r._replace(time=0.0) for r in b.records]


@pytest.mark.parametrize(
    "options",
    [{}, {"strategy": "qp"}, {"strategy": "cascade"}, {"damping": 0.1}, {"warm_start": False}],
    ids=["auto", "qp", "cascade", "damped", "cold"],
)
def test_one_shot_results_are_a_fresh_solvers_whatever_was_solved_before(
    options: dict[str, Any],
) -> None:
    """Random hierarchies (every path, several sizes) solved one after another, twice over in
    a shuffled order: each result equals a fresh solver's bit for bit, and the solutions of
    the earlier calls are not changed by the later ones."""
    draws = [draw(31, i) for i in range(24)]
    kept: list[tuple[HierarchySolution, HierarchySolution]] = []
    order = list(range(len(draws))) * 2
    np.random.default_rng(0).shuffle(order)
    for i in order:
        levels, n, _ = draws[i]
        one_shot = solve_hierarchy(levels, n, **options)
        fresh = _fresh(levels, n, **options)
        _same(one_shot, fresh)
        kept.append((one_shot, fresh))
    for one_shot, fresh in kept:  # read after every later call
        _same(one_shot, fresh)
        assert [r.satisfied for r in one_shot.levels] == [r.satisfied for r in fresh.levels]


def test_the_kept_solvers_are_reused_per_thread_and_bounded() -> None:
    levels, n, _ = draw(31, 0)
    solve_hierarchy(levels, n)
    kept = solver_module._one_shot.solvers
    before = dict(kept)
    solve_hierarchy(levels, n)
    assert dict(kept) == before  # the same solver, reused
    for k in range(2 * solver_module.ONE_SHOT_SOLVERS):
        solve_hierarchy(levels, n, rank_tol=1e-10 * (k + 2))
    assert len(kept) == solver_module.ONE_SHOT_SOLVERS
    # n = 3, 3 as a numpy integer, damping 0 and 0.0: told apart (no solver of another
    # type's arguments is reused without its checks)
    box = [Level(C=np.eye(3), lower=-np.ones(3), upper=np.ones(3)), Level(A=np.ones((1, 3)))]
    x = solve_hierarchy(box, 3).x
    np.testing.assert_array_equal(solve_hierarchy(box, np.int64(3)).x, x)  # type: ignore[arg-type]
    np.testing.assert_array_equal(solve_hierarchy(box, 3, damping=0).x, x)

    seen: list[object] = []

    def other_thread() -> None:
        solve_hierarchy(levels, n)
        seen.append(solver_module._one_shot.solvers)

    t = threading.Thread(target=other_thread)
    t.start()
    t.join()
    assert len(seen) == 1 and seen[0] is not kept


def test_threads_get_the_same_results() -> None:
    draws = [draw(31, i) for i in range(12)]
    expected = [_fresh(levels, n).x for levels, n, _ in draws]
    errors: list[str] = []

    def work(offset: int) -> None:
        for j in range(3 * len(draws)):
            i = (j + offset) % len(draws)
            levels, n, _ = draws[i]
            if not np.array_equal(solve_hierarchy(levels, n).x, expected[i]):
                errors.append(f"draw {i}")

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []


def test_options_without_a_key_get_a_solver_of_their_own() -> None:
    """A settings value that is not plain data (here a list) cannot key a kept solver: the
    call builds one for itself, with the same result."""
    levels, n, _ = draw(31, 3)
    settings = {"max_iter": 500, "note": ["not", "hashable"]}
    with pytest.raises(TypeError):
        solver_module._frozen(settings)
    sol = solve_hierarchy(levels, n, strategy="qp", solver_settings={"max_iter": 500})
    np.testing.assert_array_equal(
        sol.x, _fresh(levels, n, strategy="qp", solver_settings={"max_iter": 500}).x
    )
    assert solver_module._frozen({"a": (1, 2.0)}) != solver_module._frozen({"a": (1, 2)})


def test_backends_are_set_up_when_first_needed() -> None:
    limits = Level(C=np.eye(3), lower=-np.ones(3), upper=np.ones(3))
    solver = HierarchicalSolver(3)
    assert solver.backends[0] == "proxsuite"
    lazy = solver._backends
    assert all(isinstance(b, LazyBackend) and not b.built for b in lazy)
    solver.solve([limits, Level(A=np.ones((1, 3)))])  # the stacked path: no QP
    assert not any(b.built for b in lazy)  # type: ignore[attr-defined]
    solver.reset()
    qp = HierarchicalSolver(3, strategy="qp")
    qp.solve([limits, Level(A=np.ones((1, 3)), b=[5.0])])
    assert qp._backends[0].built  # type: ignore[attr-defined]
    assert not any(b.built for b in qp._backends[1:])  # type: ignore[attr-defined]
    assert isinstance(qp.level_backends[0], ProxsuiteBackend)
    assert all(b.built for b in qp._backends)  # type: ignore[attr-defined]
