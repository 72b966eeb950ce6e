"""Finger collision avoidance as a cost (section 5.1, eqs. 34-35).

For every couple of fingers ``(i, i')`` at distance ``d_ii'`` (between their finger frames),

    c_ii' = k_ii' (d_s - d_ii') / d_ii'^2   if d_ii' <= d_s,     0 otherwise,

and ``C_CA = sum c_ii'`` (paper: ``k_ii' = 1``, ``d_s = 5 cm``). The parametrisation of eq. (18) is
the vector of the distances of the couples closer than ``d_s`` (the others do not contribute),
with ``d d_ii' / d q = (p_i - p_i')^T (J_P,i - J_P,i') / d_ii'``.

In a hierarchy of QPs each couple closer than ``d_s + margin`` gets the damper row
``d + T d_dot >= d_s``, ``d_dot >= gain (d_s - d) / T`` (:meth:`FingerCollision.rows`): the same
distances and gradients (one computation, :meth:`FingerCollision.distance_rows`).

:meth:`FingerCollision.use_backend` makes the distances and gradients of every couple one fused
function of ``q`` (the compiled loop), and :meth:`FingerCollision.cost_expression` gives
``C_CA`` to the fused ``C_Sigma`` of :meth:`~hqp_dex.constraints.WeightedCostSum.use_backend`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.cost import (
    CostExpression,
    CostValue,
    Limit,
    check_gain,
    check_nonnegative,
)
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Inequality, LimitRows
from hqp_dex.tasks.task import TaskContext

if TYPE_CHECKING:
    from hqp_dex.robots.symbolic import SymbolicKinematics
    from hqp_dex.symbolic import BufferedFunction

FloatArray = NDArray[np.float64]

__all__ = ["FingerCollision", "finger_distances"]


def finger_distances(robot: RobotModel, frames: Sequence[str]) -> FloatArray:
    """Distances between all couples of ``frames`` at the robot's configuration, ``(n_pairs,)``."""
    pts = [robot.frame_pose(f)[0] for f in frames]
    return np.array(
        [np.linalg.norm(pts[a] - pts[b]) for a, b in itertools.combinations(range(len(frames)), 2)]
    )


