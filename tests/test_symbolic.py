"""Buffered evaluation of CasADi functions and C code generation."""

from __future__ import annotations

import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from hqp_dex.exceptions import ShapeError
from hqp_dex.symbolic import BufferedFunction, dense_function, generate_c


def _fun() -> ca.Function:
    x = ca.SX.sym("x", 3)
    R = ca.SX.sym("R", 2, 2)
    sparse = ca.vertcat(ca.horzcat(x[0], 0), ca.horzcat(0, x[1] * x[2]))  # structural zeros
    return dense_function(
        "f", [x, R], [ca.sin(x), R @ R.T + sparse, ca.dot(x, x)], ["x", "R"], ["s", "M", "n"]
    )


def test_buffered_evaluation_equals_the_ordinary_call():
    f = _fun()
    bf = BufferedFunction(f)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(size=3)
        R = rng.normal(size=(2, 2))
        ref = [np.array(v) for v in f(x, R)]
        bf.inputs[0][:] = x
        bf.inputs[1][:] = R  # natural (row, column) indexing
        bf.eval()
        np.testing.assert_allclose(bf.outputs[0], ref[0].ravel())
        np.testing.assert_allclose(bf.outputs[1], ref[1])
        assert bf.output("n")[0] == pytest.approx(float(ref[2].item()))
    out = bf(np.ones(3), np.eye(2))
    np.testing.assert_allclose(out[1], np.eye(2) + np.diag([1.0, 1.0]))


def test_buffered_function_errors():
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("g", [x], [ca.diag(x)])
    with pytest.raises(ShapeError, match="dense"):
        BufferedFunction(sparse)
    bf = BufferedFunction(_fun())
    with pytest.raises(ShapeError):
        bf(np.ones(2), np.eye(2))
    with pytest.raises(ShapeError):
        bf(np.ones(3))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_generated_c_compiles_and_matches(repo_tmp, exchange):
    """The symbolic kinematics of an extended finger exported to C, compiled, loaded back."""
    f = exchange.fingers[2].f_kinematics
    src = generate_c([f], repo_tmp, "finger_kin")
    so = repo_tmp / "finger_kin.so"
    subprocess.run(["gcc", "-fPIC", "-shared", "-O2", str(src), "-o", str(so)], check=True)
    ext = ca.external(f.name(), str(so))
    args = [np.array([0.3, 0.2]), np.eye(2), np.array([0.5, 0.1]), 1e-3]
    for a, b in zip(f(*args), ext(*args), strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-14)
