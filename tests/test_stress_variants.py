"""The stress variants of the exchange (``problems/exchange-stress-*.toml``): in each, the
HQP first stage meets the constraint the variant makes bind, for at least 0.3 s, keeps it on
the references and within 0.5 deg on the plant's joints, and loses no contact.

Each test runs the variant only up to the end of its decisive window (the comparison study,
``studies/stress_study.py``, runs them whole, for every controller)."""

from __future__ import annotations

import math

import pytest

from hqp_dex.problems.exchange import EXCHANGE_FILE, load_exchange, run_exchange

PROBLEMS = EXCHANGE_FILE.parent
BIND_MIN = 0.3  # [s] on the references
HARD_TOL = 1e-6  # violation of a hard row on the references (rad, m, F)
PLANT_JOINT_TOL = math.radians(0.5)

# variant -> (the constraints it makes bind, simulated time of its window [s])
WINDOWS = {
    "joints": (("joint_limits",), 2.7),
    "collision": (("collision",), 3.6),
    "manipulability": (("manipulability",), 3.6),
    "palm": (("palm_surface",), 5.9),
    "combined": (("joint_limits", "collision", "manipulability"), 3.8),
}


@pytest.mark.parametrize("variant", sorted(WINDOWS))
def test_the_binding_constraint_binds_and_the_hqp_stage_keeps_it(variant):
    binding, duration = WINDOWS[variant]
    sc = load_exchange(PROBLEMS / f"exchange-stress-{variant}.toml")
    rec = run_exchange(sc, controller="hqp", duration=duration, progress=False, figures=False)
    s = rec.summary
    cons = s["constraints"]
    for name in binding:
        assert cons[name]["binding_time_s"] >= BIND_MIN, (name, cons[name])
    # the hard rows are kept on the references, the joints within 0.5 deg on the plant
    for name in ("joint_limits", "collision", "palm_surface"):
        assert cons[name]["violation_max_reference"] <= HARD_TOL, (name, cons[name])
    assert cons["joint_limits"]["violation_max_plant"] <= PLANT_JOINT_TOL
    assert s["hard_violation_max"] <= HARD_TOL
    # the manipulability level sits below the equilibrium tasks: it gives way to them by
    # at most its damping's trade-off, never by an unbounded velocity
    assert cons["manipulability"]["margin_min_reference"] >= -0.05
    assert s["contacts_lost"] == 0, s["contact_losses"]
    assert not s["object_dropped"]
    assert s["object_position_error_max_m"] <= 5e-3
    assert s["qdot_jump_max"] <= 0.05
