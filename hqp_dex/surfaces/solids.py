"""Spatial surfaces: ellipsoid (sphere), superquadric and uneven superquadric.

Both use longitude/latitude chart coordinates ``xi = (u, v)``: ``u`` periodic (period
``2 pi``), ``v`` in the open interval ``(-pi/2, pi/2)``. The direction of a chart point is
``d(u, v) = [cos v cos u, cos v sin u, sin v]^T``.

Singular points: the poles ``v = +-pi/2`` (the object frame's ``+-z`` axis), where ``c_u = 0``
and the Gauss frame is undefined. They are excluded from the domain (with a margin
``singular_margin``); orient the object frame so that contacts stay away from its ``z`` axis.
Away from the poles both charts are smooth, regular and right-handed (``c_u x c_v`` points
outward), but not orthogonal unless the surface is a sphere: the Gauss frame is then the
Gram-Schmidt completion described in :mod:`hqp_dex.surfaces.surface`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import casadi as ca

from hqp_dex.exceptions import SurfaceDefinitionError
from hqp_dex.spaces import SPATIAL
from hqp_dex.surfaces.surface import Surface

__all__ = ["Ellipsoid", "Sphere", "Superquadric", "UnevenSuperquadric"]

_HALF_PI = 0.5 * math.pi
# longitude u periodic, latitude v in the open interval (-pi/2, pi/2)
_LONLAT: dict[str, Any] = {
    "periods": (2.0 * math.pi, None),
    "lower": (-math.inf, -_HALF_PI),
    "upper": (math.inf, _HALF_PI),
}
_DOMAIN = "u any real number (periodic, period 2 pi) and v in (-pi/2, pi/2) (poles excluded)"


def _positive(name: str, **values: float) -> None:
    for key, val in values.items():
        if not (math.isfinite(val) and val > 0):
            raise SurfaceDefinitionError(
                f"{name}: {key} should be positive and finite but got {val}"
            )


class Ellipsoid(Surface):
    """Ellipsoid ``x^2/a^2 + y^2/b^2 + z^2/c^2 = 1`` with the chart
    ``c^o(u, v) = [a cos v cos u, b cos v sin u, c sin v]^T`` (semi-axes in [m])."""

    def __init__(
        self,
        a: float,
        b: float,
        c: float,
        *,
        name: str = "ellipsoid",
        singular_margin: float = 1e-6,
    ) -> None:
        _positive(name, a=a, b=b, c=c)
        self.a, self.b, self.c = float(a), float(b), float(c)
        super().__init__(SPATIAL, name, **_LONLAT, singular_margin=singular_margin)

    def chart_expression(self, xi: Any) -> Any:
        u, v = xi[0], xi[1]
        return ca.vertcat(
            self.a * ca.cos(v) * ca.cos(u), self.b * ca.cos(v) * ca.sin(u), self.c * ca.sin(v)
        )

    def implicit(self, p: Any) -> Any:
        """Implicit function ``F(p) = x^2/a^2 + y^2/b^2 + z^2/c^2`` (1 on the surface)."""
        return (p[0] / self.a) ** 2 + (p[1] / self.b) ** 2 + (p[2] / self.c) ** 2

    def domain_description(self) -> str:
        return _DOMAIN


class Sphere(Ellipsoid):
    """Sphere of radius ``radius`` [m] (an :class:`Ellipsoid` with equal semi-axes; its chart
    is orthogonal, so its Gauss frame is exactly the paper's)."""

    def __init__(self, radius: float, *, name: str = "sphere") -> None:
        super().__init__(radius, radius, radius, name=name)
        self.radius = float(radius)


class Superquadric(Surface):
    """Superquadric (Barr) with semi-axes ``a, b, c`` [m] and shape exponents ``eps1, eps2``.

    Implicit equation ``F(p) = 1`` with
    ``F(x, y, z) = (|x/a|^(2/eps2) + |y/b|^(2/eps2))^(eps2/eps1) + |z/c|^(2/eps1)``.
    ``eps1 = eps2 = 1`` is the ellipsoid; small exponents give rounded boxes.

    Chart: the *radial* chart ``c^o(u, v) = rho(d) d(u, v)`` with
    ``rho(d) = F(d)^(-eps1/2)`` (``F`` is homogeneous of degree ``2/eps1``). Unlike Barr's
    signed-power parametrisation, whose tangent vectors vanish or blow up on the coordinate
    planes when ``eps != 1``, the radial chart is smooth on the whole domain for
    ``0 < eps1, eps2 <= 1`` (exponents ``2/eps >= 2``): its only singular points are the poles.
    ``|s|^k`` is evaluated as ``s^k`` for even integer ``k`` and as ``(s^2 + 1e-300)^(k/2)``
    otherwise, which is exact in double precision and keeps the second derivatives finite at
    ``s = 0``.

    Raises:
        SurfaceDefinitionError: non-positive semi-axes, or exponents outside ``(0, 1]`` (for
            ``eps > 1`` the surface has edges of unbounded curvature, and for ``eps > 2`` it is
            not convex).
    """

    def __init__(
        self,
        a: float,
        b: float,
        c: float,
        eps1: float,
        eps2: float,
        *,
        name: str = "superquadric",
        singular_margin: float = 1e-6,
    ) -> None:
        _positive(name, a=a, b=b, c=c)
        for key, val in (("eps1", eps1), ("eps2", eps2)):
            if not (math.isfinite(val) and 0.0 < val <= 1.0):
                raise SurfaceDefinitionError(
                    f"{name}: {key} should be in (0, 1] (smooth convex superquadric) but got {val}"
                )
        self.a, self.b, self.c = float(a), float(b), float(c)
        self.eps1, self.eps2 = float(eps1), float(eps2)
        super().__init__(SPATIAL, name, **_LONLAT, singular_margin=singular_margin)

    def _F(self, p: Any) -> Any:
        """The superquadric's ``F(p)`` (homogeneous of degree ``2/eps1``)."""
        k2 = 2.0 / self.eps2
        k1 = 2.0 / self.eps1
        xy = _abs_pow(p[0] / self.a, k2) + _abs_pow(p[1] / self.b, k2)
        return xy ** (self.eps2 / self.eps1) + _abs_pow(p[2] / self.c, k1)

    def implicit(self, p: Any) -> Any:
        """Implicit function ``F(p)`` (1 on the surface, < 1 inside); CasADi expression."""
        return self._F(p)

    def chart_expression(self, xi: Any) -> Any:
        d = _direction(xi)
        return self._F(d) ** (-0.5 * self.eps1) * d

    def domain_description(self) -> str:
        return _DOMAIN


class UnevenSuperquadric(Superquadric):
    """A :class:`Superquadric` whose radius is modulated by a polynomial of the direction: an
    irregular object without symmetry planes (the 3D counterpart of the exchange's Fourier
    curve).

    Chart: ``c^o(u, v) = (1 + m(d)) rho(d) d(u, v)`` with the superquadric's radial chart
    ``rho(d) d`` and ``m(d) = sum_k alpha_k d_x^i_k d_y^j_k d_z^l_k`` over the unit direction
    ``d``. A polynomial of ``d`` is a smooth function on the sphere (the poles included), so
    the chart is as smooth as the superquadric's; terms of odd degree break its symmetries.
    The implicit function is ``F(p) (1 + m(p/|p|))^(-2/eps1)`` (1 on the surface: ``F`` is
    homogeneous of degree ``2/eps1``).

    Args:
        a, b, c, eps1, eps2: The superquadric (:class:`Superquadric`).
        modulation: The terms ``(alpha, (i, j, l))`` of ``m``: coefficient and the exponents
            (non-negative integers) of ``d_x, d_y, d_z``.

    Raises:
        SurfaceDefinitionError: those of :class:`Superquadric`, negative or non-integer
            exponents, or ``sum |alpha_k| >= 1`` (the radius could vanish: the surface would
            not be star-shaped about the origin).
    """

    def __init__(
        self,
        a: float,
        b: float,
        c: float,
        eps1: float,
        eps2: float,
        modulation: Sequence[tuple[float, tuple[int, int, int]]],
        *,
        name: str = "uneven_superquadric",
        singular_margin: float = 1e-6,
    ) -> None:
        terms: list[tuple[float, tuple[int, int, int]]] = []
        for alpha, powers in modulation:
            ok = len(powers) == 3 and all(int(k) == k and k >= 0 for k in powers)
            if not (ok and math.isfinite(alpha)):
                raise SurfaceDefinitionError(
                    f"{name}: expected modulation terms (alpha, (i, j, l)) with finite alpha and "
                    f"non-negative integer exponents but got {(alpha, powers)!r}"
                )
            terms.append((float(alpha), (int(powers[0]), int(powers[1]), int(powers[2]))))
        total = sum(abs(t[0]) for t in terms)
        if not total < 1.0:
            raise SurfaceDefinitionError(
                f"{name}: the modulation's sum |alpha| should be below 1 (a positive radius "
                f"everywhere) but is {total:g}"
            )
        self.modulation = tuple(terms)
        super().__init__(a, b, c, eps1, eps2, name=name, singular_margin=singular_margin)

    def modulation_of(self, d: Any) -> Any:
        """``m(d)`` for a unit direction ``d`` (CasADi expression or array)."""
        m = 0.0 * d[0]
        for alpha, (i, j, k) in self.modulation:
            m = m + alpha * d[0] ** i * d[1] ** j * d[2] ** k
        return m

    def chart_expression(self, xi: Any) -> Any:
        return (1.0 + self.modulation_of(_direction(xi))) * super().chart_expression(xi)

    def implicit(self, p: Any) -> Any:
        """Implicit function (1 on the surface, < 1 inside); CasADi expression."""
        d = p / ca.norm_2(p)
        return self._F(p) * (1.0 + self.modulation_of(d)) ** (-2.0 / self.eps1)


def _direction(xi: Any) -> Any:
    """``d(u, v) = [cos v cos u, cos v sin u, sin v]^T`` of the longitude/latitude chart."""
    u, v = xi[0], xi[1]
    return ca.vertcat(ca.cos(v) * ca.cos(u), ca.cos(v) * ca.sin(u), ca.sin(v))


def _abs_pow(s: Any, k: float) -> Any:
    """``|s|^k`` for ``k >= 2``, twice differentiable at ``s = 0`` (see :class:`Superquadric`)."""
    if abs(k - round(k)) < 1e-12 and round(k) % 2 == 0:
        return s ** round(k)
    return (s * s + 1e-300) ** (0.5 * k)
