"""Every installed QP backend passes the same correctness tests.

With ``strategy="qp"`` every level (and the minimal-norm stage) goes through the backend under
test; the cascade then refines each backend solution to the exact optimum of its active set
and checks the KKT conditions (``exact`` in the level records). Tolerances per backend:

* active-set and interior-point solvers (proxsuite, proxqp, quadprog, daqp, clarabel, piqp):
  the tolerances of the issue, 1e-7 on level norms and 1e-6 on ``x``;
* osqp (ADMM, first order): its solutions are accurate to about its ``eps`` (1e-9 here) only;
  when the refinement from its active set does not verify, the level keeps the ADMM solution,
  so its tolerances are ten times looser. No backend is excluded.

A backend that fails on a level falls back to another one; the test also checks that this
stays rare, so that the backend under test is what is being tested.
"""

from __future__ import annotations

import numpy as np
import pytest
from hqp_helpers import assert_matches_reference, draw, level_backends

from hqp_dex.hqp import HierarchicalSolver

TOLERANCES = {"osqp": (1e-6, 1e-5)}
DEFAULT_TOL = (1e-7, 1e-6)
DRAWS = 60


@pytest.mark.parametrize("backend", level_backends())
def test_backend_matches_reference(backend: str) -> None:
    rtol_levels, rtol_x = TOLERANCES.get(backend, DEFAULT_TOL)
    qp_levels = fallbacks = used = inexact = 0
    for i in range(DRAWS):
        levels, n, ref = draw(2, i)
        sol = HierarchicalSolver(n, solver=backend, strategy="qp").solve(levels)
        assert np.isfinite(sol.x).all()
        assert_matches_reference(
            sol.x,
            sol.residual_norms,
            ref,
            rtol_levels=rtol_levels,
            rtol_x=rtol_x,
            context=f"{backend} draw {i}",
        )
        for rec in (*sol.records, sol.final):
            assert rec is not None
            if rec.strategy == "qp":
                qp_levels += 1
                fallbacks += rec.fallback
                used += rec.backend == backend
                inexact += not rec.exact
    assert qp_levels >= 100
    assert fallbacks <= 0.05 * qp_levels, f"{backend}: {fallbacks}/{qp_levels} fallbacks"
    assert used >= 0.95 * qp_levels
    assert inexact <= 0.05 * qp_levels


@pytest.mark.parametrize("backend", level_backends())
def test_backend_on_a_known_hierarchy(backend: str) -> None:
    """Limits, a task that violates them, a task below: the answer is known in closed form.

    ``|x_i| <= 1``; level 1 wants ``x_0 + x_1 = 3`` (best: ``x_0 = x_1 = 1``, residual 1);
    level 2 wants ``x_2 = 5`` (best: ``x_2 = 1``, residual 4); ``x_3`` is free and zero."""
    from hqp_dex.hqp import Level

    levels = [
        Level(C=np.eye(4), lower=-np.ones(4), upper=np.ones(4), name="limits"),
        Level(A=[[1.0, 1.0, 0.0, 0.0]], b=[3.0], name="task"),
        Level(A=[[0.0, 0.0, 1.0, 0.0]], b=[5.0], name="second"),
    ]
    sol = HierarchicalSolver(4, solver=backend, strategy="qp").solve(levels)
    rtol = TOLERANCES.get(backend, DEFAULT_TOL)[1]
    np.testing.assert_allclose(sol.x, [1.0, 1.0, 1.0, 0.0], atol=rtol)
    np.testing.assert_allclose(sol.residual_norms, [0.0, 1.0, 4.0], atol=rtol)
    assert [r.backend for r in sol.records] == [backend] * 3
