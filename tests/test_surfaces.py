"""Object surfaces (section 2.2): derivatives against finite differences, Gauss frames,
outward normals, the matrix C of eq. (7), domains and bad input."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from conftest import random_xi
from fd import REL_TOL, central_diff, rel_err

from hqp_dex.exceptions import (
    ChartDomainError,
    HqpDexError,
    NonFiniteError,
    ShapeError,
    SurfaceDefinitionError,
)
from hqp_dex.surfaces import Ellipse, Ellipsoid, FourierStarCurve, Superquadric

ALL = [
    "star",
    "star_nonconvex",
    "ellipse",
    "sphere",
    "ellipsoid",
    "superquadric",
    "superquadric_round",
]
N_POINTS = 25


def _vee(W: np.ndarray) -> np.ndarray:
    if W.shape == (2, 2):
        return np.array([W[1, 0]])
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


@pytest.mark.parametrize("name", ALL)
def test_tangents_normal_derivative_and_C_match_finite_differences(surfaces, rng, name):
    s = surfaces[name]
    for _ in range(N_POINTS):
        xi = random_xi(s, rng)
        g = s.geometry(xi)
        assert rel_err(g.c_xi.reshape(-1, s.dim_xi), central_diff(s.chart, xi)) <= REL_TOL
        assert rel_err(g.n_xi.reshape(-1, s.dim_xi), central_diff(s.normal, xi)) <= REL_TOL
        # eq. (7): w_{o,c}^o = C xi_dot with R_dot = S(w) R
        dR = central_diff(s.frame, xi)
        C_fd = np.column_stack([_vee(dR[..., j] @ g.R.T) for j in range(s.dim_xi)])
        assert rel_err(g.C.reshape(-1, s.dim_xi), C_fd) <= REL_TOL


@pytest.mark.parametrize("name", ALL)
def test_gauss_frame_orthonormal_right_handed_with_normal_as_normal_axis(surfaces, rng, name):
    s = surfaces[name]
    for _ in range(N_POINTS):
        xi = random_xi(s, rng)
        g = s.geometry(xi)
        R = g.R
        np.testing.assert_allclose(R.T @ R, np.eye(R.shape[0]), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        normal_axis = 0 if s.space.is_planar else 2
        np.testing.assert_allclose(R[:, normal_axis], g.n, atol=1e-12)
        # the normal is normal to the tangent vectors
        np.testing.assert_allclose(g.c_xi.reshape(-1, s.dim_xi).T @ g.n, 0.0, atol=1e-12)
        # the first tangent is the other (planar) / first (spatial) axis of the frame
        t = g.c_xi.reshape(-1, s.dim_xi)[:, 0]
        tangent_axis = 1 if s.space.is_planar else 0
        np.testing.assert_allclose(R[:, tangent_axis], t / np.linalg.norm(t), atol=1e-12)


@pytest.mark.parametrize("name", ALL)
def test_normals_point_outward(surfaces, rng, name):
    s = surfaces[name]
    for _ in range(N_POINTS):
        xi = random_xi(s, rng)
        g = s.geometry(xi)
        # star-shaped about the origin: the outward normal has a positive radial component
        assert g.n @ g.c > 0
        # a point pushed along n is outside, at that signed distance
        h = 1e-3
        cp = s.closest_point(g.c + h * g.n)
        assert cp.signed_distance == pytest.approx(h, rel=1e-6)


def test_sphere_chart_is_orthogonal_so_the_frame_is_the_papers(surfaces, rng):
    s = surfaces["sphere"]
    for _ in range(10):
        xi = random_xi(s, rng)
        g = s.geometry(xi)
        cu, cv = g.c_xi[:, 0], g.c_xi[:, 1]
        assert abs(cu @ cv) < 1e-14
        np.testing.assert_allclose(
            g.R,
            np.column_stack([cu / np.linalg.norm(cu), cv / np.linalg.norm(cv), g.n]),
            atol=1e-12,
        )
        np.testing.assert_allclose(g.n, g.c / s.radius, atol=1e-12)


def test_superquadric_with_unit_exponents_is_the_ellipsoid(surfaces, rng):
    """The radial chart of the superquadric and the ellipsoid chart describe the same surface:
    at the same physical point they give the same outward normal (the implicit gradient)."""
    sq, el = surfaces["superquadric_round"], surfaces["ellipsoid"]
    for _ in range(10):
        xi = random_xi(sq, rng)
        p = sq.chart(xi)
        assert float(ca.DM(el.implicit(ca.DM(p)))) == pytest.approx(1.0, abs=1e-12)
        cp = el.closest_point(p)
        assert abs(cp.signed_distance) < 1e-12
        np.testing.assert_allclose(sq.normal(xi), cp.normal, atol=1e-9)


def test_superquadric_points_satisfy_the_implicit_equation(surfaces, rng):
    s = surfaces["superquadric"]
    for _ in range(20):
        xi = random_xi(s, rng)
        assert float(ca.DM(s.implicit(ca.DM(s.chart(xi))))) == pytest.approx(1.0, abs=1e-12)
    # on the coordinate planes (exact zeros) the second derivatives stay finite
    g = s.geometry([0.0, 0.0])
    assert np.all(np.isfinite(g.n_xi)) and np.all(np.isfinite(g.C))


def test_planar_C_is_the_derivative_of_the_normal_angle(surfaces, rng):
    s = surfaces["star"]
    for _ in range(10):
        u = random_xi(s, rng)

        def angle(x: np.ndarray) -> np.ndarray:
            n = s.normal(x)
            return np.array([math.atan2(n[1], n[0])])

        assert s.C(u)[0] == pytest.approx(central_diff(angle, u)[0, 0], rel=1e-7)


def test_functions_are_casadi_functions_built_once(surfaces):
    s = surfaces["star"]
    f1 = s.f_geometry
    s.geometry([0.3])
    assert s.f_geometry is f1
    assert isinstance(s.f_chart, ca.Function)
    assert s.f_geometry.name_out() == ["c", "c_xi", "R", "n", "n_xi", "C"]


# ------------------------------------------------------------------------------ errors


def test_chart_domain_errors_name_the_domain(surfaces):
    s = surfaces["ellipsoid"]
    with pytest.raises(ChartDomainError, match=r"v in \(-pi/2, pi/2\)") as ei:
        s.chart([0.0, math.pi / 2])
    assert ei.value.xi == (0.0, math.pi / 2)
    with pytest.raises(ChartDomainError):
        s.normal([0.3, -2.0])
    # periodic coordinates have no bound
    s.chart([25.0, 0.2])


def test_wrong_shapes_and_non_finite_input(surfaces):
    s = surfaces["star"]
    with pytest.raises(ShapeError, match=r"xi should have shape \(1,\) but got \(2,\)"):
        s.chart([0.1, 0.2])
    with pytest.raises(NonFiniteError):
        s.frame([float("nan")])
    with pytest.raises(ShapeError, match=r"p should have shape \(3,\)"):
        surfaces["sphere"].closest_point([0.1, 0.2])


def test_non_star_shaped_fourier_radius_is_rejected():
    with pytest.raises(SurfaceDefinitionError, match="star-shaped") as ei:
        FourierStarCurve(0.1, [0.0, 0.12], [0.0, 0.0])
    assert "minimum is" in str(ei.value)
    with pytest.raises(SurfaceDefinitionError, match="same length"):
        FourierStarCurve(0.3, [0.1], [0.1, 0.2])
    with pytest.raises(SurfaceDefinitionError):
        FourierStarCurve(-0.3)
    assert issubclass(SurfaceDefinitionError, HqpDexError)


@pytest.mark.parametrize(
    ("cls", "args"),
    [
        (Ellipse, (0.0, 1.0)),
        (Ellipsoid, (1.0, -1.0, 1.0)),
        (Superquadric, (0.1, 0.1, 0.1, 1.5, 0.5)),
        (Superquadric, (0.1, 0.1, 0.1, 0.5, 0.0)),
    ],
)
def test_invalid_surface_parameters(cls, args):
    with pytest.raises(SurfaceDefinitionError, match="should be"):
        cls(*args)


def test_uneven_superquadric_has_no_symmetry_and_its_implicit_function():
    """The modulated radius breaks the superquadric's symmetry planes; the implicit function
    is 1 on the chart, below 1 inside and above outside; bad terms are refused by name."""
    from conftest import UNEVEN

    from hqp_dex.surfaces import UnevenSuperquadric

    s = UNEVEN
    F = ca.Function("F", [p := ca.SX.sym("p", 3)], [s.implicit(p)])
    rng = np.random.default_rng(5)
    for _ in range(20):
        xi = np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-1.3, 1.3)])
        c = np.asarray(s.geometry(xi).c, dtype=float).ravel()
        assert float(F(c)) == pytest.approx(1.0, abs=1e-12)
        assert float(F(0.9 * c)) < 1.0 < float(F(1.1 * c))
        for mirror in (np.diag([-1.0, 1, 1]), np.diag([1.0, -1, 1]), np.diag([1.0, 1, -1])):
            assert abs(float(F(mirror @ c)) - 1.0) > 1e-4  # the mirror image is off the surface
    with pytest.raises(SurfaceDefinitionError, match="sum"):
        UnevenSuperquadric(0.1, 0.1, 0.1, 1.0, 1.0, [(0.6, (1, 0, 0)), (-0.5, (0, 1, 0))])
    with pytest.raises(SurfaceDefinitionError, match="exponents"):
        UnevenSuperquadric(0.1, 0.1, 0.1, 1.0, 1.0, [(0.1, (1, -1, 0))])
    with pytest.raises(SurfaceDefinitionError, match="exponents"):
        UnevenSuperquadric(0.1, 0.1, 0.1, 1.0, 1.0, [(0.1, (0.5, 0, 0))])
