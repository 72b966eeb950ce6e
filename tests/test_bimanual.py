"""The 3D scenario ``bimanual``: the paper's dual-arm/hand system (Fig. 1) hands over an
uneven superquadric. Its file is validated, the DOF counts of ``describe`` equal a count by
hand, the carry's twist is its pose's derivative, the initial state is at rest, the run
records and reports spatial poses, and both first stages carry out the whole handover."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fd import central_diff

from hqp_dex.exceptions import ScenarioError
from hqp_dex.problems.bimanual import BIMANUAL_FILE, BimanualScenario
from hqp_dex.problems.bimanual.controllers import CarryTrajectory, safe_joint_ranges
from hqp_dex.scenario import load_scenario
from hqp_dex.sim.record import pose_errors, pose_row
from hqp_dex.spaces import rotation_matrix, rotation_vector

pytestmark = pytest.mark.xdist_group("bimanual")


@pytest.fixture(scope="module")
def bimanual() -> BimanualScenario:
    sc = load_scenario("bimanual")
    assert isinstance(sc, BimanualScenario)
    return sc


def test_describe_counts_the_dofs_of_every_phase(bimanual):
    """Section 2.3 by hand: 41 active joints; passive joints per finger soft 2, frictionless
    5 (chart u, v and three contact angles); 6 N - 6 closure constraints for N fingers when
    the grasp matrix has full rank; free = active + passive - constraints."""
    text = bimanual.describe()
    expected = {
        "hold (hand 1)": (3 * 2, 3),
        "hold (hand 2 joined)": (3 * 2 + 3 * 5, 6),
        "transfer": (6 * 2, 6),
        "released (hand 2)": (3 * 2, 3),
    }
    for phase, (passive, N) in expected.items():
        c = 6 * N - 6
        line = (
            f"active 41, passive {passive}, closure constraints {c}, free {41 + passive - c}; "
            "class: determinate, redundant"
        )
        block = text.split(f"  {phase}:")[1].splitlines()[1]
        assert block.strip() == line, (phase, block)
    assert "41 active joints" in text and "soft_finger" in text


def test_the_grasps_of_every_phase_close(bimanual):
    """Every extended finger of every phase implies the object's pose (eq. 14) to 1e-9."""
    for fingers, state in bimanual.phase_grasps().values():
        from hqp_dex.contact import GraspSystem

        k = GraspSystem(bimanual.robot, fingers).evaluate(state)
        for i in range(len(fingers)):
            assert np.abs(k.p_o[i] - bimanual.object_position).max() <= 1e-9
            assert np.abs(k.R_o[i] - bimanual.object_rotation).max() <= 1e-9


def test_the_initial_state_is_at_rest(bimanual):
    """Hand 1's pads press with the planned forces, which balance the weight; hand 2's tips
    are the approach distance short of their contact points."""
    plant = bimanual.build_plant()
    c = plant.contacts()
    np.testing.assert_allclose(c.force_normal[:3], bimanual.initial_forces[:3], rtol=1e-6)
    assert c.in_contact[:3].all() and not c.in_contact[3:].any()
    gap = bimanual.data.values["initial"]["approach_distance"]
    np.testing.assert_allclose(-c.delta_l[3:], gap, atol=1e-9)
    # the plan at the plant's contacts balances the weight inside the friction cones
    from hqp_dex.control.force_planner import plan_holding_forces_spatial

    weight = np.concatenate([bimanual.object_mass * bimanual.gravity, np.zeros(3)])
    plan = plan_holding_forces_spatial(
        c.points[:3], c.normals[:3], bimanual.object_position, bimanual.desired_forces[:3],
        weight, soft=np.ones(3, bool), f_min=bimanual.data.values["controller"]["min_force"],
    )  # fmt: skip
    assert plan.residual <= 1e-9
    np.testing.assert_allclose(plan.normal, c.force_normal[:3], rtol=1e-6)
    assert plan.friction_demand < min(bimanual.data.values["plant"]["friction"][:3])


def test_the_carry_twist_is_the_derivative_of_its_pose(bimanual):
    traj = CarryTrajectory(bimanual)
    R0 = bimanual.object_rotation
    for t in np.linspace(0.0, 2.5, 11):
        _, R_t, v = traj(float(t))

        def pose(tt: np.ndarray, R_t: np.ndarray = R_t) -> np.ndarray:
            p, R, _ = traj(float(tt[0]))
            return np.concatenate([p, rotation_vector(R @ R_t.T)])

        d = central_diff(pose, np.array([t]), h=1e-6)[:, 0]
        np.testing.assert_allclose(v, d, atol=1e-6)
    p_end, R_end, v_end = traj(10.0)
    m = bimanual.data.values["motion"]
    np.testing.assert_allclose(p_end - bimanual.object_position, m["translation"], atol=1e-12)
    assert math.degrees(np.linalg.norm(rotation_vector(R_end @ R0.T))) == pytest.approx(35.0)
    assert np.allclose(v_end, 0.0) and np.allclose(traj(0.0)[2], 0.0)


def test_pose_rows_and_their_errors():
    rng = np.random.default_rng(3)
    for _ in range(5):
        w = rng.normal(size=3)
        R = rotation_matrix(w)
        p = rng.normal(size=3)
        row = pose_row(p, R)
        assert row.shape == (7,) and row[3] >= 0 and np.linalg.norm(row[3:]) == pytest.approx(1)
        dw = rng.normal(scale=0.3, size=3)
        R2 = rotation_matrix(dw) @ R
        pos, ang = pose_errors(pose_row(p + np.array([0.0, 0.0, 1e-3]), R2)[None], row[None])
        assert pos[0] == pytest.approx(1e-3)
        assert ang[0] == pytest.approx(np.linalg.norm(rotation_vector(R2 @ R.T)), abs=1e-7)
    planar = pose_row(np.array([1.0, 2.0]), rotation_matrix(np.array([0, 0, 0.3]))[:2, :2])
    np.testing.assert_allclose(planar, [1.0, 2.0, 0.3])
    from hqp_dex.sim.record import RunLoadError

    with pytest.raises(RunLoadError, match="3 \\(planar\\) or 7"):
        pose_errors(np.zeros((2, 5)), np.zeros((2, 5)))


