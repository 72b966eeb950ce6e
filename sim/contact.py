"""Soft-pad fingertip contacts of the plant (sections 2.2 and 5.2).

Each fingertip carries a pad of rest length ``l`` between the finger frame ``Sigma_f`` and the
tip point (eq. 4). The plant finds the closest point of the object surface to the finger-frame
origin ``o_f``; with ``s`` its signed distance, the pad is compressed by ``delta_l = l - s`` when
``s < l``. Along the surface normal ``n`` (outward, at the closest point) the pad is a
spring-damper that never pulls:

    f_n = max(0, k delta_l + d delta_l_dot),        delta_l_dot = -n . v_rel

where ``v_rel`` is the velocity of ``o_f`` relative to the object's material point at ``o_f``.
The force on the finger is ``f_n n`` (on the object ``-f_n n``), applied at the contact point.

Friction (frictional tips only): Coulomb with stick and slip, as an elasto-plastic anchor
model. While the tip sticks, the contact point is tied to a material point ``a`` of the object
by a stiff tangential spring-damper, ``f_t = -k_t delta_t - d_t v_t`` (``delta_t`` the
tangential displacement from the anchor, ``v_t`` the tangential relative velocity). The force
is limited to the friction cone ``|f_t| <= mu f_n``; when the limit is reached the tip slips and,
after the integration step, the anchor is moved so that the spring force equals ``mu f_n``.
Frictionless tips transmit no tangential force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact.pad import SoftPad
from hqp_dex.exceptions import ConvergenceError, ModelError

__all__ = ["ForceSensor", "TipContact", "warm_closest_point"]


@dataclass(frozen=True)
class TipContact:
    """Contact parameters of one fingertip.

    Attributes:
        frame: Finger frame ``Sigma_f`` in the robot model.
        pad: The soft pad (``l``, ``k``, ``d``).
        friction: Coulomb coefficient ``mu`` (0 for a frictionless tip).
        tangential_stiffness: ``k_t`` of the stick spring [N/m].
        tangential_damping: ``d_t`` of the stick spring [N s/m].
    """

    frame: str
    pad: SoftPad
    friction: float = 0.0
    tangential_stiffness: float = 5e4
    tangential_damping: float = 50.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.friction) and self.friction >= 0):
            raise ModelError(f"tip {self.frame}: friction should be >= 0 but got {self.friction}")
        if self.friction > 0 and not self.tangential_stiffness > 0:
            raise ModelError(
                f"tip {self.frame}: a frictional tip needs tangential_stiffness > 0, "
                f"got {self.tangential_stiffness}"
            )

    @property
    def frictional(self) -> bool:
        return self.friction > 0


@dataclass(frozen=True)
class ForceSensor:
    """Fingertip sensor of the normal force: ``f_meas(t_k) = f_n(t_{k - delay}) + bias +
    noise_std * N(0, 1)``.

    Attributes:
        noise_std: Standard deviation of the additive Gaussian noise [N].
        bias: Constant offset [N].
        delay: Transport delay in plant steps (control ticks): the reading is the force of
            that many steps before (0: the current one).
    """

    noise_std: float = 0.0
    bias: float = 0.0
    delay: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ModelError(f"force sensor: noise_std should be >= 0 but got {self.noise_std}")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ModelError(
                f"force sensor: delay should be a non-negative integer of steps but got "
                f"{self.delay!r}"
            )


def warm_closest_point(
    surface: Any,
    projector: Any,
    xi0: NDArray[np.float64],
    p: NDArray[np.float64],
    *,
    robust: bool = False,
    accept: float = 1e-10,
    tol: float = 1e-12,
    free_distance: float = math.inf,
    free_accept: float = 1e-6,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]:
    """The closest point of the object-frame point ``p`` on ``surface``, as a plant finds it
    every step: the surface's warm-started Newton steps (``projector``,
    :meth:`~hqp_dex.surfaces.Surface.projector`) from the last point ``xi0``, accepted when
    their residual is at most ``accept`` [m], or at most ``free_accept`` [m] for a point
    farther than ``free_distance`` [m] from the surface (a free tip: its point sets no force,
    only the next warm start); else (or with ``robust``) its robust search to ``tol`` [m],
    from ``xi0`` and then from sampled starts.

    Returns:
        Chart coordinates, point [m], outward normal and signed distance [m] (object frame).
    """
    if not robust:
        projector.inputs[0][:] = xi0
        projector.inputs[1][:] = p
        projector.eval()
        xi, c, n, sd, r = projector.outputs
        if r[0] <= accept or (sd[0] > free_distance and r[0] <= free_accept):
            return xi.copy(), c.copy(), n.copy(), float(sd[0])
    try:
        cp = surface.closest_point(p, None if robust else xi0, tol=tol)
    except ConvergenceError:
        cp = surface.closest_point(p, tol=tol)
    return cp.xi, cp.point, cp.normal, cp.signed_distance
