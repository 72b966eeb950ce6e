"""The space a system moves in: planar (twists of 3 components) or spatial (6 components).

Planar and spatial systems share one code path in hqp_dex: every formula of the paper is
written once, against the symbolic (CasADi) operations of a :class:`Space`; the few numeric
helpers (orientation errors, Euler angles) work on numpy arrays. The planar space is the
restriction of the spatial one to motions in the ``x-y`` plane: positions have 2 components,
orientations are rotations about ``z`` (an angle), angular velocities have 1 component.

========================  =====================  =========================
quantity                  planar                 spatial
========================  =====================  =========================
position ``p``            (2,) [m]               (3,) [m]
rotation ``R``            (2, 2)                 (3, 3)
angular velocity ``w``    (1,) [rad/s]           (3,) [rad/s]
twist ``v = (p_dot, w)``  (3,) (eq. 2)           (6,) (eq. 2)
chart coordinates ``xi``  (1,) (curve)           (2,) (surface)
contact angles ``theta``  (1,)                   (3,) XYZ Euler angles
========================  =====================  =========================

The two operations that carry the difference are the *moment-arm operator*
:meth:`Space.cross_matrix` (``S(r)`` of the paper in 3-D, the row ``[-r_y, r_x]`` in 2-D) and
:meth:`Space.angular_map` (how a rotation acts on angular velocities: ``R`` in 3-D, ``1`` in
2-D).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["PLANAR", "SPATIAL", "Space"]


@dataclass(frozen=True)
class Space:
    """Dimensions and elementary operations of the planar or the spatial case.

    Attributes:
        name: ``"planar"`` or ``"spatial"``.
        dim_p: Number of position components (2 or 3).
        dim_w: Number of angular-velocity components (1 or 3).
        dim_xi: Number of chart coordinates of an object surface (1 or 2).
        dim_theta: Number of contact angles of the ball-and-socket pair (1 or 3).
        pin_rows: Rows of a Pinocchio 6-D twist ``(v_x, v_y, v_z, w_x, w_y, w_z)`` kept in
            this space.
    """

    name: str
    dim_p: int
    dim_w: int
    dim_xi: int
    dim_theta: int
    pin_rows: tuple[int, ...]

    @property
    def dim_twist(self) -> int:
        """Components of a twist ``(p_dot, w)``, 3 (planar) or 6 (spatial)."""
        return self.dim_p + self.dim_w

    @property
    def dim_eta(self) -> int:
        """Components of the full contact vector ``eta = (xi, theta)`` (2 or 5)."""
        return self.dim_xi + self.dim_theta

    @property
    def is_planar(self) -> bool:
        return self.dim_p == 2

    # ------------------------------------------------------------------ symbolic ops (CasADi)

    def cross_matrix(self, r: Any) -> Any:
        """Moment-arm operator ``X(r)``, shape ``(dim_w, dim_p)``: ``moment = X(r) f``.

        Spatial: the skew-symmetric matrix ``S(r)`` of the paper (``S(r) f = r x f``).
        Planar: the row ``[-r_y, r_x]`` (``r x f`` reduced to its ``z`` component).
        The velocity of a point at ``r`` from the origin of a body with angular velocity ``w``
        is ``w x r = X(r)^T w`` in both spaces. Symbolic (CasADi SX/MX).
        """
        if self.is_planar:
            return _hcat([-r[1], r[0]])
        return _skew_sym(r)

    def angular_map(self, R: Any) -> Any:
        """How a rotation acts on angular velocities: ``R`` (spatial), ``[[1]]`` (planar)."""
        if self.is_planar:
            return ca.DM.eye(1)
        return R

    def vee(self, W: Any) -> Any:
        """Angular velocity of a skew-symmetric matrix ``W = R_dot R^T`` (shape ``(dim_w,)``)."""
        if self.is_planar:
            return _vcat([W[1, 0]])
        return _vcat([W[2, 1], W[0, 2], W[1, 0]])

    def contact_rotation(self, theta: Any) -> Any:
        """Rotation ``R_c^f(theta)`` of the ball-and-socket pair (section 2.2).

        Spatial: XYZ Euler angles, ``R = R_x(theta_1) R_y(theta_2) R_z(theta_3)``;
        ``theta_1, theta_2`` are the swing, ``theta_3`` the twist about the contact normal.
        Planar: the rotation by ``theta_1`` about ``z``.
        """
        if self.is_planar:
            return _rot2(theta[0])
        return _rotx(theta[0]) @ _roty(theta[1]) @ _rotz(theta[2])

    def contact_H(self, theta: Any) -> Any:
        """Matrix ``H(theta)`` with ``w_{f,c}^f = H(theta) theta_dot`` (before eq. 9).

        Spatial, XYZ Euler angles: ``H = [e_x, R_x(theta_1) e_y, R_x(theta_1) R_y(theta_2) e_z]``,
        singular at ``theta_2 = +-pi/2`` (a parametrisation singularity only, as the paper notes).
        Planar: ``[[1]]``.
        """
        if self.is_planar:
            return ca.DM.eye(1)
        Rx = _rotx(theta[0])
        Rxy = Rx @ _roty(theta[1])
        return _hcat([ca.DM([1.0, 0.0, 0.0]), Rx[:, 1], Rxy[:, 2]])

    # ------------------------------------------------------------------ numeric helpers

    def orientation_error(self, R_d: FloatArray, R: FloatArray) -> FloatArray:
        """Orientation error ``e_O`` (shape ``(dim_w,)``, [rad]) such that ``R_d = exp(S(e_O)) R``.

        It is the rotation vector of ``R_d R^T`` (the angle difference, wrapped to
        ``(-pi, pi]``, in the planar case); ``e_O = 0`` iff ``R = R_d``, and near zero it is the
        first-order error used by closed-loop inverse kinematics (eq. 15).
        """
        E = R_d @ R.T
        if self.is_planar:
            return np.array([math.atan2(E[1, 0], E[0, 0])])
        return rotation_vector(E)

    def angles_from_contact_rotation(self, R: FloatArray) -> FloatArray:
        """Inverse of :meth:`contact_rotation`: the angles ``theta`` of ``R_c^f``.

        Spatial: XYZ Euler angles with ``theta_2`` in ``[-pi/2, pi/2]``. Planar: the angle.
        """
        if self.is_planar:
            return np.array([math.atan2(R[1, 0], R[0, 0])])
        t2 = math.asin(max(-1.0, min(1.0, R[0, 2])))
        t1 = math.atan2(-R[1, 2], R[2, 2])
        t3 = math.atan2(-R[0, 1], R[0, 0])
        return np.array([t1, t2, t3])

    def rotation(self, angles: FloatArray) -> FloatArray:
        """Numeric rotation: planar angle ``(phi,)``, or spatial rotation vector ``(3,)``."""
        a = np.asarray(angles, dtype=np.float64)
        if self.is_planar:
            c, s = math.cos(float(a[0])), math.sin(float(a[0]))
            return np.array([[c, -s], [s, c]])
        return rotation_matrix(a)


#: The planar space (motions in the ``x-y`` plane). Positions ``(2,)``, angular velocities
#: ``(1,)``, twists ``(3,)``, one chart coordinate (curves), one contact angle.
PLANAR = Space("planar", dim_p=2, dim_w=1, dim_xi=1, dim_theta=1, pin_rows=(0, 1, 5))
#: The spatial space. Positions ``(3,)``, angular velocities ``(3,)``, twists ``(6,)``, two
#: chart coordinates (surfaces), three contact angles (XYZ Euler angles).
SPATIAL = Space("spatial", dim_p=3, dim_w=3, dim_xi=2, dim_theta=3, pin_rows=(0, 1, 2, 3, 4, 5))


# -------------------------------------------------------------------------------------------
# Rotations (numpy)
# -------------------------------------------------------------------------------------------


def rotation_matrix(rotvec: FloatArray) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues' formula), shape ``(3, 3)``."""
    w = np.asarray(rotvec, dtype=np.float64)
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * (K @ K)


