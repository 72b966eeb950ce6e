"""Online planning of the desired normal forces of the holding fingertips (section 5).

The holding tips (frictional) must balance the object's weight and the forces of the other
tips. With ``x = (f_1, t_1, ..., f_h, t_h)`` the normal and tangential force components that the
holding tips apply on the object (normal along ``-n_i``, tangential along ``t_i``), the balance
is ``A x = -w_ext`` where ``A`` maps them to the object wrench about its origin and ``w_ext`` is the
external wrench (weight plus the measured forces of the other tips). Among the solutions the
planner takes the one nearest to the nominal grip ``x_ref = (f_nom, 0, ...)``:

    x = x_ref + A^+ (-w_ext - A x_ref),

which keeps the internal (squeezing) force at its nominal level; the normal components are the
desired forces of the holding tips (bounded below by ``f_min``), the tangential ones are left
to friction (their ratio to the normal forces is reported as the friction demand).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["HoldingForcePlan", "plan_holding_forces"]


@dataclass(frozen=True)
class HoldingForcePlan:
    """Result of :func:`plan_holding_forces`.

    Attributes:
        normal: Desired normal forces of the holding tips [N], ``(h,)``.
        tangential: Tangential forces friction must provide [N], ``(h,)``.
        friction_demand: ``max |t_i| / f_i`` (must stay below the friction coefficient).
        residual: Norm of the wrench left unbalanced (non-zero only when ``f_min`` binds).
    """

    normal: FloatArray
    tangential: FloatArray
    friction_demand: float
    residual: float


def plan_holding_forces(
    points: FloatArray,
    normals: FloatArray,
    origin: FloatArray,
    nominal: FloatArray,
    external_force: FloatArray,
    external_moment: float,
    *,
    f_min: float | FloatArray = 0.0,
) -> HoldingForcePlan:
    """Plan the normal forces of planar holding tips.

    Args:
        points: Contact points of the holding tips in the world [m], ``(h, 2)``.
        normals: Outward normals there, ``(h, 2)``.
        origin: Object-frame origin (moments are taken about it) [m], ``(2,)``.
        nominal: Nominal (grip) normal forces [N], ``(h,)``.
        external_force: Sum of the other forces on the object (weight included) [N], ``(2,)``.
        external_moment: Their moment about ``origin`` [N m].
        f_min: Lower bound of the planned normal forces [N] (scalar or per tip ``(h,)``).
    """
    h = points.shape[0]
    r = points - origin
    dirs = np.empty((h, 2, 2))  # per tip: the inward normal and the tangent
    dirs[:, 0] = -normals
    dirs[:, 1, 0] = -normals[:, 1]
    dirs[:, 1, 1] = normals[:, 0]
    A = np.empty((3, 2 * h))
    A[:2] = dirs.reshape(2 * h, 2).T
    A[2] = (r[:, None, 0] * dirs[:, :, 1] - r[:, None, 1] * dirs[:, :, 0]).ravel()
    x_ref = np.zeros(2 * h)
    x_ref[0::2] = nominal
    b = -np.array([external_force[0], external_force[1], external_moment])
    res = b - A @ x_ref
    try:  # minimal-norm correction; A has full row rank unless the holders are degenerate
        x = x_ref + A.T @ np.linalg.solve(A @ A.T, res)
    except np.linalg.LinAlgError:
        x = x_ref + np.linalg.lstsq(A, res, rcond=None)[0]
    fn = np.maximum(x[0::2], f_min)
    x[0::2] = fn
    ft = x[1::2]
    demand = float(np.max(np.abs(ft) / np.maximum(fn, 1e-12))) if h else 0.0
    return HoldingForcePlan(
        normal=fn, tangential=ft, friction_demand=demand, residual=float(np.linalg.norm(A @ x - b))
    )
