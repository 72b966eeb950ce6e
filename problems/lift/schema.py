"""The schema of the lift scenario's parameter file, ``problems/lift.toml``."""

from __future__ import annotations

import math
from pathlib import Path

from hqp_dex.control.hqp_stage import TRANSITIONS
from hqp_dex.scenario import Choice, Quantity, Table, Text
from hqp_dex.scenario.grasp import (
    CONTROLLER,
    FINGERS,
    INITIAL,
    LIMIT_COSTS,
    LIMIT_DAMPERS,
    PADS,
    PLANT,
    SCENARIO,
    SUPERVISOR,
    positive,
)

__all__ = ["LIFT_FILE", "SCHEMA"]

LIFT_FILE = Path(__file__).resolve().parent.parent / "lift.toml"
"""The shipped parameter file."""


#: The schema of the parameter file ``problems/lift.toml``, validated on load.
SCHEMA = Table(
    {
        "scenario": SCENARIO,
        "robot": Table(
            {
                "base_position": Quantity("length", shape=(2,)),
                "base_angle": Quantity("angle"),
                "trunk_link_lengths": positive("length", shape=(None,)),
                "trunk_link_mass": positive("mass"),
                "finger_link_lengths": positive("length", shape=(None,)),
                "finger_link_mass": positive("mass"),
                "finger_base_angles": Quantity("angle", shape=(None,)),
                "link_radius": positive("length", default=0.02),
                "trunk_rotor_inertia": Quantity("inertia", minimum=0.0, default=0.0),
                "finger_rotor_inertia": Quantity("inertia", minimum=0.0, default=0.0),
                "joint_limit": Quantity("angle", minimum=0.0, maximum=math.pi, exclusive=True),
                "gravity": Quantity("acceleration", shape=(2,)),
            }
        ),
        "object": Table(
            {
                "semi_axes": positive("length", shape=(2,)),
                "mass": positive("mass"),
                "inertia": positive("inertia"),
                "position": Quantity("length", shape=(2,)),
                "angle": Quantity("angle"),
            }
        ),
        "pads": PADS,
        "fingers": FINGERS,
        "grasp": Table(
            {
                "xi": Quantity("angle", shape=(None,)),
                "force": Quantity("force", shape=(None,), minimum=0.0),
                "posture": Quantity("angle", shape=(None,)),
            }
        ),
        "initial": INITIAL,
        "motion": Table(
            {
                "start": Quantity("time", minimum=0.0),
                "end": positive("time"),
                "lift": Quantity("length", shape=(2,)),
                "rotation": Quantity("angle"),
            }
        ),
        "slide": Table(
            {
                "finger": Quantity(integer=True, minimum=1),
                "target": Quantity("angle"),
                "gain": positive("rate"),
                "max_rate": positive("angular_rate"),
                "tolerance": positive("angle"),
            }
        ),
        "plant": PLANT,
        "controller": CONTROLLER,
        "limits": Table(
            {"safe_joint_range": Quantity("angle", shape=(2,)), **LIMIT_COSTS, **LIMIT_DAMPERS}
        ),
        "supervisor": SUPERVISOR,
        "hqp": Table(
            {
                "transition": Choice(TRANSITIONS),
                "solver": Text(default="daqp"),
                "strategy": Choice(("auto", "cascade", "qp"), default="auto"),
            }
        ),
        "simulation": Table(
            {
                "duration": positive("time"),
                "step": positive("time"),
            }
        ),
    }
)