def rotation_vector(R: FloatArray) -> FloatArray:
    """Rotation vector of a rotation matrix (inverse of :func:`rotation_matrix`), ``(3,)``."""
    c = max(-1.0, min(1.0, 0.5 * (float(np.trace(R)) - 1.0)))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return 0.5 * v
    if math.pi - th < 1e-6:
        # Near pi: axis from the symmetric part, sign from v.
        M = 0.5 * (R + np.eye(3))
        k = int(np.argmax(np.diag(M)))
        axis = M[:, k] / math.sqrt(max(M[k, k], 1e-300))
        if float(axis @ v) < 0.0:
            axis = -axis
        return th * axis / np.linalg.norm(axis)
    return th / (2.0 * math.sin(th)) * v


# -------------------------------------------------------------------------------------------
# Elementary symbolic matrices (CasADi SX/MX; DM constants where needed)
# -------------------------------------------------------------------------------------------


def _vcat(items: list[Any]) -> Any:
    return ca.vertcat(*items)


def _hcat(items: list[Any]) -> Any:
    return ca.horzcat(*items)


def _skew_sym(r: Any) -> Any:
    z = ca.DM(0)
    return ca.vertcat(
        ca.horzcat(z, -r[2], r[1]),
        ca.horzcat(r[2], z, -r[0]),
        ca.horzcat(-r[1], r[0], z),
    )


def skew(r: FloatArray) -> FloatArray:
    """Skew-symmetric matrix ``S(r)`` of a 3-vector (numpy), ``S(r) f = r x f``."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _mat(rows: list[list[Any]]) -> Any:
    return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def _rot2(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return _mat([[c, -s], [s, c]])


def _rotx(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return _mat([[1, 0, 0], [0, c, -s], [0, s, c]])


def _roty(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return _mat([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rotz(a: Any) -> Any:
    c, s = ca.cos(a), ca.sin(a)
    return _mat([[c, -s, 0], [s, c, 0], [0, 0, 1]])
