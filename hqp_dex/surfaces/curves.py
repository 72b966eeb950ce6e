"""Planar closed curves: the case study's irregular object and an ellipse (section 5).

Both are star-shaped with respect to the object-frame origin and traversed counter-clockwise
by the chart coordinate ``u`` (periodic, period ``2 pi``), so the derived normal
``n = (t_y, -t_x)`` points outward (see :mod:`hqp_dex.surfaces.surface`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import SurfaceDefinitionError
from hqp_dex.spaces import PLANAR
from hqp_dex.surfaces.surface import Surface

FloatArray = NDArray[np.float64]

__all__ = ["Ellipse", "FourierStarCurve"]

_TWO_PI = 2.0 * math.pi


class FourierStarCurve(Surface):
    """Star-shaped closed curve with a Fourier-series radius (the case study's object).

    ``c^o(u) = r(u) [cos u, sin u]^T`` with
    ``r(u) = a_0 + sum_{k=1}^K (a_k cos(k u) + b_k sin(k u))`` [m].

    The curve is simple, regular and smooth exactly when ``r(u) > 0`` for every ``u`` (then
    ``|c'(u)|^2 = r^2 + r'^2 > 0``); it may be non-convex.

    Args:
        a0: Mean radius ``a_0`` [m], > 0.
        a: Cosine coefficients ``a_1 .. a_K`` [m].
        b: Sine coefficients ``b_1 .. b_K`` [m] (same length as ``a``).
        name: Name used in messages.
        min_radius: Smallest admissible ``r(u)`` [m]; the default only requires ``r > 0``.

    Raises:
        SurfaceDefinitionError: ``a`` and ``b`` of different lengths, non-finite values, or a
            radius that is not positive everywhere (the curve would not be star-shaped).
    """

    def __init__(
        self,
        a0: float,
        a: Sequence[float] = (),
        b: Sequence[float] = (),
        *,
        name: str = "fourier_star_curve",
        min_radius: float = 0.0,
    ) -> None:
        a_arr = np.asarray(a, dtype=np.float64).ravel()
        b_arr = np.asarray(b, dtype=np.float64).ravel()
        if a_arr.shape != b_arr.shape:
            raise SurfaceDefinitionError(
                f"Fourier coefficients a and b should have the same length but got "
                f"{a_arr.size} and {b_arr.size}"
            )
        if not (math.isfinite(a0) and np.all(np.isfinite(a_arr)) and np.all(np.isfinite(b_arr))):
            raise SurfaceDefinitionError("Fourier coefficients should be finite")
        self.a0 = float(a0)
        self.a = a_arr
        self.b = b_arr
        u = np.linspace(0.0, _TWO_PI, 8192, endpoint=False)
        r = self.radius(u)
        k = int(np.argmin(r))
        r_min = _refine_min(self.radius, float(u[k]), _TWO_PI / 8192)
        if not r_min[1] > min_radius:
            raise SurfaceDefinitionError(
                f"the Fourier radius r(u) should stay above {min_radius} m for a star-shaped "
                f"curve, but its minimum is {r_min[1]:.6g} m at u = {r_min[0]:.6g} rad "
                f"(a0={self.a0}, a={self.a.tolist()}, b={self.b.tolist()})"
            )
        self.r_min = r_min[1]
        self.r_max = float(np.max(r))
        super().__init__(
            PLANAR,
            name,
            periods=(_TWO_PI,),
            lower=(-math.inf,),
            upper=(math.inf,),
        )

    def radius(self, u: FloatArray | float) -> FloatArray:
        """The radius ``r(u)`` [m] (numpy, vectorised)."""
        uu = np.asarray(u, dtype=np.float64)
        r = np.full(uu.shape, self.a0)
        for k, (ak, bk) in enumerate(zip(self.a, self.b, strict=True), start=1):
            r = r + ak * np.cos(k * uu) + bk * np.sin(k * uu)
        return r

    def chart_expression(self, xi: Any) -> Any:
        u = xi[0]
        r = self.a0
        for k, (ak, bk) in enumerate(zip(self.a, self.b, strict=True), start=1):
            r = r + float(ak) * ca.cos(k * u) + float(bk) * ca.sin(k * u)
        return ca.vertcat(r * ca.cos(u), r * ca.sin(u))

    def domain_description(self) -> str:
        return "u any real number (periodic, period 2 pi)"


class Ellipse(Surface):
    """Ellipse ``c^o(u) = [a cos u, b sin u]^T`` with semi-axes ``a, b > 0`` [m]."""

    def __init__(self, a: float, b: float, *, name: str = "ellipse") -> None:
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise SurfaceDefinitionError(
                f"ellipse semi-axes should be positive and finite but got a={a}, b={b}"
            )
        self.a = float(a)
        self.b = float(b)
        super().__init__(
            PLANAR,
            name,
            periods=(_TWO_PI,),
            lower=(-math.inf,),
            upper=(math.inf,),
        )

    def chart_expression(self, xi: Any) -> Any:
        return ca.vertcat(self.a * ca.cos(xi[0]), self.b * ca.sin(xi[0]))

    def domain_description(self) -> str:
        return "u any real number (periodic, period 2 pi)"


def _refine_min(fun: Any, u0: float, width: float, iters: int = 60) -> tuple[float, float]:
    """Golden-section refinement of a minimum bracketed by ``[u0 - width, u0 + width]``."""
    lo, hi = u0 - width, u0 + width
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = hi - gr * (hi - lo), lo + gr * (hi - lo)
    fc, fd = float(fun(c)), float(fun(d))
    for _ in range(iters):
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - gr * (hi - lo)
            fc = float(fun(c))
        else:
            lo, c, fc = c, d, fd
            d = lo + gr * (hi - lo)
            fd = float(fun(d))
    u = 0.5 * (lo + hi)
    return u, float(fun(u))
