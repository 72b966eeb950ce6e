"""The exchange scenario: paper values marked and exact, the chosen link lengths against the
manipulability threshold, validation errors that name the field."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from hqp_dex.exceptions import ScenarioError, UnknownNameError
from hqp_dex.problems.exchange import EXCHANGE_FILE, SCHEMA, ExchangeScenario, load_exchange
from hqp_dex.scenario import load_scenario, load_toml, parse_quantity, validate

TEXT = EXCHANGE_FILE.read_text()

# every value the paper gives (section 5.2 unless noted), in SI
PAPER = {
    "pads.rest_length": 5e-3,
    "pads.stiffness": 5e4,
    "pads.damping": 5.0,
    "tasks.manipulability_threshold": 2.55,
    "tasks.joint_limit_gain": 5.0,
    "tasks.joint_limit_delta": 2.0,
    "tasks.collision_gain": 1.0,
    "tasks.collision_distance": 0.05,
    "simulation.duration": 4.0,
    "simulation.step": 2e-3,
}


def test_paper_values_are_exact_and_marked(exchange):
    for path, value in PAPER.items():
        assert exchange.data.get(path) == pytest.approx(value, rel=1e-15), path
        assert exchange.data.provenance[path].startswith("paper"), path
    lo, hi = exchange.data.get("tasks.safe_joint_range")
    assert (lo, hi) == pytest.approx((-math.radians(110), math.radians(110)))
    assert exchange.data.provenance["tasks.safe_joint_range"].startswith("paper")
    contacts = [f.contact_type.value for f in exchange.fingers]
    assert contacts == ["hard_friction", "hard_friction", "hard_frictionless", "hard_frictionless"]


def test_system_size_is_the_case_studys(exchange):
    assert exchange.robot.nq == 14
    assert exchange.robot.finger_frames == ("f1", "f2", "f3", "f4")
    assert exchange.system.n_eta == 6
    assert all(exchange.robot.chain(f).size == 5 for f in exchange.robot.finger_frames)


def _w(robot, frame, q):
    robot.update(q)
    J = robot.frame_jacobian(frame)[:, robot.chain(frame)]
    return math.sqrt(np.linalg.det(J @ J.T))


def test_link_length_makes_the_manipulability_threshold_meaningful(exchange):
    """w_bar = 2.55 (eq. 30) is near the median of w over random postures in the safe range
    with the chosen 0.8 m links, and is never reached with 0.1 m links (w scales as L^2)."""
    robot = exchange.robot
    rng = np.random.default_rng(7)
    lo, hi = exchange.data.get("tasks.safe_joint_range")
    w = np.array([_w(robot, "f1", rng.uniform(lo, hi, robot.nq)) for _ in range(3000)])
    med = float(np.median(w))
    w_bar = exchange.data.get("tasks.manipulability_threshold")
    assert abs(med - w_bar) / w_bar < 0.15
    L = exchange.data.get("robot.link_length")
    assert float(w.max()) * (0.1 / L) ** 2 < w_bar
    # the grasp configuration itself is above the threshold for every finger
    for f in robot.finger_frames:
        assert _w(robot, f, exchange.grasp.q) > w_bar


def test_pads_and_distances_fit_the_object(exchange):
    r_min = exchange.surface.r_min
    rest = exchange.pad.rest_length
    d_s = exchange.data.get("tasks.collision_distance")
    assert rest < 0.05 * r_min and d_s < 0.5 * r_min
    # the fingertips of the grasp are more than d_s apart
    exchange.robot.update(exchange.grasp.q)
    tips = [exchange.robot.frame_pose(f)[0] for f in exchange.robot.finger_frames]
    dmin = min(np.linalg.norm(a - b) for i, a in enumerate(tips) for b in tips[i + 1 :])
    assert dmin > d_s


def _load_text(text: str):
    return ExchangeScenario.from_data(validate(tomllib.loads(text), SCHEMA, source="test"))


@pytest.mark.parametrize(
    ("old", "new", "field", "message"),
    [
        (
            'link_mass = "1.0 kg"',
            'link_mass = "1.0 kg"\nlink_colour = "red"',
            "robot.link_colour",
            "unknown key",
        ),
        (
            'link_length = "0.8 m"',
            'link_length = "0.8 kg"',
            "robot.link_length",
            "expected a length",
        ),
        (
            'link_length = "0.8 m"',
            'link_length = "-0.8 m"',
            "robot.link_length",
            "expected values >",
        ),
        ('link_length = "0.8 m"', "link_length = 0.8", "robot.link_length", "bare value"),
        (
            'gravity = "[0.0, -9.81] m/s^2"',
            'gravity = "[0.0, -9.81, 0.0] m/s^2"',
            "robot.gravity",
            "shape",
        ),
        (
            'stiffness = { value = "5e4 N/m"',
            'stiffness = { value = "-5e4 N/m"',
            "pads.stiffness",
            ">",
        ),
        ('shape = "fourier_star"', 'shape = "cube"', "object.shape", "expected one of"),
        ('a0 = "0.4 m"', 'a0 = "0.01 m"', "object", "star-shaped"),
        (
            'force = "[20.0, 20.0, 3.0, 3.0] N"',
            'force = "[20.0, 20.0, 3.0] N"',
            "grasp.force",
            "expected 4 values",
        ),
        (
            'force = "[20.0, 20.0, 3.0, 3.0] N"',
            'force = "[400.0, 20.0, 3.0, 3.0] N"',
            "grasp.force",
            "rest length",
        ),
        ("number = 4", "number = 3", "fingers", "one entry for each tip"),
        (
            'slide on the surface" }\n[[fingers]]\nnumber = 4',
            'slide on the surface", unit = 1 }\n[[fingers]]\nnumber = 4',
            "fingers[2].contact",
            "keys 'value'",
        ),
        (
            'duration = { value = "4 s"',
            'duration = { value = "4 s", unit = "s"',
            "simulation.duration",
            "keys 'value'",
        ),
        (
            'xi = "[128.1, -120.9, 38.0, -48.0] deg"',
            'xi = "[128.1, -120.9, 38.0, -48.0] m"',
            "grasp.xi",
            "expected an angle",
        ),
    ],
)
def test_bad_fields_are_named(old, new, field, message):
    assert old in TEXT, old
    with pytest.raises(ScenarioError, match=message) as ei:
        _load_text(TEXT.replace(old, new, 1))
    assert ei.value.field == field
    assert field in str(ei.value)


def test_missing_field_is_named():
    text = TEXT.replace('link_radius = "0.02 m"', "").replace('joint_limit = "150 deg"', "")
    with pytest.raises(ScenarioError, match="missing required field") as ei:
        _load_text(text)
    assert ei.value.field == "robot.joint_limit"


def test_unreadable_and_invalid_files(repo_tmp):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_toml(repo_tmp / "absent.toml", SCHEMA)
    bad = repo_tmp / "bad.toml"
    bad.write_text("[robot\nlink = 1")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_exchange(bad)
    # a valid copy loads
    good = repo_tmp / "good.toml"
    good.write_text(TEXT)
    assert load_exchange(good).robot.nq == 14


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(UnknownNameError, match="unknown scenario 'handover'") as ei:
        load_scenario("handover")
    assert "exchange" in ei.value.valid


def test_units_convert_to_si():
    assert parse_quantity("110 deg", "angle") == pytest.approx(math.radians(110))
    assert parse_quantity("5 cm", "length") == pytest.approx(0.05)
    np.testing.assert_allclose(parse_quantity("[1, 2] mm", "length"), [1e-3, 2e-3])
    assert parse_quantity(2.5, "dimensionless") == 2.5


def test_clearance_series_is_the_per_row_pinocchio_evaluation(exchange, rng):
    """The mapped symbolic clearances of the exchange's metrics (smallest fingertip distance
    of eqs. 34-35, largest palm ``F`` of eq. 32) equal the per-row evaluation with Pinocchio,
    for configurations and object poses that put palms inside and outside ``S``."""
    import math

    from hqp_dex.constraints import finger_distances
    from hqp_dex.problems.exchange.summary import _palm_tasks, clearance_series
    from hqp_dex.spaces import PLANAR

    n = 60
    robot = exchange.robot
    q = exchange.grasp.q + rng.normal(scale=0.5, size=(n, robot.nq))
    pose = np.column_stack([rng.normal(scale=0.3, size=(n, 2)), rng.uniform(-1, 1, n)])
    for k in range(0, n, 2):  # every other object at a palm: inside S
        robot.update(q[k])
        pose[k, :2] = robot.frame_pose(robot.palm_frames[k % 4 // 2])[0] + rng.normal(0, 0.02, 2)
    d_min, F_max = clearance_series(exchange, q, pose)
    assert d_min.shape == F_max.shape == (n,)
    palms = _palm_tasks(exchange)
    for k in range(n):
        robot.update(q[k])
        assert d_min[k] == pytest.approx(
            finger_distances(robot, robot.finger_frames).min(), abs=1e-13
        )
        R_o = PLANAR.rotation(pose[k, 2:])
        F = max(t.value_at(robot.frame_pose(t.palm)[0], pose[k, :2], R_o) for t in palms)
        assert F_max[k] == pytest.approx(F, abs=1e-13)
    assert np.any(F_max > 0) and np.any(F_max < 0) and math.isfinite(d_min.max())