def test_safe_ranges_are_inside_the_mechanical_ones(bimanual):
    lo, hi = safe_joint_ranges(bimanual)
    model = bimanual.robot.model
    assert (lo >= model.lowerPositionLimit).all() and (hi <= model.upperPositionLimit).all()
    assert (hi - lo > 0).all() and (
        hi[:3] - lo[:3] < model.upperPositionLimit[:3] * 2 + 1e-12
    ).all()
    assert (bimanual.initial.q >= lo).all() and (bimanual.initial.q <= hi).all()
    assert (bimanual.grasp.q >= lo).all() and (bimanual.grasp.q <= hi).all()


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("holding = [1, 2, 3]", "holding = [4, 5, 6]", "initial.holding"),
        ("residual_fingers = [4, 5, 6]", "residual_fingers = [1, 5, 6]", "tasks.residual_fingers"),
        ('end = "1.8 s"', 'end = "6 s"', "motion.end"),
        ("takers = [4, 5, 6]", "takers = [4, 4, 6]", "handover.takers"),
        ("friction = [0.8, 0.8, 0.8, 0.8, 0.8, 0.8]", "friction = [0.8, 0.8]", "plant.friction"),
        ('space = "spatial"', 'space = "planar"', "scenario.space"),
        ("[[fingers]]\nnumber = 6", "[[fingers]]\nnumber = 7", "fingers"),
    ],
)
def test_the_file_is_validated(repo_tmp, old, new, field):
    text = BIMANUAL_FILE.read_text()
    assert old in text
    bad = repo_tmp / "bimanual_bad.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        BimanualScenario.load(bad)


@pytest.fixture(scope="module")
def short_run(bimanual):  # type: ignore[no-untyped-def]
    from hqp_dex.scenario import run_scenario

    # the VM backend: no C compiler run in the suite for the 41-joint system's functions
    return run_scenario(bimanual, controller="hqp", duration=0.2, progress=False, backend="vm")


def test_a_short_run_records_spatial_poses_and_fails_with_reasons(short_run):
    r = short_run
    assert r["object_pose"].shape == (100, 7) and r["e_o"].shape[2] == 6
    np.testing.assert_allclose(np.linalg.norm(r["object_pose"][:, 3:], axis=1), 1.0, atol=1e-12)
    s = r.summary
    assert s["object_position_error_max_m"] < 1e-3  # hand 1 holds it still before the carry
    assert s["backend"] == "python"  # the spatial plant has no fused step
    assert not s["success"]
    assert "tip 4 never joined the grasp" in s["failures"]
    assert "phase 'transfer' never started" in s["failures"]


def test_figures_and_an_animation_of_a_run_are_written(bimanual, short_run, repo_tmp):
    from hqp_dex.problems.bimanual.figures import animate

    paths = bimanual.figures(short_run, repo_tmp / "bimanual_figures")
    names = {p.name for p in paths}
    assert {"snapshots_3d.png", "pose_errors.png", "forces.png", "residuals.png"} <= names
    assert all(p.stat().st_size > 10_000 for p in paths)
    gif = bimanual.animate(short_run, repo_tmp / "bimanual_figures" / "run.gif")
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")

    with pytest.raises(ValueError, match=r"gif or \.mp4"):
        animate(short_run, bimanual.robot, bimanual.surface, repo_tmp / "run.avi")


def test_animate_is_refused_for_a_scenario_without_one(repo_tmp, capsys):
    from hqp_dex.cli import main

    out = repo_tmp / "lift_anim"
    assert main(["run", "lift", "--animate", "--out", str(out), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "--animate" in err and "draws no animation" in err
    assert not (out / "run.npz").exists()


@pytest.mark.parametrize("controller", ["projection", "hqp"])
def test_both_controllers_hand_the_object_over(bimanual, controller):
    """The whole handover (7.5 s) with each first stage: every phase reached, no contact
    lost, the object within 2 mm and 1 deg of its trajectory while carried and at the
    handover, eps_f and eps_m at 1e-3 of their first values or below, joint limits kept, and
    hand 2 holds the object at the end (measured: 0.55 mm, 0.82 deg; eps ratios 4.9e-9 and
    1.3e-4 for the projection law, 5e-17 and 2e-18 for the HQP stage)."""
    from hqp_dex.scenario import run_scenario

    r = run_scenario(bimanual, controller=controller, progress=False, backend="vm")
    s = r.summary
    assert s["success"], s["failures"]
    assert s["phases_reached"] == ["hold", "transfer", "released"]
    assert s["contacts_lost"] == 0
    assert s["held_position_error_max_m"] <= 2e-3
    assert math.degrees(s["held_orientation_error_max_rad"]) <= 1.0
    assert s["eps_f_ratio"] <= 1e-3 and s["eps_m_ratio"] <= 1e-3
    if controller == "hqp":
        assert s["reference_joint_limit_excess_max_rad"] <= 1e-6
        assert s["hard_violation_max"] <= 1e-6
    else:
        assert math.degrees(s["joint_limit_excess_max_rad"]) <= 2.0
    f_end = r["force_normal"][-1]
    assert (f_end[:3] == 0.0).all() and (f_end[3:] > 10.0).all()  # hand 2 holds alone
