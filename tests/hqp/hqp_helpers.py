"""Shared helpers of the hierarchical QP tests: seeded random hierarchies and their
independent reference solutions (cached, since several test files compare against them).

(A helper module with a unique name, not a ``conftest.py``: test modules of other folders
import their own ``conftest`` by name, and a second one would shadow it.)"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import numpy as np
from hqp_reference import ReferenceSolution, random_hierarchy, reference_solve

from hqp_dex.hqp import Level, available_solvers

#: Draws whose reference solution is this large are redrawn: the interior-point reference is
#: then not accurate to the 1e-7 the tests ask for (ill-conditioned random rows, not a
#: property of the solver under test).
MAX_REFERENCE_NORM = 1e3


class Draw(NamedTuple):
    """A random hierarchy and its reference solution."""

    levels: tuple[Level, ...]
    n: int
    ref: ReferenceSolution


@functools.lru_cache(maxsize=4096)
def draw(seed: int, index: int) -> Draw:
    """The ``index``-th random hierarchy of stream ``seed`` and its reference solution."""
    rng = np.random.default_rng([seed, index])
    while True:
        n = int(rng.integers(2, 9))
        levels = random_hierarchy(rng, n, int(rng.integers(2, 6)))
        ref = reference(levels, n)
        if np.abs(ref.x).max() <= MAX_REFERENCE_NORM:
            return Draw(tuple(levels), n, ref)


def reference(levels: list[Level] | tuple[Level, ...], n: int) -> ReferenceSolution:
    """Reference solution (clarabel, level QPs in ``(x, w)``)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return reference_solve(list(levels), n)


def level_backends() -> list[str]:
    """Installed backends of the cascade (every name but the whole-hierarchy DAQP mode)."""
    return [s for s in available_solvers() if s != "daqp-hierarchical"]


def assert_matches_reference(
    sol_x: np.ndarray,
    sol_norms: np.ndarray,
    ref: ReferenceSolution,
    *,
    rtol_levels: float = 1e-7,
    rtol_x: float = 1e-6,
    context: str = "",
) -> None:
    """Per-level residual norms within ``rtol_levels`` (relative to ``max(1, norm)``) and
    ``x`` within ``rtol_x`` (relative to ``max(1, ||x_ref||_inf)``)."""
    norms = ref.level_norms
    dn = np.abs(sol_norms - norms) / np.maximum(1.0, norms)
    assert dn.max() <= rtol_levels, f"{context}: level norms {sol_norms} vs reference {norms}"
    dx = np.abs(sol_x - ref.x).max() / max(1.0, float(np.abs(ref.x).max()))
    assert dx <= rtol_x, f"{context}: x {sol_x} vs reference {ref.x} (relative {dx:.2e})"
