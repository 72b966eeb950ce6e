"""Differential kinematics of an extended finger (section 2.2, eqs. 4-13).

An *extended finger* is the kinematic chain from the base frame through the active joints
``q_i`` of arm and finger, then through the passive contact joints ``eta_i`` (the contact point
``xi_i`` on the object and the ball-and-socket angles ``theta_i``) and the pad compression
``delta_l_i``, to the object frame. Its direct kinematics gives the object pose implied by
``(q_i, eta_i, delta_l_i)``:

    R_o = R_f R_c^f(theta) R_c^o(xi)^T,        o_o = o_f - R_o (c^o(xi) + (l - delta_l) n^o(xi))

(from ``R_c = R_o R_c^o = R_f R_c^f`` and eq. 4), and its differential kinematics is eq. (12):

    J_f q_dot + J_eta eta_dot + J_delta_l delta_l_dot = G^T v_o

with, writing ``rho = l - delta_l``, ``r = R_o (c^o + rho n^o) = o_f - o_o`` and ``X(r)`` the
moment-arm operator of the space (``S(r)`` in 3-D):

    G       = [[I, 0], [X(r), I]]                                  (grasp matrix, t x t)
    J_xi    = [[R_o dc^o/dxi], [R_o C(xi)]]                         (eq. 8)
    J'_xi   = [[rho R_o dn^o/dxi], [0]]                             (after eq. 11)
    J_theta = [[0], [R_f H(theta)]]                                 (after eq. 11)
    J_eta   = [-(J_xi + J'_xi), J_theta]  (columns of the varying contact variables)
    J_delta_l = [[R_o n^o], [0]]

where ``R`` acting on angular rows means :meth:`~hqp_dex.spaces.Space.angular_map` (``1`` in
the plane).

Corrections to the printed equations (verified by the finite-difference tests of eq. 12):

- eq. (5) prints ``S(c_i^o) w_o``; the velocity of the contact point is ``w_o x (R_o c^o) =
  S(R_o c^o)^T w_o``, which is what ``G_xi^T`` of eq. (8) gives.
- eq. (10) prints ``delta_l R_o_dot n``; the term is ``delta_l_dot R_o n`` (hence ``J_delta_l``).
- ``G_delta_l`` after eq. (11) prints the block ``(delta_l - l) S(R_o n)``; consistency with
  eq. (10) requires ``(l - delta_l) S(R_o n)``, so that ``G = G_xi + G_delta_l`` has the lever
  arm ``o_f - o_o = R_o (c^o + (l - delta_l) n^o)``: the velocity it maps ``v_o`` to is that of
  the finger-frame origin, the point whose velocity ``J_P q_dot`` is.

``R_o`` in these matrices is the object orientation implied by the finger itself (its direct
kinematics), so that eq. (12) holds identically along any motion of ``(q, eta, delta_l)`` with
``v_o`` the twist of that implied pose; at a consistent grasp all fingers imply the same pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.contact.contact_type import ContactType
from hqp_dex.contact.pad import SoftPad
from hqp_dex.surfaces.surface import Surface
from hqp_dex.symbolic import BufferedFunction, c_identifier, dense_function

FloatArray = NDArray[np.float64]

__all__ = ["ExtendedFinger", "ExtendedFingerKinematics"]


@dataclass(frozen=True)
class ExtendedFingerKinematics:
    """Numeric kinematics of one extended finger (copies).

    Attributes:
        p_o: Object position implied by the finger, ``(d,)`` [m].
        R_o: Object orientation implied by the finger, ``(d, d)``.
        G: Grasp matrix ``G_i``, ``(t, t)``.
        J_eta: ``J_eta_i`` of eq. (12) (varying contact variables only), ``(t, n_eta)``.
        J_eta_full: The same for all of ``eta_full = (xi, theta)``, ``(t, dim_eta)``.
        J_delta_l: ``J_delta_l_i``, ``(t,)`` [per m].
        contact_point: Contact point ``o_c = o_o + R_o c^o(xi)`` in the base frame, ``(d,)`` [m].
        normal: Outward normal ``R_o n^o(xi)`` in the base frame, ``(d,)``.
    """

    p_o: FloatArray
    R_o: FloatArray
    G: FloatArray
    J_eta: FloatArray
    J_eta_full: FloatArray
    J_delta_l: FloatArray
    contact_point: FloatArray
    normal: FloatArray


class ExtendedFinger:
    """A finger of the robot in contact with the object surface, as an extended finger.

    Args:
        frame: Name of the finger frame ``Sigma_f`` in the robot model.
        surface: The object surface.
        contact_type: One of the three contact types (enum or its value string).
        pad: The soft pad.
        name: Finger name (defaults to ``frame``).

    Attributes:
        varying: Indices into ``eta_full`` of the passive joints ``eta_i`` (the varying ones).
        n_eta: Number of passive joints ``n_ci``.
        f_kinematics: ``casadi.Function`` ``(p_f, R_f, eta, delta_l) -> (p_o, R_o, G, J_eta,
            J_eta_full, J_delta_l, o_c, n)``, built once.
        buffer: :class:`BufferedFunction` of ``f_kinematics`` for the per-tick path.

    Raises:
        UnknownContactTypeError: ``contact_type`` is not one of the three.
    """

    def __init__(
        self,
        frame: str,
        surface: Surface,
        contact_type: ContactType | str,
        pad: SoftPad,
        *,
        name: str | None = None,
    ) -> None:
        self.frame = frame
        self.name = name or frame
        self.surface = surface
        self.space = surface.space
        self.contact_type = ContactType.parse(contact_type)
        self.pad = pad
        mask = self.contact_type.varying_mask(self.space)
        self.varying = np.flatnonzero(mask)
        self.fixed = np.flatnonzero(~mask)
        self.n_eta = int(mask.sum())
        self.f_kinematics = self._build()
        self.buffer = BufferedFunction(self.f_kinematics)

    # ------------------------------------------------------------------ symbolic

    def expressions(self, p_f: ca.SX, R_f: ca.SX, eta: ca.SX, delta_l: ca.SX) -> dict[str, ca.SX]:
        """The symbolic quantities of eqs. (4)-(12) (see the module docstring)."""
        sp = self.space
        d, w = sp.dim_p, sp.dim_w
        xi, theta = eta[: sp.dim_xi], eta[sp.dim_xi :]
        g = self.surface.geometry_expressions(xi)
        rho = self.pad.rest_length - delta_l
        R_o = R_f @ sp.contact_rotation(theta) @ g.R.T
        r = R_o @ (g.c + rho * g.n)
        p_o = p_f - r
        G = ca.vertcat(
            ca.horzcat(ca.DM.eye(d), ca.DM.zeros(d, w)),
            ca.horzcat(sp.cross_matrix(r), ca.DM.eye(w)),
        )
        J_xi = ca.vertcat(R_o @ g.c_xi, sp.angular_map(R_o) @ g.C)
        J_xi_prime = ca.vertcat(rho * (R_o @ g.n_xi), ca.DM.zeros(w, sp.dim_xi))
        J_theta = ca.vertcat(
            ca.DM.zeros(d, sp.dim_theta), sp.angular_map(R_f) @ sp.contact_H(theta)
        )
        J_eta_full = ca.horzcat(-(J_xi + J_xi_prime), J_theta)
        cols = [J_eta_full[:, int(j)] for j in self.varying]
        J_eta = ca.horzcat(*cols) if cols else ca.DM.zeros(sp.dim_twist, 0)
        J_dl = ca.vertcat(R_o @ g.n, ca.DM.zeros(w))
        return {
            "p_o": p_o,
            "R_o": R_o,
            "G": G,
            "J_eta": J_eta,
            "J_eta_full": J_eta_full,
            "J_delta_l": J_dl,
            "o_c": p_o + R_o @ g.c,
            "n": R_o @ g.n,
        }

    def _build(self) -> ca.Function:
        sp = self.space
        p_f = ca.SX.sym("p_f", sp.dim_p)
        R_f = ca.SX.sym("R_f", sp.dim_p, sp.dim_p)
        eta = ca.SX.sym("eta", sp.dim_eta)
        dl = ca.SX.sym("delta_l")
        ex = self.expressions(p_f, R_f, eta, dl)
        names = ["p_o", "R_o", "G", "J_eta", "J_eta_full", "J_delta_l", "o_c", "n"]
        return dense_function(
            f"extended_finger_{c_identifier(self.name)}",
            [p_f, R_f, eta, dl],
            [ex[k] for k in names],
            ["p_f", "R_f", "eta", "delta_l"],
            names,
        )

    # ------------------------------------------------------------------ numeric

    def kinematics(
        self, p_f: ArrayLike, R_f: ArrayLike, eta_full: ArrayLike, delta_l: float
    ) -> ExtendedFingerKinematics:
        """Numeric kinematics at a finger-frame pose and contact state (copies).

        Args:
            p_f: Finger-frame origin ``o_f``, ``(d,)`` [m].
            R_f: Finger-frame orientation ``R_f``, ``(d, d)``.
            eta_full: All contact variables ``(xi, theta)``, ``(dim_xi + dim_theta,)``.
            delta_l: Pad compression [m].
        """
        sp = self.space
        pf = as_array("p_f", p_f, (sp.dim_p,))
        Rf = as_array("R_f", R_f, (sp.dim_p, sp.dim_p))
        eta = as_array("eta_full", eta_full, (sp.dim_eta,))
        self.surface.check_domain(eta[: sp.dim_xi])
        out = self.buffer(pf, Rf, eta, float(delta_l))
        c = [np.array(o) for o in out]
        return ExtendedFingerKinematics(
            p_o=c[0],
            R_o=c[1],
            G=c[2],
            J_eta=c[3].reshape(sp.dim_twist, self.n_eta),
            J_eta_full=c[4],
            J_delta_l=c[5],
            contact_point=c[6],
            normal=c[7],
        )

    def direct_kinematics(
        self, p_f: ArrayLike, R_f: ArrayLike, eta_full: ArrayLike, delta_l: float
    ) -> tuple[FloatArray, FloatArray]:
        """Object pose ``(o_o, R_o)`` implied by the finger (its direct kinematics)."""
        k = self.kinematics(p_f, R_f, eta_full, delta_l)
        return k.p_o, k.R_o

    def finger_frame_position(
        self, p_o: ArrayLike, R_o: ArrayLike, xi: ArrayLike, delta_l: float
    ) -> FloatArray:
        """Where the finger-frame origin must be for a contact at ``xi`` with compression
        ``delta_l``: ``o_f = o_o + R_o (c^o(xi) + (l - delta_l) n^o(xi))`` (eq. 4), ``(d,)``."""
        sp = self.space
        po = as_array("p_o", p_o, (sp.dim_p,))
        Ro = as_array("R_o", R_o, (sp.dim_p, sp.dim_p))
        g = self.surface.geometry(xi)
        return po + Ro @ (g.c + (self.pad.rest_length - delta_l) * g.n)

    def contact_angles(self, R_f: ArrayLike, R_o: ArrayLike, xi: ArrayLike) -> FloatArray:
        """Angles ``theta`` with ``R_f R_c^f(theta) = R_o R_c^o(xi)``, ``(dim_theta,)``."""
        sp = self.space
        Rf = as_array("R_f", R_f, (sp.dim_p, sp.dim_p))
        Ro = as_array("R_o", R_o, (sp.dim_p, sp.dim_p))
        return sp.angles_from_contact_rotation(Rf.T @ Ro @ self.surface.frame(xi))

    def contact_variables(
        self,
        p_f: ArrayLike,
        R_f: ArrayLike,
        p_o: ArrayLike,
        R_o: ArrayLike,
        xi0: ArrayLike | None = None,
    ) -> tuple[FloatArray, float]:
        """Contact variables of a finger frame placed against the object (inverse of the
        direct kinematics): the closest point of ``o_f`` on the surface gives ``xi`` and
        ``delta_l = l - distance``; the orientations give ``theta``.

        Returns:
            ``eta_full`` ``(dim_eta,)`` and ``delta_l`` [m] (negative when the finger frame is
            farther than ``l`` from the surface, i.e. out of contact).
        """
        sp = self.space
        pf = as_array("p_f", p_f, (sp.dim_p,))
        po = as_array("p_o", p_o, (sp.dim_p,))
        Ro = as_array("R_o", R_o, (sp.dim_p, sp.dim_p))
        cp = self.surface.closest_point(Ro.T @ (pf - po), xi0)
        theta = self.contact_angles(R_f, Ro, cp.xi)
        return np.concatenate([cp.xi, theta]), self.pad.rest_length - cp.signed_distance

    def __repr__(self) -> str:
        return (
            f"ExtendedFinger({self.name!r}, frame={self.frame!r}, "
            f"contact={self.contact_type.value}, surface={self.surface.name!r})"
        )
