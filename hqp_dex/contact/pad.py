"""Soft elastic pad of a fingertip (section 2.2, eq. 4; values of section 5.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hqp_dex.exceptions import ModelError

__all__ = ["SoftPad"]


@dataclass(frozen=True)
class SoftPad:
    """Spring-damper between the finger frame ``Sigma_f`` and the tip point ``o_k`` (eq. 4).

    ``o_f - o_k = (l - delta_l) R_o n^o(xi)``, with ``0 <= delta_l <= l``. The normal contact
    force is elastic; at steady state ``delta_l = f_n / k`` (end of section 2.2).

    Attributes:
        rest_length: ``l`` [m] (paper: 5e-3 m).
        stiffness: ``k`` [N/m] (paper: 5e4 N/m).
        damping: ``d`` [N s/m] (paper: 5, printed with the unit N s^2/m).
    """

    rest_length: float = 5e-3
    stiffness: float = 5e4
    damping: float = 5.0

    def __post_init__(self) -> None:
        for key in ("rest_length", "stiffness"):
            val = getattr(self, key)
            if not (math.isfinite(val) and val > 0):
                raise ModelError(f"soft pad: {key} should be positive and finite but got {val}")
        if not (math.isfinite(self.damping) and self.damping >= 0):
            raise ModelError(f"soft pad: damping should be >= 0 and finite but got {self.damping}")

    def compression_for_force(self, f_n: float) -> float:
        """Steady-state compression ``delta_l = f_n / k`` [m] for a normal force ``f_n`` [N].

        Raises:
            ModelError: a negative force (pads only push) or one that would compress the pad
                beyond its rest length.
        """
        if f_n < 0:
            raise ModelError(f"soft pad: the normal force should be >= 0 N but got {f_n} N")
        dl = f_n / self.stiffness
        if dl > self.rest_length:
            raise ModelError(
                f"soft pad: a force of {f_n} N compresses the pad by {dl:.3e} m, beyond its rest "
                f"length {self.rest_length:.3e} m (maximum force {self.max_force:.3g} N)"
            )
        return dl

    @property
    def max_force(self) -> float:
        """Force that compresses the pad fully, ``k l`` [N]."""
        return self.stiffness * self.rest_length
