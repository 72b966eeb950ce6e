"""Closest-point projection of a point onto an object surface.

Given a point ``p`` in the object frame, find the chart coordinates ``xi*`` minimising
``f(xi) = 1/2 ||c^o(xi) - p||^2``. At the minimiser ``c^o(xi*) - p`` is normal to the surface,
and ``signed_distance = n^o(xi*) . (p - c^o(xi*))`` is positive outside the object, negative
inside. The plant uses it to find contact points and pad compressions; the kinematics uses it to
recover the contact variables of a finger placed against the object.

Method: Newton's method on ``f`` with a Levenberg-Marquardt safeguard (``H + lambda I`` when the
Hessian ``H = c_xi^T c_xi + sum_k (c - p)_k d^2 c_k/dxi^2`` is not positive definite, and an
Armijo back-off), using the CasADi gradient and Hessian built once by the surface. Robust start
(no ``xi0``): the chart is sampled once over its domain; Newton runs from the best few samples
that are mutually apart, and the best converged result wins. With ``xi0`` (warm start, e.g. the
previous tick's contact point) Newton runs from ``xi0`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.exceptions import ChartDomainError, ConvergenceError

if TYPE_CHECKING:
    from hqp_dex.surfaces.surface import Surface

FloatArray = NDArray[np.float64]

__all__ = ["ClosestPoint", "closest_point"]


@dataclass(frozen=True)
class ClosestPoint:
    """Result of a closest-point projection (all in the object frame).

    Attributes:
        xi: Chart coordinates of the closest point, ``(dim_xi,)``.
        point: The closest point ``c^o(xi)``, ``(d,)`` [m].
        normal: Outward unit normal there, ``(d,)``.
        signed_distance: ``n . (p - point)`` [m]: positive outside, negative inside.
        iterations: Newton iterations of the winning start.
    """

    xi: FloatArray
    point: FloatArray
    normal: FloatArray
    signed_distance: float
    iterations: int


def closest_point(
    surface: Surface,
    p: ArrayLike,
    xi0: ArrayLike | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 60,
    n_starts: int = 3,
) -> ClosestPoint:
    """Closest point of ``surface`` to the point ``p`` given in the object frame.

    Args:
        surface: The object surface.
        p: Query point, ``(d,)`` [m], object frame.
        xi0: Optional warm start (chart coordinates). Without it, a robust start is used.
        tol: Convergence tolerance on the tangential components of ``c(xi) - p`` [m].
        max_iter: Newton iterations per start.
        n_starts: Number of sampled starts tried without ``xi0``.

    Returns:
        The :class:`ClosestPoint`.

    Raises:
        ShapeError, NonFiniteError: malformed ``p`` or ``xi0``.
        ChartDomainError: ``xi0`` outside the chart's domain, or the closest point lies on a
            singular point of the chart (e.g. a pole of a spherical chart).
        ConvergenceError: no start converged.
    """
    pt = as_array("p", p, (surface.space.dim_p,))
    if xi0 is not None:
        starts = [surface.check_domain(xi0)]
    else:
        starts = _sampled_starts(surface, pt, n_starts)
    best: tuple[float, FloatArray, int] | None = None
    last_error: Exception | None = None
    for s in starts:
        try:
            f, xi, its = _newton(surface, pt, s, tol, max_iter)
        except (ConvergenceError, ChartDomainError) as exc:
            last_error = exc
            continue
        if best is None or f < best[0]:
            best = (f, xi, its)
    if best is None:
        if last_error is not None:
            raise last_error
        raise ConvergenceError("closest-point projection", 0, math.inf, {"p": pt})
    _, xi, its = best
    if xi0 is None:
        xi = surface.wrap(xi)
    g = surface.geometry(xi)
    return ClosestPoint(
        xi=xi,
        point=g.c,
        normal=g.n,
        signed_distance=float(g.n @ (pt - g.c)),
        iterations=its,
    )


def _sampled_starts(surface: Surface, p: FloatArray, n_starts: int) -> list[FloatArray]:
    smp = surface.samples()
    d2 = np.sum((smp.points - p) ** 2, axis=1)
    order = np.argsort(d2)
    starts: list[FloatArray] = []
    min_sep = 0.35  # [rad] chart separation between starts, so they probe distinct basins
    for k in order:
        xi = smp.xi[k]
        if all(_chart_gap(surface, xi, s) > min_sep for s in starts):
            starts.append(xi.copy())
            if len(starts) >= n_starts:
                break
    return starts


def _chart_gap(surface: Surface, a: FloatArray, b: FloatArray) -> float:
    d = a - b
    for j, per in enumerate(surface.periods):
        if per is not None:
            d[j] = (d[j] + 0.5 * per) % per - 0.5 * per
    return float(np.max(np.abs(d)))


def _newton(
    surface: Surface, p: FloatArray, xi: FloatArray, tol: float, max_iter: int
) -> tuple[float, FloatArray, int]:
    buf = surface._distance_buffer
    x_in, p_in = buf.inputs
    f_out, g_out, H_out = buf.outputs
    p_in[:] = p
    lo = surface.lower + surface.singular_margin
    hi = surface.upper - surface.singular_margin
    bounded = np.isfinite(lo) | np.isfinite(hi)
    x = xi.astype(np.float64, copy=True)
    n = x.size
    lam = 0.0
    eye = np.eye(n)
    geo = surface._geometry_buffer
    for it in range(1, max_iter + 1):
        x_in[:] = x
        buf.eval()
        f = float(f_out[0])
        g = np.array(g_out, dtype=np.float64).reshape(n)
        H = np.array(H_out, dtype=np.float64).reshape(n, n)
        # tangential residual in metres: g_j / |c_xi_j|
        geo.inputs[0][:] = x
        geo.eval()
        cx = geo.outputs[1]
        scale = np.maximum(np.linalg.norm(cx, axis=0), 1e-300)
        if np.max(np.abs(g) / scale) <= tol:
            return f, x, it
        accepted = False
        for _ in range(40):
            try:
                L = np.linalg.cholesky(H + lam * eye)
            except np.linalg.LinAlgError:
                lam = max(4.0 * lam, 1e-10 * (1.0 + float(np.abs(H).max())))
                continue
            step = -np.linalg.solve(L.T, np.linalg.solve(L, g))
            trial = x + step
            if bounded.any():
                trial = np.where(bounded, np.clip(trial, lo, hi), trial)
            x_in[:] = trial
            buf.eval()
            f_trial = float(f_out[0])
            if f_trial <= f + 1e-4 * float(g @ (trial - x)) or f_trial <= f * (1 + 1e-15):
                if np.max(np.abs(trial - x)) <= 1e-15 * (1.0 + np.max(np.abs(x))):
                    return f_trial, trial, it
                x = trial
                lam *= 0.25
                accepted = True
                break
            lam = max(4.0 * lam, 1e-10 * (1.0 + float(np.abs(H).max())))
        if not accepted:
            break
        if bounded.any() and np.any(bounded & ((x <= lo) | (x >= hi))):
            raise ChartDomainError(surface.name, x.tolist(), surface.domain_description())
    x_in[:] = x
    buf.eval()
    res = float(np.max(np.abs(np.array(g_out).reshape(n))))
    raise ConvergenceError("closest-point projection", max_iter, res, {"xi": x, "p": p})
