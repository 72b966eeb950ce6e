"""The Level container, and the package doctest."""

from __future__ import annotations

import doctest

import numpy as np

import hqp_dex.hqp
from hqp_dex.hqp import Level


def test_defaults() -> None:
    lv = Level(A=[[1.0, 2.0]], name="task")
    np.testing.assert_array_equal(lv.b, [0.0])
    assert (lv.m, lv.p, lv.n, lv.n_rows) == (1, 0, 2, 1)
    assert lv.C.shape == (0, 2) and lv.damping is None
    lim = Level(C=np.eye(2))
    np.testing.assert_array_equal(lim.lower, [-np.inf, -np.inf])
    np.testing.assert_array_equal(lim.upper, [np.inf, np.inf])
    empty = Level(n=3)
    assert (empty.m, empty.p, empty.n) == (0, 0, 3)
    assert "task" in repr(lv) and "equalities=1" in repr(lv)


def test_residuals_slacks_and_cost() -> None:
    lv = Level(
        A=[[1.0, 0.0]], b=[1.0], C=[[0.0, 1.0], [1.0, 1.0]], lower=[-1.0, -np.inf], upper=[1.0, 0.5]
    )
    x = np.array([2.0, 3.0])
    np.testing.assert_allclose(lv.residual(x), [1.0])
    np.testing.assert_allclose(lv.slack(x), [2.0, 4.5])  # C x - clip(C x, lower, upper)
    np.testing.assert_allclose(lv.slacks(x), [1.0, 2.0, 4.5])
    assert lv.cost(x) == 1.0 + 4.0 + 4.5**2
    inside = np.array([0.25, 0.0])
    np.testing.assert_allclose(lv.slack(inside), [0.0, 0.0])


def test_arrays_are_not_copied() -> None:
    A = np.eye(3)
    assert Level(A=A).A is A


def test_package_doctest() -> None:
    result = doctest.testmod(hqp_dex.hqp, verbose=False)
    assert result.failed == 0 and result.attempted > 0
