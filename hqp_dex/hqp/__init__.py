"""Hierarchical quadratic programming: exact lexicographic priorities with inequalities at any
level.

A hierarchy is a list of :class:`Level` (highest priority first). Level ``k`` minimises
``||A_k x - b_k||^2 + ||w_k||^2`` over slacks ``w_k`` with ``lower_k <= C_k x - w_k <= upper_k``,
subject to every higher level keeping its optimal residuals and slacks; after the last level,
``x`` is the minimal-norm vector among all lexicographic optima (Kanoun, Lamiraux & Wieber
2011; Escande, Mansard & Wieber 2014). On equality-only stacks this is the recursive
null-space law behind eq. (17) of the paper (section 3.1).

>>> import numpy as np
>>> from hqp_dex.hqp import Level, solve_hierarchy
>>> limits = Level(C=np.eye(2), lower=[-1, -1], upper=[1, 1], name="limits")
>>> task = Level(A=[[1.0, 1.0]], b=[3.0], name="task")
>>> sol = solve_hierarchy([limits, task], 2)
>>> np.round(sol.x, 6).tolist(), sol.status.value
([1.0, 1.0], 'least_violation')
>>> [(u.name, round(u.residual, 6)) for u in sol.unmet]  # which level, by how much
[('task', 1.0)]

In a control loop keep one :class:`HierarchicalSolver` and call :meth:`~HierarchicalSolver.solve`
every tick: it reuses its QP objects and warm-starts from the previous tick.
"""

from hqp_dex.hqp.cascade import CascadeSettings, LevelRecord
from hqp_dex.hqp.laws import augmented_projection_law, recursive_nullspace_law
from hqp_dex.hqp.level import Level
from hqp_dex.hqp.problem import LevelQP
from hqp_dex.hqp.solution import HierarchySolution, HierarchyStatus, LevelReport, UnmetLevel
from hqp_dex.hqp.solver import HierarchicalSolver, available_solvers, solve_hierarchy

__all__ = [
    "CascadeSettings",
    "HierarchicalSolver",
    "HierarchySolution",
    "HierarchyStatus",
    "Level",
    "LevelQP",
    "LevelRecord",
    "LevelReport",
    "UnmetLevel",
    "augmented_projection_law",
    "available_solvers",
    "recursive_nullspace_law",
    "solve_hierarchy",
]