class FingerCollision(Limit):
    """``C_CA`` of eqs. (34)-(35) over all couples of the given finger frames.

    Args:
        frames: The finger frames.
        d_s: The safety distance [m] (paper: 5 cm).
        k: ``k_ii'`` of eq. (34) (paper: 1).
        name: Name in logs.
        weight: ``gamma`` of eq. (19).
        damper_gain: Gain of the damper of the rows, in ``(0, 1]``.
        margin: Couples closer than ``d_s + margin`` [m] get a row (farther, no tick can
            reach ``d_s``).
    """

    equation = "eqs. (34)-(35)"

    def __init__(
        self,
        frames: Sequence[str],
        *,
        d_s: float = 0.05,
        k: float = 1.0,
        name: str = "finger_collision",
        weight: float = 1.0,
        damper_gain: float = 0.5,
        margin: float = 0.1,
    ) -> None:
        super().__init__(name, weight=weight)
        self.frames = tuple(frames)
        self.pairs = tuple(itertools.combinations(range(len(self.frames)), 2))
        self.d_s, self.k = float(d_s), float(k)
        self.damper_gain = check_gain("finger collision: damper_gain", damper_gain)
        self.margin = check_nonnegative("finger collision: margin", margin)
        self._fused: BufferedFunction | None = None
        self._fused_model: object = None

    def pair_expressions(self, kin: SymbolicKinematics) -> tuple[list[Any], list[Any]]:
        """The symbolic form of :meth:`distance_rows` for every couple (in ``pairs``
        order): distances ``d_ii'`` and rows ``(p_i - p_i')^T (J_P,i - J_P,i') / d_ii'`` of every
        couple, as expressions of ``kin.q``."""
        import casadi as ca

        d = kin.robot.space.dim_p if kin.robot is not None else 3
        pts = [kin.placement(f)[0] for f in self.frames]
        jac = [kin.jacobian(f)[:d, :] for f in self.frames]
        dist, rows = [], []
        for a, b in self.pairs:
            r = pts[a] - pts[b]
            n = ca.norm_2(r)
            dist.append(n)
            rows.append(ca.mtimes(r.T, jac[a] - jac[b]) / ca.fmax(n, 1e-12))
        return dist, rows

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate the distances and gradients of every couple as one fused function of ``q``
        by ``backend`` (``"vm"``, ``"c"``; ``"python"``: Pinocchio, the reference), for every
        robot with ``robot``'s Pinocchio model.

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler.
        """
        from hqp_dex.codegen.backend import fused_buffers

        self._fused = fused_buffers(lambda: self._distance_function(robot), backend)
        self._fused_model = robot.model

    def _distance_function(self, robot: RobotModel) -> Any:
        """The distances and gradient rows of every couple as one CasADi function of ``q``."""
        import casadi as ca

        from hqp_dex.robots.symbolic import SymbolicKinematics
        from hqp_dex.symbolic import c_identifier, dense_function

        kin = SymbolicKinematics(robot, self.frames)
        dist, rows = self.pair_expressions(kin)
        return dense_function(
            f"finger_distances_{c_identifier(robot.name)}_{c_identifier(self.name)}",
            [kin.q],
            [ca.vertcat(*dist), ca.vertcat(*rows)],
            ["q"],
            ["d", "rows"],
        )

    def cost_expression(self, kin: SymbolicKinematics) -> CostExpression:
        """``C_CA`` of eqs. (34)-(35) with ``psi`` the distances of all couples (those farther
        than ``d_s`` masked out), as expressions of ``kin.q``."""
        import casadi as ca

        dist, rows = self.pair_expressions(kin)
        C = ca.SX(0.0)
        g, D = [], []
        for n, row in zip(dist, rows, strict=True):
            near = n <= self.d_s
            C += ca.if_else(near, self.k * (self.d_s - n) / (n * n), 0.0)
            g.append(ca.if_else(near, self.k * (n - 2.0 * self.d_s) / (n * n * n), 0.0))
            D.append(ca.if_else(near, row, ca.SX.zeros(row.shape)))
        return CostExpression(C, ca.vertcat(*g), ca.vertcat(*D))

    def evaluate(self, robot: RobotModel, q: FloatArray) -> CostValue:
        dist, rows = self.distance_rows(robot, self.d_s, inclusive=True)
        if not dist.size:  # no couple within d_s: no cost (the usual case, kept cheap)
            return CostValue(0.0, dist, rows, dist)
        # c = k (d_s - d) / d^2 and d/dd [k (d_s - d) / d^2] = k (d - 2 d_s) / d^3
        C = float(np.sum(self.k * (self.d_s - dist) / dist**2))
        grad = self.k * (dist - 2.0 * self.d_s) / dist**3
        return CostValue(C, dist, rows, grad)

    def distance_rows(
        self, robot: RobotModel, within: float, *, inclusive: bool = False
    ) -> tuple[FloatArray, FloatArray]:
        """Distances ``d_ii'`` [m] ``(p,)`` and their gradients ``d d_ii' / d q`` ``(p, nq)`` of
        the couples closer than ``within`` [m] (``inclusive``: or at it), at the robot's
        current configuration: the one computation of eqs. (34)-(35)'s distances."""
        _, dist, rows = self._near(robot, within, inclusive)
        return dist, rows

    def _near(
        self, robot: RobotModel, within: float, inclusive: bool
    ) -> tuple[list[tuple[int, int]], FloatArray, FloatArray]:
        """The couples closer than ``within``, their distances and gradients."""
        fused = self._fused
        if fused is not None and self._fused_model is robot.model:
            q = robot.updated_q
            if not np.array_equal(q, fused.inputs[0]):
                fused.inputs[0][:] = q
                fused.eval()
            all_d, all_rows = fused.outputs
            keep = all_d <= within if inclusive else all_d < within
            if not keep.any():
                return [], np.zeros(0), np.zeros((0, robot.nq))
            idx = np.flatnonzero(keep)
            return [self.pairs[k] for k in idx], all_d[idx], all_rows[idx]
        d = robot.space.dim_p
        pts = [robot.frame_pose(f)[0] for f in self.frames]
        near, dist, rows = [], [], []
        for a, b in self.pairs:
            r = pts[a] - pts[b]
            n = float(np.linalg.norm(r))
            if n > within if inclusive else n >= within:
                continue
            Ja = robot.frame_jacobian(self.frames[a])[:d]
            Jb = robot.frame_jacobian(self.frames[b])[:d]
            near.append((a, b))
            dist.append(n)
            rows.append(r @ (Ja - Jb) / max(n, 1e-12))
        if not rows:
            return [], np.zeros(0), np.zeros((0, robot.nq))
        return near, np.array(dist), np.vstack(rows)

    def rows(self, ctx: TaskContext, period: float) -> LimitRows:
        """Damper rows ``d_dot >= gain (d_s - d) / T`` of the couples within ``d_s + margin``
        and the cost ``C_CA`` of those within ``d_s``."""
        robot = ctx.robot
        couples, dist, G = self._near(robot, self.d_s + self.margin, False)
        if not dist.size:
            return LimitRows()
        R = np.zeros((dist.size, ctx.n))
        R[:, : robot.nq] = G
        near = dist[dist <= self.d_s]
        cost = float(np.sum(self.k * (self.d_s - near) / near**2))
        lower = self.damper_gain * (self.d_s - dist) / period
        keys = tuple(f"{self.name}:{self.frames[a]}-{self.frames[b]}" for a, b in couples)
        return LimitRows([], Inequality(R, lower, np.full(dist.size, np.inf), keys), cost)
