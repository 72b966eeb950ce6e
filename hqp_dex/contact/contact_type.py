"""The three contact models of section 2.2 and which contact variables each lets vary.

The full vector of contact variables of finger ``i`` is ``eta_full = (xi, theta)``: the chart
coordinates ``xi`` of the contact point on the object and the angles ``theta`` of the
ball-and-socket pair between the finger frame and the contact frame. Depending on the contact
type, some of them are constant during a task; the *passive joints* ``eta_i`` of the extended
finger are the ones that vary (``n_ci <= 5`` spatial, ``<= 2`` planar):

==========================  ===================================  ==================
contact type                varying (spatial)                    varying (planar)
==========================  ===================================  ==================
hard finger, no friction    ``u, v, theta_1, theta_2, theta_3``  ``u, theta``
hard finger with friction   ``theta_1, theta_2, theta_3``        ``theta``
soft finger                 ``theta_1, theta_2``                 ``theta``
==========================  ===================================  ==================

In the plane the only contact angle is the rotation about the normal to the plane, a swing
motion: there is no twist about the contact normal, so a soft finger is kinematically a hard
finger with friction.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import UnknownContactTypeError
from hqp_dex.spaces import Space

__all__ = ["ContactType"]


class ContactType(Enum):
    """Contact model of a fingertip (section 2.2)."""

    HARD_FRICTIONLESS = "hard_frictionless"
    """Hard finger without friction. The tip slides and rotates; all contact variables vary."""
    HARD_FRICTION = "hard_friction"
    """Hard finger with friction. No sliding (``xi`` constant), free rotation."""
    SOFT_FINGER = "soft_finger"
    """Soft finger. No sliding and no twist about the normal (``xi`` and ``theta_3`` constant)."""

    @classmethod
    def parse(cls, value: ContactType | str) -> ContactType:
        """The contact type named ``value`` (its value string, e.g. ``"hard_friction"``).

        Raises:
            UnknownContactTypeError: not one of the three (the message lists them).
        """
        if isinstance(value, ContactType):
            return value
        for member in cls:
            if value == member.value:
                return member
        raise UnknownContactTypeError(value, [m.value for m in cls])

    def varying_mask(self, space: Space) -> NDArray[np.bool_]:
        """Which entries of ``eta_full = (xi, theta)`` vary, ``(dim_xi + dim_theta,)``."""
        mask = np.ones(space.dim_eta, dtype=bool)
        if self is ContactType.HARD_FRICTIONLESS:
            return mask
        mask[: space.dim_xi] = False
        if self is ContactType.SOFT_FINGER and not space.is_planar:
            mask[space.dim_xi + 2] = False  # twist about the contact normal (z of Sigma_c)
        return mask

    @property
    def slides(self) -> bool:
        """Whether the contact point may move on the object surface."""
        return self is ContactType.HARD_FRICTIONLESS

    @property
    def has_friction(self) -> bool:
        """Whether the contact transmits tangential forces."""
        return self is not ContactType.HARD_FRICTIONLESS
