"""The schema of the exchange's parameter file, ``problems/exchange.toml`` (validated on
load: an unknown key, a wrong unit or shape, an impossible value is an error naming the
field)."""

from __future__ import annotations

import math
from pathlib import Path

from hqp_dex.control.hqp_stage import TRANSITIONS
from hqp_dex.scenario import Choice, Flag, Quantity, Table, TableList, Text
from hqp_dex.scenario.grasp import (
    CONTROLLER,
    FINGERS,
    HANDOVER,
    INITIAL,
    LIMIT_COSTS,
    LIMIT_DAMPERS,
    PADS,
    PLANT,
    SCENARIO,
    SUPERVISOR,
    positive,
)

__all__ = ["EXCHANGE_FILE", "SCHEMA"]

EXCHANGE_FILE = Path(__file__).resolve().parent.parent / "exchange.toml"
"""The shipped parameter file."""


#: The schema of the parameter file ``problems/exchange.toml``, validated on load.
SCHEMA = Table(
    {
        "scenario": SCENARIO,
        "robot": Table(
            {
                "link_length": positive("length", doc="length of every link"),
                "link_mass": positive("mass", doc="mass of every link"),
                "link_radius": positive("length", default=0.02),
                "trunk_rotor_inertia": Quantity("inertia", minimum=0.0, default=0.0),
                "finger_rotor_inertia": Quantity("inertia", minimum=0.0, default=0.0),
                "joint_limit": Quantity("angle", minimum=0.0, maximum=math.pi, exclusive=True),
                "gravity": Quantity("acceleration", shape=(2,)),
                "grippers": TableList(
                    Table(
                        {
                            "name": Text(),
                            "base_position": Quantity("length", shape=(2,)),
                            "base_angle": Quantity("angle"),
                            "trunk_joints": Quantity(integer=True, minimum=1, maximum=10),
                            "finger_joints": Quantity(integer=True, minimum=1, maximum=10),
                            "fingers": Quantity(shape=(None,), integer=True, minimum=1),
                            "finger_base_angles": Quantity("angle", shape=(None,)),
                        }
                    ),
                    min_items=1,
                    max_items=2,
                ),
            }
        ),
        "object": Table(
            {
                "shape": Choice(("fourier_star", "ellipse")),
                "a0": positive("length", default=None, doc="fourier_star mean radius"),
                "a": Quantity("length", shape=(None,), default=[]),
                "b": Quantity("length", shape=(None,), default=[]),
                "semi_axes": positive("length", shape=(2,), default=None),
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
                "antipodal": Quantity(shape=(None,), integer=True, minimum=1, default=[]),
                "force": Quantity("force", shape=(None,), minimum=0.0),
                "posture": Quantity("angle", shape=(None,)),
            }
        ),
        "initial": INITIAL,
        "plant": PLANT,
        "controller": CONTROLLER,
        "tasks": Table(
            {
                "manipulability_threshold": positive(),
                "safe_joint_range": Quantity("angle", shape=(2,)),
                "joint_ranges": TableList(
                    Table({"joint": Text(), "range": Quantity("angle", shape=(2,))}),
                    min_items=0,
                    default=(),
                    doc="a safe range of its own for a joint (by name), instead of the common one",
                ),
                "manipulability_thresholds": positive(
                    shape=(None,), default=None, doc="w_bar per finger, instead of the common one"
                ),
                "force_residual_gain": positive("rate"),
                "moment_residual_gain": positive("rate"),
                "equilibrium_max_rate": positive("angular_rate"),
                "manipulability_gain": positive("rate"),
                "manipulability_max_rate": positive("angular_rate", default=None),
                "palm_gain": positive("rate"),
                "palm_surface": positive("length", shape=(2,)),
                **LIMIT_COSTS,
            }
        ),
        "supervisor": SUPERVISOR,
        "hqp": Table(
            {
                **LIMIT_DAMPERS,
                "manipulability_margin": Quantity(minimum=0.0),
                "manipulability_damping": Quantity(minimum=0.0, default=0.0),
                "palm_margin": Quantity(minimum=0.0, default=0.5),
                # the palm surface's damper gain (default: distance_gain)
                "palm_damper": Quantity(minimum=0.0, maximum=1.0, exclusive=True, default=None),
                "transition": Choice(TRANSITIONS),
                "solver": Text(default="proxsuite"),
                "strategy": Choice(("auto", "cascade", "qp"), default="auto"),
            }
        ),
        "handover": Table({**HANDOVER, "end": positive("time")}),
        "simulation": Table(
            {
                "duration": positive("time"),
                "step": positive("time"),
            }
        ),
        "success": Table(
            {
                "residuals": Flag(
                    default=True,
                    doc="whether success needs eps_f, eps_m below 1 % of their first values",
                ),
            },
            optional=True,
            doc="the success criteria a variant may relax",
        ),
    }
)
