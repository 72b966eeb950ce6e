"""Property-based tests of the object surfaces (hypothesis, derandomised): at chart points
drawn over each surface's domain (away from the poles of the spatial charts), the normal is a
unit vector orthogonal to the tangents, the Gauss frame is a rotation, the chart Jacobian and
the normal's derivative match central differences, the geometry is periodic in the periodic
coordinates, and the closest-point projection of a point pushed along the normal returns the
chart point."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fd import REL_TOL, central_diff, rel_err
from hypothesis import given, settings
from hypothesis import strategies as st

from hqp_dex.surfaces import Surface

ALL = [
    "star",
    "star_nonconvex",
    "ellipse",
    "sphere",
    "ellipsoid",
    "superquadric",
    "superquadric_round",
    "superquadric_uneven",
]

#: Distance kept from a finite bound of the domain (the poles ``v = +-pi/2`` of the spatial
#: charts, where ``c_u = 0``) [rad]: ``|v| <= 1.32``, as ``conftest.random_xi`` (1.3).
POLE_MARGIN = 0.25
#: Range of a periodic coordinate: two periods either side of 0, so that points outside the
#: principal interval are drawn too.
PERIODIC_RANGE = 2.0 * math.pi
#: Largest offset along the normal [m]: below a fifth of the smallest radius of curvature of
#: the surfaces of ``conftest.make_surfaces`` (about 2.3 cm, the superquadric's rounded edges;
#: 3.3 cm in the concave part of the non-convex star), so that the chart point stays the
#: unique closest point of the displaced one.
MAX_OFFSET = 4e-3

SETTINGS = settings(derandomize=True, max_examples=40, deadline=None, database=None)


def _coordinate(lo: float, hi: float) -> st.SearchStrategy[float]:
    a = lo + POLE_MARGIN if math.isfinite(lo) else -PERIODIC_RANGE
    b = hi - POLE_MARGIN if math.isfinite(hi) else PERIODIC_RANGE
    return st.floats(a, b, allow_nan=False, allow_infinity=False)


def chart_points(surface: Surface) -> st.SearchStrategy[np.ndarray]:
    """Chart coordinates inside the domain of ``surface``, ``POLE_MARGIN`` from its finite
    bounds (its singular points)."""
    coords = [
        _coordinate(float(lo), float(hi))
        for lo, hi in zip(surface.lower, surface.upper, strict=True)
    ]
    return st.tuples(*coords).map(lambda t: np.array(t, dtype=np.float64))


def _chart_gap(surface: Surface, a: np.ndarray, b: np.ndarray) -> float:
    """``max_j |a_j - b_j|``, periodic coordinates compared modulo their period."""
    d = [
        abs(math.remainder(float(x - y), per)) if per is not None else abs(float(x - y))
        for x, y, per in zip(a, b, surface.periods, strict=True)
    ]
    return max(d)


@pytest.mark.parametrize("name", ALL)
@SETTINGS
@given(data=st.data())
def test_normal_is_unit_and_orthogonal_to_the_tangents(surfaces, name, data):
    s = surfaces[name]
    xi = data.draw(chart_points(s), label="xi")
    g = s.geometry(xi)
    c_xi = g.c_xi.reshape(-1, s.dim_xi)
    assert np.linalg.norm(g.n) == pytest.approx(1.0, abs=1e-12)
    # cosine of the angle between the normal and each tangent
    cosines = (c_xi.T @ g.n) / np.linalg.norm(c_xi, axis=0)
    np.testing.assert_allclose(cosines, 0.0, atol=1e-12)
    # star-shaped about the origin: the outward normal has a positive radial component
    assert g.n @ g.c > 0.0


@pytest.mark.parametrize("name", ALL)
@SETTINGS
@given(data=st.data())
def test_gauss_frame_is_a_rotation_with_the_normal_as_an_axis(surfaces, name, data):
    s = surfaces[name]
    xi = data.draw(chart_points(s), label="xi")
    g = s.geometry(xi)
    R = g.R
    d = s.space.dim_p
    assert R.shape == (d, d)
    np.testing.assert_allclose(R.T @ R, np.eye(d), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    normal_axis = 0 if s.space.is_planar else d - 1
    np.testing.assert_allclose(R[:, normal_axis], g.n, atol=1e-12)


@pytest.mark.parametrize("name", ALL)
@SETTINGS
@given(data=st.data())
def test_chart_jacobian_and_normal_derivative_match_central_differences(surfaces, name, data):
    s = surfaces[name]
    xi = data.draw(chart_points(s), label="xi")
    g = s.geometry(xi)
    assert rel_err(g.c_xi.reshape(-1, s.dim_xi), central_diff(s.chart, xi)) <= REL_TOL
    assert rel_err(g.n_xi.reshape(-1, s.dim_xi), central_diff(s.normal, xi)) <= REL_TOL


@pytest.mark.parametrize("name", ALL)
@SETTINGS
@given(data=st.data())
def test_geometry_is_periodic_in_the_periodic_coordinates(surfaces, name, data):
    s = surfaces[name]
    xi = data.draw(chart_points(s), label="xi")
    turns = data.draw(st.integers(-3, 3).filter(bool), label="turns")
    shifted = xi.copy()
    for j, per in enumerate(s.periods):
        if per is not None:
            shifted[j] += turns * per
    assert _chart_gap(s, s.wrap(shifted), xi) <= 1e-12
    g, h = s.geometry(xi), s.geometry(shifted)
    for name_, a, b in zip(g._fields, g, h, strict=True):
        np.testing.assert_allclose(
            b, a, rtol=0, atol=1e-9 * max(1.0, np.abs(a).max()), err_msg=name_
        )


@pytest.mark.parametrize("name", ALL)
@SETTINGS
@given(
    data=st.data(),
    offset=st.floats(-MAX_OFFSET, MAX_OFFSET, allow_nan=False, allow_infinity=False),
)
def test_point_pushed_along_the_normal_projects_back_to_the_chart_point(
    surfaces, name, data, offset
):
    s = surfaces[name]
    xi = data.draw(chart_points(s), label="xi")
    g = s.geometry(xi)
    cp = s.closest_point(g.c + offset * g.n)
    # Accuracy: about 1e-9 m on the point (1e-8 rad on xi). Not the 1e-12 m of the Newton
    # tolerance: a start that converges at the rounding floor of the squared distance (e.g.
    # from u near 2 pi) can win the comparison between starts by a rounding error.
    assert _chart_gap(s, cp.xi, xi) <= 1e-7
    np.testing.assert_allclose(cp.point, g.c, rtol=0, atol=1e-8)
    np.testing.assert_allclose(cp.normal, g.n, rtol=0, atol=1e-7)
    # first-order insensitive to the tangential error
    assert cp.signed_distance == pytest.approx(offset, abs=1e-12)
