"""Shared fixtures: seeded randomness, the surfaces of every kind, the built scenarios."""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hqp_dex.surfaces import (
    Ellipse,
    Ellipsoid,
    FourierStarCurve,
    Sphere,
    Superquadric,
    Surface,
    UnevenSuperquadric,
)

#: An irregular spatial object: no symmetry plane (odd terms in x and y z); exponents 2/eps of
#: even integers, so that its chart is analytic.
UNEVEN = UnevenSuperquadric(
    0.12,
    0.09,
    0.07,
    1.0,
    0.5,
    [(0.08, (1, 0, 0)), (0.05, (0, 1, 1)), (-0.04, (0, 0, 2)), (0.03, (2, 1, 0))],
)

REPO = Path(__file__).resolve().parents[1]

# the compiled backend's cache stays inside the repository (git-ignored), shared by the
# session's workers (libraries are written atomically) and kept between sessions
os.environ["HQP_DEX_CACHE"] = str(REPO / ".pytest_tmp" / "compiled")


def make_surfaces() -> dict[str, Surface]:
    """One instance of every surface type (built once per test session)."""
    return {
        "star": FourierStarCurve(0.4, [0.0, 0.03, 0.02, 0.0, 0.006], [0.025, 0.0, 0.0, 0.01, 0.0]),
        "star_nonconvex": FourierStarCurve(0.3, [0.0, 0.0, 0.09], [0.0, 0.05, 0.0]),
        "ellipse": Ellipse(0.3, 0.15),
        "sphere": Sphere(0.12),
        "ellipsoid": Ellipsoid(0.15, 0.1, 0.07),
        "superquadric": Superquadric(0.12, 0.09, 0.07, 0.5, 0.3),
        "superquadric_round": Superquadric(0.15, 0.1, 0.07, 1.0, 1.0),
        "superquadric_uneven": UNEVEN,
    }


_SURFACES = make_surfaces()


@pytest.fixture(scope="session")
def surfaces() -> dict[str, Surface]:
    return _SURFACES


def one_finger_gripper(joint_limit: float = math.radians(150)):  # type: ignore[no-untyped-def]
    """A planar gripper of three 0.8 m trunk links and one 0.8 m finger link, 1 kg each (4
    joints, finger frame ``f1``): the small robot of the supervisor, HQP-stage and plant
    tests."""
    from hqp_dex.robots import FingerSpec, GripperSpec, build_planar_grippers

    g = GripperSpec(
        "g",
        (0.0, 0.0),
        0.0,
        (0.8,) * 3,
        (1.0,) * 3,
        (FingerSpec("f1", (0.8,), (1.0,)),),
        joint_limit=joint_limit,
    )
    return build_planar_grippers([g])


def random_xi(surface: Surface, rng: np.random.Generator) -> np.ndarray:
    """A random point of the chart domain, away from the singular points."""
    if surface.dim_xi == 1:
        return rng.uniform(-math.pi, math.pi, 1)
    return np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-1.3, 1.3)])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20110301)


@pytest.fixture(scope="session")
def exchange():  # type: ignore[no-untyped-def]
    from hqp_dex.scenario import load_scenario

    return load_scenario("exchange")


class _Runs(dict):  # type: ignore[type-arg]
    """The exchange's closed-loop runs by controller name, simulated once each on first use
    and shared by every test module of the session."""

    def __init__(self, scenario) -> None:  # type: ignore[no-untyped-def]
        super().__init__()
        self.scenario = scenario

    def __missing__(self, controller: str):  # type: ignore[no-untyped-def]
        from hqp_dex.problems.exchange import run_exchange

        rec = run_exchange(self.scenario, controller=controller, progress=False)
        self[controller] = rec
        return rec


@pytest.fixture(scope="session")
def exchange_runs(exchange):  # type: ignore[no-untyped-def]
    """One closed-loop run of the exchange per controller (``exchange_runs["hqp"]``), shared by
    all test modules for the whole test run."""
    return _Runs(exchange)


@pytest.fixture
def repo_tmp(request: pytest.FixtureRequest) -> Iterator[Path]:
    """A scratch directory inside the repository (git-ignored), removed afterwards."""
    d = (
        REPO
        / ".pytest_tmp"
        / request.node.name.replace("/", "_").replace("[", "_").replace("]", "")
    )
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    yield d
    shutil.rmtree(d, ignore_errors=True)
