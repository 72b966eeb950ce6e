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

:func:`plan_holding_forces_spatial` is the same plan in 3D: each holding tip applies a normal
component, two tangential ones and, for a soft finger, a moment about its normal (section
2.2); the friction demand is then the largest ``|t_i| / f_i`` over the tangent planes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["HoldingForcePlan", "plan_holding_forces", "plan_holding_forces_spatial"]


@dataclass(frozen=True)
class HoldingForcePlan:
    """Result of :func:`plan_holding_forces`.

    Attributes:
        normal: Desired normal forces of the holding tips [N], ``(h,)``.
        tangential: Tangential forces friction must provide [N], ``(h,)``.
        friction_demand: ``max |t_i| / f_i`` (must stay below the friction coefficient).
        residual: Norm of the wrench left unbalanced (non-zero only when ``f_min`` binds).
        tangential_vectors: (Spatial plan only) the tangential forces on the object as world
            vectors [N], ``(h, 3)``; ``None`` for the planar plan.
    """

    normal: FloatArray
    tangential: FloatArray
    friction_demand: float
    residual: float
    tangential_vectors: FloatArray | None = None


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


def _tangent_basis(n: FloatArray) -> FloatArray:
    """Two unit vectors ``(2, 3)`` spanning the plane orthogonal to the unit vector ``n``."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return np.stack([t1, np.cross(n, t1)])


def plan_holding_forces_spatial(
    points: FloatArray,
    normals: FloatArray,
    origin: FloatArray,
    nominal: FloatArray,
    external_wrench: FloatArray,
    *,
    soft: NDArray[np.bool_] | None = None,
    f_min: float | FloatArray = 0.0,
) -> HoldingForcePlan:
    """Plan the normal forces of spatial holding tips (the 3D form of
    :func:`plan_holding_forces`): ``x`` holds, per tip, its normal force (along ``-n_i``), two
    tangential components and, for a soft finger, its moment about ``-n_i``; the plan is
    ``x_ref + A^+ (-w_ext - A x_ref)`` with ``x_ref`` the nominal normal forces.

    Args:
        points: Contact points of the holding tips in the world [m], ``(h, 3)``.
        normals: Outward unit normals there, ``(h, 3)``.
        origin: Where moments are taken (the object's centre) [m], ``(3,)``.
        nominal: Nominal (grip) normal forces [N], ``(h,)``.
        external_wrench: Force [N] and moment about ``origin`` [N m] of everything else on
            the object (weight, the other tips, the inertial load), ``(6,)``.
        soft: Which tips are soft fingers (transmit a moment about the normal), ``(h,)``
            (default: none).
        f_min: Lower bound of the planned normal forces [N].

    Returns:
        The plan; ``tangential`` holds the norm of each tip's tangential force [N].
    """
    h = points.shape[0]
    soft_mask = np.zeros(h, dtype=bool) if soft is None else np.asarray(soft, dtype=bool)
    cols: list[FloatArray] = []
    owner: list[tuple[int, str]] = []
    for i in range(h):
        n = normals[i] / np.linalg.norm(normals[i])
        r = points[i] - origin
        for kind, d in (("n", -n), *(("t", t) for t in _tangent_basis(n))):
            cols.append(np.concatenate([d, np.cross(r, d)]))
            owner.append((i, kind))
        if soft_mask[i]:
            cols.append(np.concatenate([np.zeros(3), -n]))
            owner.append((i, "m"))
    A = np.array(cols).T if cols else np.zeros((6, 0))
    is_n = np.array([k == "n" for _, k in owner], dtype=bool)
    x_ref = np.zeros(A.shape[1])
    x_ref[is_n] = nominal
    b = -np.asarray(external_wrench, dtype=np.float64)
    x = x_ref + np.linalg.lstsq(A, b - A @ x_ref, rcond=None)[0]  # minimal-norm correction
    fn = np.maximum(x[is_n], f_min)
    x[is_n] = fn
    ft = np.zeros(h)
    vectors = np.zeros((h, 3))
    for i in range(h):
        sel = [k for k, (j, kind) in enumerate(owner) if j == i and kind == "t"]
        ft[i] = float(np.linalg.norm(x[sel]))
        vectors[i] = A[:3, sel] @ x[sel]
    demand = float(np.max(ft / np.maximum(fn, 1e-12))) if h else 0.0
    return HoldingForcePlan(
        normal=fn,
        tangential=ft,
        friction_demand=demand,
        residual=float(np.linalg.norm(A @ x - b)),
        tangential_vectors=vectors,
    )
