"""Closest-point projection against dense sampling, inside and outside the object."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import random_xi
from scipy.optimize import minimize

from hqp_dex.exceptions import ChartDomainError

_DENSE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _dense_samples(surface):
    key = id(surface)
    if key not in _DENSE:
        if surface.dim_xi == 1:
            xi = np.linspace(-math.pi, math.pi, 200_000, endpoint=False)[:, None]
        else:
            u = np.linspace(-math.pi, math.pi, 720, endpoint=False)
            v = np.linspace(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, 360)
            U, V = np.meshgrid(u, v, indexing="ij")
            xi = np.column_stack([U.ravel(), V.ravel()])
        pts = np.array(surface.f_chart.map(xi.shape[0])(xi.T)).T
        _DENSE[key] = (xi, pts)
    return _DENSE[key]


def _dense_nearest(surface, p):
    """Reference: dense sampling, then (spatial) a derivative-free local refinement of the
    best samples with scipy's Nelder-Mead on the squared distance."""
    xi, pts = _dense_samples(surface)
    d = np.linalg.norm(pts - p, axis=1)
    if surface.dim_xi == 1:
        return float(d.min())
    best = float(d.min())
    for k in np.argsort(d)[:5]:
        res = minimize(
            lambda x: float(np.sum((surface.chart(x) - p) ** 2)),
            xi[k],
            method="Nelder-Mead",
            options={"xatol": 1e-12, "fatol": 1e-18, "maxiter": 2000},
        )
        best = min(best, math.sqrt(res.fun))
    return best


@pytest.mark.parametrize("name", ["star", "star_nonconvex", "ellipse"])
def test_planar_closest_point_matches_dense_sampling_inside_and_outside(surfaces, rng, name):
    s = surfaces[name]
    for k in range(40):
        # points from deep inside (near the centre) to well outside
        u = rng.uniform(-math.pi, math.pi)
        scale = rng.uniform(0.05, 2.0) if k % 2 else rng.uniform(0.05, 0.95)
        p = scale * s.chart([u])
        cp = s.closest_point(p)
        d_dense = _dense_nearest(s, p)
        dist = float(np.linalg.norm(p - cp.point))
        # the result is a true projection ...
        assert abs(abs(cp.signed_distance) - dist) < 1e-12
        # ... onto the nearest point: never farther than the best of 200k samples
        assert dist <= d_dense + 1e-12
        assert dist >= d_dense - 1e-8  # samples are 1.3e-5 m apart: quadratic error < 1e-9
        assert (cp.signed_distance < 0) == (scale < 1.0) or abs(scale - 1) < 1e-9


@pytest.mark.parametrize("name", ["ellipsoid", "superquadric", "sphere"])
def test_spatial_closest_point_matches_dense_sampling(surfaces, rng, name):
    s = surfaces[name]
    for k in range(12):
        xi = random_xi(s, rng)
        xi[1] = np.clip(xi[1], -1.1, 1.1)
        scale = 1.5 if k % 2 else 0.8
        p = scale * s.chart(xi)
        cp = s.closest_point(p)
        d_dense = _dense_nearest(s, p)
        dist = float(np.linalg.norm(p - cp.point))
        assert dist <= d_dense + 1e-12
        assert dist >= d_dense - 1e-9


def test_warm_start_converges_from_any_start_in_the_basin(surfaces, rng):
    s = surfaces["star"]
    for _ in range(20):
        u = rng.uniform(-math.pi, math.pi)
        p = 1.2 * s.chart([u])
        ref = s.closest_point(p)
        start = ref.xi + rng.uniform(-0.3, 0.3)
        warm = s.closest_point(p, start)
        # same point (modulo the period)
        assert abs(math.remainder(warm.xi[0] - ref.xi[0], 2 * math.pi)) < 1e-9
        assert warm.iterations <= 10


def test_on_surface_point_projects_to_itself(surfaces, rng):
    s = surfaces["superquadric"]
    for _ in range(5):
        xi = random_xi(s, rng)
        cp = s.closest_point(s.chart(xi))
        np.testing.assert_allclose(cp.point, s.chart(xi), atol=1e-10)
        assert abs(cp.signed_distance) < 1e-10


def test_closest_point_at_a_pole_is_a_chart_singularity(surfaces):
    s = surfaces["ellipsoid"]
    with pytest.raises(ChartDomainError):
        s.closest_point([0.0, 0.0, 0.3])
    with pytest.raises(ChartDomainError):
        s.closest_point([0.2, 0.0, 0.0], [0.0, 2.0])
