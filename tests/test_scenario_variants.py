"""Variant files and overrides of a scenario (``extends``), and the exchange's per-joint safe
ranges and per-finger manipulability thresholds that the stress variants use."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hqp_dex.exceptions import ScenarioError
from hqp_dex.problems.exchange import EXCHANGE_FILE, load_exchange
from hqp_dex.problems.exchange.build import manipulability_thresholds, safe_joint_ranges
from hqp_dex.scenario import load_scenario

PROBLEMS = EXCHANGE_FILE.parent
STRESS = sorted(PROBLEMS.glob("exchange-stress-*.toml"))


def _variant(tmp: Path, body: str, name: str = "variant.toml") -> Path:
    p = tmp / name
    p.write_text(f'extends = "{EXCHANGE_FILE.as_posix()}"\n' + body)
    return p


def test_the_five_stress_variants_are_shipped_and_load():
    names = {p.stem.removeprefix("exchange-stress-") for p in STRESS}
    assert names == {"joints", "collision", "manipulability", "palm", "combined"}
    for p in STRESS:
        sc = load_scenario("exchange", p)
        assert sc.data.source == p.name


def test_a_variant_changes_only_what_it_names(repo_tmp):
    base = load_exchange()
    sc = load_exchange(_variant(repo_tmp, '[tasks]\ncollision_distance = "40 cm"\n'))
    assert sc.data.get("tasks.collision_distance") == pytest.approx(0.40)
    # the rest of the table and of the file is the base's
    assert sc.data.get("tasks.manipulability_threshold") == base.data.get(
        "tasks.manipulability_threshold"
    )
    assert sc.data.get("pads.stiffness") == base.data.get("pads.stiffness")
    assert sc.data.provenance["pads.stiffness"] == base.data.provenance["pads.stiffness"]
    np.testing.assert_array_equal(sc.initial.q, base.initial.q)


def test_variants_chain_and_arrays_of_tables_replace(repo_tmp):
    first = _variant(repo_tmp, '[[tasks.joint_ranges]]\njoint = "f3_j2"\nrange = "[-25, 8] deg"\n')
    second = repo_tmp / "second.toml"
    second.write_text(
        'extends = "variant.toml"\n[[tasks.joint_ranges]]\njoint = "f4_j2"\n'
        'range = "[-75, 65] deg"\n'
    )
    sc = load_exchange(second)
    _, hi = safe_joint_ranges(sc.data, sc.robot)
    j3, j4 = sc.robot.joint_names.index("f3_j2"), sc.robot.joint_names.index("f4_j2")
    # the second file's array of tables replaces the first's: only f4_j2 has its own range
    assert hi[j4] == pytest.approx(math.radians(65))
    assert hi[j3] == pytest.approx(math.radians(110))
    assert load_exchange(first).data.get("tasks.joint_ranges[0].joint") == "f3_j2"


def test_overrides_set_dotted_paths_before_validation(repo_tmp):
    sc = load_exchange(overrides={"tasks.collision_distance": "40 cm", "success.residuals": False})
    assert sc.data.get("tasks.collision_distance") == pytest.approx(0.40)
    assert sc.data.get("success.residuals") is False
    with pytest.raises(ScenarioError, match=r"tasks\.no_such_key"):
        load_exchange(overrides={"tasks.no_such_key": 1.0})
    with pytest.raises(ScenarioError, match=r"tasks\.collision_distance.*length"):
        load_exchange(overrides={"tasks.collision_distance": "40 kg"})
    with pytest.raises(ScenarioError, match="is a value, not a table"):
        load_exchange(overrides={"tasks.joint_limit_weight.x": 1.0})
    with pytest.raises(ScenarioError, match="dotted path"):
        load_exchange(overrides={"tasks..x": 1.0})


def test_bad_variants_name_what_is_wrong(repo_tmp):
    loop = repo_tmp / "loop.toml"
    loop.write_text('extends = "loop.toml"\n')
    with pytest.raises(ScenarioError, match=r"cycle: loop\.toml -> loop\.toml"):
        load_exchange(loop)
    a, b = repo_tmp / "a.toml", repo_tmp / "b.toml"
    a.write_text('extends = "b.toml"\n')
    b.write_text('extends = "a.toml"\n')
    with pytest.raises(ScenarioError, match=r"cycle: a\.toml -> b\.toml -> a\.toml"):
        load_exchange(a)
    missing = repo_tmp / "missing.toml"
    missing.write_text('extends = "absent.toml"\n')
    with pytest.raises(ScenarioError, match=r"cannot read .*absent\.toml \(extended by missing"):
        load_exchange(missing)
    bad = repo_tmp / "bad.toml"
    bad.write_text("extends = 3\n")
    with pytest.raises(ScenarioError, match=r"extends.*expected the path of a scenario file"):
        load_exchange(bad)
    unknown = _variant(repo_tmp, "[tasks]\ncolision_distance = 0.4\n")
    with pytest.raises(ScenarioError, match=r"tasks\.colision_distance.*unknown key"):
        load_exchange(unknown)


def test_joint_ranges_replace_the_common_range_joint_by_joint(exchange):
    sc = load_exchange(PROBLEMS / "exchange-stress-joints.toml")
    lo, hi = safe_joint_ranges(sc.data, sc.robot)
    names = sc.robot.joint_names
    expect_hi = np.full(sc.robot.nq, math.radians(110))
    expect_lo = -expect_hi
    expect_lo[names.index("f3_j2")], expect_hi[names.index("f3_j2")] = np.radians([-25, 8])
    expect_lo[names.index("f4_j2")], expect_hi[names.index("f4_j2")] = np.radians([-75, 65])
    np.testing.assert_allclose(lo, expect_lo)
    np.testing.assert_allclose(hi, expect_hi)
    text = sc.describe()
    assert "[-25, 8]" in text and "[-75, 65]" in text
    # the nominal file has none
    lo0, hi0 = safe_joint_ranges(exchange.data, exchange.robot)
    assert np.all(hi0 == math.radians(110)) and np.all(lo0 == -math.radians(110))


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ('joint = "f9_j1"\nrange = "[-1, 1] deg"', r"joint_ranges\[0\]\.joint.*unknown joint"),
        ('joint = "f3_j2"\nrange = "[5, 1] deg"', r"joint_ranges\[0\]\.range.*lower < upper"),
        ('joint = "f3_j2"\nrange = "[5, 1] kg"', r"joint_ranges\[0\]\.range"),
        ('range = "[-1, 1] deg"', r"joint_ranges\[0\]\.joint.*missing"),
    ],
)
def test_bad_joint_ranges_are_errors(repo_tmp, body, match):
    with pytest.raises(ScenarioError, match=match):
        load_exchange(_variant(repo_tmp, f"[[tasks.joint_ranges]]\n{body}\n"))


def test_a_joint_named_twice_and_a_start_outside_the_range_are_errors(repo_tmp):
    twice = '[[tasks.joint_ranges]]\njoint = "f3_j2"\nrange = "[-25, 8] deg"\n' * 2
    with pytest.raises(ScenarioError, match=r"joint_ranges\[1\]\.joint.*given twice"):
        load_exchange(_variant(repo_tmp, twice))
    # f3_j2 is at -15.5 deg in the grasp: a range that excludes it is caught on load
    outside = '[[tasks.joint_ranges]]\njoint = "f3_j2"\nrange = "[0, 8] deg"\n'
    with pytest.raises(ScenarioError, match=r"f3_j2 at -15\.\d deg, outside .*\[0, 8\] deg"):
        load_exchange(_variant(repo_tmp, outside))


def test_manipulability_thresholds_per_finger(repo_tmp, exchange):
    np.testing.assert_array_equal(manipulability_thresholds(exchange.data, 4), np.full(4, 2.55))
    sc = load_exchange(PROBLEMS / "exchange-stress-manipulability.toml")
    np.testing.assert_array_equal(manipulability_thresholds(sc.data, 4), [2.55, 2.55, 2.55, 3.86])
    with pytest.raises(ScenarioError, match=r"manipulability_thresholds.*one value per finger"):
        load_exchange(_variant(repo_tmp, "[tasks]\nmanipulability_thresholds = [2.0, 2.0]\n"))
    with pytest.raises(ScenarioError, match=r"manipulability_thresholds"):
        load_exchange(_variant(repo_tmp, "[tasks]\nmanipulability_thresholds = [2, 2, 2, -1]\n"))
