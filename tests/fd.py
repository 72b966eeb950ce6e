"""Finite-difference helpers of the test suite."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

FD_STEP = 1e-6
REL_TOL = 1e-6


def central_diff(
    fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = FD_STEP
) -> np.ndarray:
    """d fun / dx by central differences, shape ``fun(x).shape + (x.size,)``."""
    x = np.asarray(x, dtype=np.float64)
    f0 = np.asarray(fun(x))
    out = np.zeros((*f0.shape, x.size))
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[k] = h
        out[..., k] = (np.asarray(fun(x + dx)) - np.asarray(fun(x - dx))) / (2 * h)
    return out


def rel_err(a: np.ndarray, b: np.ndarray, floor: float = 1e-3) -> float:
    """``max|a - b| / max(max|a|, max|b|, floor)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    scale = max(float(np.max(np.abs(a), initial=0.0)), float(np.max(np.abs(b), initial=0.0)), floor)
    return float(np.max(np.abs(a - b), initial=0.0)) / scale
