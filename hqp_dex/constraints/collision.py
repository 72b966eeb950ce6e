"""Finger collision avoidance as a cost (section 5.1, eqs. 34-35).

For every couple of fingers ``(i, i')`` at distance ``d_ii'`` (between their finger frames),

    c_ii' = k_ii' (d_s - d_ii') / d_ii'^2   if d_ii' <= d_s,     0 otherwise,

and ``C_CA = sum c_ii'`` (paper: ``k_ii' = 1``, ``d_s = 5 cm``). The parametrisation of eq. (18) is
the vector of the distances of the couples closer than ``d_s`` (the others do not contribute),
with ``d d_ii' / d q = (p_i - p_i')^T (J_P,i - J_P,i') / d_ii'``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.cost import ConstraintCost, CostValue
from hqp_dex.robots.robot import RobotModel

FloatArray = NDArray[np.float64]

__all__ = ["FingerCollision", "finger_distances"]


def finger_distances(robot: RobotModel, frames: Sequence[str]) -> FloatArray:
    """Distances between all couples of ``frames`` at the robot's configuration, ``(n_pairs,)``."""
    pts = [robot.frame_pose(f)[0] for f in frames]
    return np.array(
        [np.linalg.norm(pts[a] - pts[b]) for a, b in itertools.combinations(range(len(frames)), 2)]
    )


class FingerCollision(ConstraintCost):
    """``C_CA`` of eqs. (34)-(35) over all couples of the given finger frames."""

    equation = "eqs. (34)-(35)"

    def __init__(
        self,
        frames: Sequence[str],
        *,
        d_s: float = 0.05,
        k: float = 1.0,
        name: str = "finger_collision",
    ) -> None:
        super().__init__(name)
        self.frames = tuple(frames)
        self.pairs = tuple(itertools.combinations(range(len(self.frames)), 2))
        self.d_s, self.k = float(d_s), float(k)

    def evaluate(self, robot: RobotModel, q: FloatArray) -> CostValue:
        d = robot.space.dim_p
        pts = [robot.frame_pose(f)[0] for f in self.frames]
        C = 0.0
        rows, psi, grad = [], [], []
        for a, b in self.pairs:
            r = pts[a] - pts[b]
            dist = float(np.linalg.norm(r))
            if dist > self.d_s:
                continue
            C += self.k * (self.d_s - dist) / dist**2
            # d/dd [k (d_s - d) / d^2] = k (d - 2 d_s) / d^3
            grad.append(self.k * (dist - 2.0 * self.d_s) / dist**3)
            Ja = robot.frame_jacobian(self.frames[a])[:d]
            Jb = robot.frame_jacobian(self.frames[b])[:d]
            rows.append(r @ (Ja - Jb) / dist)
            psi.append(dist)
        nq = q.shape[0]
        dpsi = np.vstack(rows) if rows else np.zeros((0, nq))
        return CostValue(C, np.array(psi), dpsi, np.array(grad))

    def distance_rows(self, robot: RobotModel, within: float) -> tuple[FloatArray, FloatArray]:
        """Distances ``d_ii'`` [m] ``(p,)`` and their gradients ``d d_ii' / d q`` ``(p, nq)`` of
        the couples closer than ``within`` [m], at the robot's current configuration.

        The rows of the hard level of the HQP first stage (``d_ii' >= d_s`` linearised,
        :mod:`hqp_dex.control.hqp_stage`); the same geometry as eqs. (34)-(35)."""
        d = robot.space.dim_p
        pts = [robot.frame_pose(f)[0] for f in self.frames]
        dist, rows = [], []
        for a, b in self.pairs:
            r = pts[a] - pts[b]
            n = float(np.linalg.norm(r))
            if n >= within:
                continue
            Ja = robot.frame_jacobian(self.frames[a])[:d]
            Jb = robot.frame_jacobian(self.frames[b])[:d]
            dist.append(n)
            rows.append(r @ (Ja - Jb) / max(n, 1e-12))
        if not rows:
            return np.zeros(0), np.zeros((0, robot.nq))
        return np.array(dist), np.vstack(rows)
