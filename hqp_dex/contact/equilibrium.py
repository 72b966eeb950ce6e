"""Unit frictionless equilibrium (section 5.1, eqs. 25-26) and antipodal contact points.

For contact points ``xi_i`` on the object surface, with normals ``n_i^o`` and positions
``c_i^o`` in the object frame, the frictionless force and moment residuals are

    eps_f = 1/2 f^T f,   f = sum_i n_i^o                        (eq. 25)
    eps_m = 1/2 m^T m,   m = sum_i c_i^o x n_i^o                (eq. 26)

(``x`` is the moment-arm operator of the space: a scalar moment in the plane). Both vanish at
unit frictionless equilibrium, a force-closure condition for any non-zero friction. Two
contacts are in unit frictionless equilibrium exactly when they are *antipodal*: opposite
normals along the line through the two points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from hqp_dex._validation import as_array
from hqp_dex.exceptions import ConvergenceError
from hqp_dex.surfaces.surface import Surface
from hqp_dex.symbolic import dense_function

FloatArray = NDArray[np.float64]

__all__ = ["antipodal_pair", "equilibrium_force_moment", "equilibrium_residuals"]


def equilibrium_force_moment(surface: Surface, xis: Sequence[ca.SX]) -> tuple[Any, Any]:
    """Symbolic ``f = sum n_i`` and ``m = sum c_i x n_i`` of eqs. (25)-(26)."""
    sp = surface.space
    f = ca.DM.zeros(sp.dim_p)
    m = ca.DM.zeros(sp.dim_w)
    for xi in xis:
        g = surface.geometry_expressions(xi)
        f = f + g.n
        m = m + sp.cross_matrix(g.c) @ g.n
    return f, m


def equilibrium_residuals(surface: Surface, xi: ArrayLike) -> tuple[float, float]:
    """Numeric ``(eps_f, eps_m)`` of eqs. (25)-(26) for contact points ``xi`` ``(N, dim_xi)``."""
    x = as_array("xi", xi, (None, surface.dim_xi))
    for row in x:
        surface.check_domain(row)
    syms = [ca.SX.sym(f"xi{i}", surface.dim_xi) for i in range(x.shape[0])]
    f, m = equilibrium_force_moment(surface, syms)
    fun = ca.Function("eps", syms, [0.5 * ca.dot(f, f), 0.5 * ca.dot(m, m)])
    eps_f, eps_m = fun(*x)
    return float(eps_f), float(eps_m)


def antipodal_pair(surface: Surface, xi_guess: ArrayLike, *, tol: float = 1e-12) -> FloatArray:
    """Two antipodal contact points near ``xi_guess`` ``(2, dim_xi)``.

    Solves ``f = 0, m = 0`` of eqs. (25)-(26) for two contacts by Gauss-Newton
    (Levenberg-Marquardt) from the guess.

    Raises:
        ConvergenceError: no antipodal pair found near the guess (residual above ``tol``).
    """
    x0 = as_array("xi_guess", xi_guess, (2, surface.dim_xi))
    n = surface.dim_xi
    z = ca.SX.sym("z", 2 * n)
    f, m = equilibrium_force_moment(surface, [z[:n], z[n:]])
    res = ca.vertcat(f, m)
    fun = dense_function("antipodal_residual", [z], [res, ca.jacobian(res, z)], ["z"], ["r", "J"])

    def r(v: FloatArray) -> FloatArray:
        return np.array(fun(v)[0]).ravel()

    def jac(v: FloatArray) -> FloatArray:
        return np.array(fun(v)[1])

    sol = least_squares(r, x0.ravel(), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    err = float(np.max(np.abs(sol.fun)))
    if err > tol:
        raise ConvergenceError("antipodal pair search", int(sol.nfev), err, {"xi": sol.x})
    return np.asarray(sol.x).reshape(2, n)
